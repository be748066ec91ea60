"""Opening a bus in python-can's terms, with auto selection."""

from __future__ import annotations

import os

import can
import pytest

from abs_common.bus import BusSpec, open_bus, parse_bus_kwargs, resolve, socketcan_available
from abs_common.errors import UserError


def test_auto_picks_udp_multicast_without_vcan(monkeypatch):
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    if socketcan_available("vcan0"):
        interface, channel, _, why = resolve(BusSpec(interface="auto"))
        assert (interface, channel) == ("socketcan", "vcan0") and "SocketCAN" in why
    else:
        interface, channel, kw, why = resolve(BusSpec(interface="auto"))
        assert interface == "udp_multicast" and kw["port"] == 43113
        assert "no SocketCAN interface vcan0" in why


def test_explicit_spec_wins_over_python_can_environment(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "envchan")
    assert resolve(BusSpec())[:2] == ("virtual", "envchan")  # python-can's environment is honoured
    assert resolve(BusSpec(interface="socketcan", channel="can0"))[:2] == ("socketcan", "can0")


def test_open_virtual_bus_and_exchange():
    a, _ = open_bus(BusSpec("virtual", "t1"))
    b, _ = open_bus(BusSpec("virtual", "t1"))
    try:
        a.send(can.Message(arbitration_id=0x100, data=b"\x01", is_extended_id=False))
        m = b.recv(timeout=1)
        assert m is not None and m.arbitration_id == 0x100
    finally:
        a.shutdown()
        b.shutdown()


def test_bad_interface_and_bad_kwargs_are_user_errors():
    with pytest.raises(UserError, match="unknown CAN interface 'nonsense'"):
        open_bus(BusSpec("nonsense", "x"))
    with pytest.raises(UserError, match="expected KEY=VALUE"):
        parse_bus_kwargs(["port"])
    assert parse_bus_kwargs(["port=43114", "fd=false", "x=1.5", "name=ab"]) == {"port": 43114, "fd": False, "x": 1.5, "name": "ab"}


def test_receive_buffer_flag_config_and_bounds(caplog):
    import argparse
    import socket
    import types

    from abs_common.bus import add_bus_arguments, set_receive_buffer, spec_from_args
    from abs_common.config import build
    from abs_common.errors import UserError as UE
    from abs_common.netcfg import BusConfig

    ap = argparse.ArgumentParser()
    add_bus_arguments(ap)
    cli = spec_from_args(ap.parse_args(["-i", "socketcan", "--rcvbuf", "65536"]))
    yaml_side = build(BusConfig, {"channel": "can1", "receive_buffer_bytes": 4096}).spec()
    merged = cli.merged(yaml_side)
    assert (merged.interface, merged.channel, merged.receive_buffer) == ("socketcan", "can1", 65536)  # the CLI wins
    assert BusSpec().merged(yaml_side).receive_buffer == 4096
    with pytest.raises(UE, match="receive_buffer_bytes"):
        build(BusConfig, {"receive_buffer_bytes": 10})
    with pytest.raises(UE, match="receive buffer 10 bytes"):
        open_bus(BusSpec("virtual", "rb", receive_buffer=10))
    # not a SocketCAN bus: one warning, the bus still opens
    bus, why = open_bus(BusSpec("virtual", "rb", receive_buffer=65536))
    bus.shutdown()
    assert "receive buffer" not in why and "only SocketCAN and udp_multicast buses take one" in caplog.text
    # the socket option itself, on a real (UDP) socket standing in for the CAN_RAW one,
    # which this kernel lacks; the vcan test checks it on SocketCAN
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        got = set_receive_buffer(types.SimpleNamespace(socket=s), "socketcan", 1 << 20)
    if os.geteuid() == 0:  # SO_RCVBUFFORCE; otherwise net.core.rmem_max caps it, with a warning
        assert got == f", receive buffer {1 << 20} bytes"
    else:
        assert got.startswith(", receive buffer ") and "the kernel gave" in caplog.text


def test_a_receive_error_is_counted_and_logged_once_not_raised(caplog):
    """Both nodes' loops receive through recv_counted: a failing socket (here a closed
    virtual bus, which raises CanOperationError) costs a count, not the process."""
    import types

    import can

    from abs_common.bus import recv_counted

    bus = can.Bus(interface="virtual", channel="recv-counted")
    bus.shutdown()
    stats = types.SimpleNamespace(receive_errors=0)
    with caplog.at_level("WARNING", logger="abs_common.bus"):
        got = [recv_counted(bus, 0.0, stats) for _ in range(3)]
    assert got == [None, None, None] and stats.receive_errors == 3
    assert sum("receive failed" in r.getMessage() for r in caplog.records) == 1
