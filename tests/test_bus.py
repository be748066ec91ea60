"""Opening a bus in python-can's terms, with auto selection."""

from __future__ import annotations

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
