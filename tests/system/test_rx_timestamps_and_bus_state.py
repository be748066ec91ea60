"""The live loop's view of the bus beyond the frames: deadlines counted from the
kernel's receive timestamp (SocketCAN), and the CAN controller's state on adapters
that are not SocketCAN (python-can's ``bus.state``; their error frames are not
decoded in SocketCAN's layout). The real SocketCAN case runs in the systemd VM test
(tests/vm/test_systemd.py: a node stopped for a moment answers its queued frames late)."""

from __future__ import annotations

import time

import can
import pytest

from abs_common import errframes
from abs_common.bus import interface_of, reports_bus_state, rx_timestamps_from_kernel, socketcan_error_frames
from abs_node import loop

from .test_bus_errors import closed_loop


class AgedBus(can.BusABC):
    """A virtual bus whose received frames carry a receive timestamp ``age`` seconds in
    the past: as a SocketCAN frame that waited that long in the socket's queue."""

    def __init__(self, channel: str, age: float = 0.0) -> None:
        self.inner = can.Bus(interface="virtual", channel=channel)
        self.ch = channel
        self.age = age
        super().__init__(channel=channel)

    def send(self, msg, timeout=None):  # noqa: ANN001
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):  # noqa: ANN001
        m = self.inner.recv(timeout)
        if m is not None:
            m.timestamp = time.time() - self.age
        return m, False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


class StateBus(AgedBus):
    """An adapter whose python-can bus reports the controller's state (as IXXAT's does)."""

    def __init__(self, channel: str) -> None:
        self.bus_state = can.BusState.ACTIVE
        super().__init__(channel)

    @property
    def state(self) -> can.BusState:
        return self.bus_state


class OtherLayoutBus(AgedBus):
    """Stands for a python-can adapter that is not SocketCAN (its error frames have their own layout)."""


OtherLayoutBus.__module__ = "can.interfaces.pcan.pcan"




def _channel() -> str:
    return f"rx-{time.monotonic_ns()}"


def test_interfaces_are_told_apart():
    vb = can.Bus(interface="virtual", channel=_channel())
    try:
        assert interface_of(vb) == "virtual" and socketcan_error_frames(vb) and not reports_bus_state(vb)
        assert not rx_timestamps_from_kernel(vb)
    finally:
        vb.shutdown()
    other = OtherLayoutBus(_channel())
    st = StateBus(_channel())
    try:
        assert interface_of(other) == "pcan" and not socketcan_error_frames(other) and not reports_bus_state(other)
        assert interface_of(st) is None and socketcan_error_frames(st) and reports_bus_state(st)
    finally:
        other.shutdown()
        st.shutdown()


def test_queue_time_from_kernel_timestamps_counts_as_lateness(contract, monkeypatch):
    """Trigger frames that waited 40 ms in the receive queue are 40 ms late, although the
    loop answers them at once; without kernel timestamps the same cycles are on time."""
    monkeypatch.setattr(loop, "rx_timestamps_from_kernel", lambda bus: True)
    bus = AgedBus(_channel(), age=0.040)
    node, finish = closed_loop(bus, contract, {"supervisor": {"overrun_cycles": 1000000}})
    time.sleep(0.6)
    st = finish()
    tm = node.timing
    assert tm.cycles > 50
    assert tm.late_cycles >= tm.cycles - 2  # every cycle answered a frame that arrived 40 ms before
    assert 38_000 < tm.worst_lateness_us < 60_000
    assert st.queued_frames == tm.cycles and 38_000 < st.queued_max_us < 60_000
    assert 38_000 < st.queued_sum_us / st.queued_frames < 45_000

    monkeypatch.setattr(loop, "rx_timestamps_from_kernel", lambda bus: False)
    bus = AgedBus(_channel(), age=0.040)
    node, finish = closed_loop(bus, contract, {"supervisor": {"overrun_cycles": 1000000}})
    time.sleep(0.6)
    st = finish()
    assert node.timing.cycles > 50 and st.queued_frames == 0
    assert node.timing.worst_lateness_us < 38_000  # the loop's own time only


def test_a_timestamp_from_a_stepped_clock_is_not_believed():
    m = can.Message(timestamp=time.time() - 3600.0)  # an hour "in the queue": the clock was set
    assert loop.queued_ns(m, time.time_ns()) == 0
    m = can.Message(timestamp=time.time() + 1.0)  # from the future
    assert loop.queued_ns(m, time.time_ns()) == 0
    m = can.Message(timestamp=0.0)
    assert loop.queued_ns(m, time.time_ns()) == 0
    now = time.time_ns()
    m = can.Message(timestamp=(now - 2_500_000) / 1e9)
    assert loop.queued_ns(m, now) == pytest.approx(2_500_000, abs=1000)


def test_bus_state_of_the_adapter_gives_bus_off_and_restart(contract):
    """python-can's BusState.ERROR (bus-off on IXXAT) is the BUS_OFF fault in the cycle
    after the poll; leaving it is the restart (counters re-synchronised)."""
    bus = StateBus(_channel())
    node, finish = closed_loop(bus, contract, {"supervisor": {"recovery": "auto", "recovery_s": 0.2}})
    try:
        time.sleep(0.5)
        assert node.sup.state == "READY" and node.bus_state == 0
        bus.bus_state = can.BusState.ERROR
        time.sleep(0.3)  # one poll (100 ms) and a cycle
        assert node.bus_state == 3 and node.sup.state == "FAULT" and node.sup.fault == "BUS_OFF"
        bus.bus_state = can.BusState.ACTIVE
        time.sleep(0.3)
        assert node.bus_state == 0 and node.restarts == 1
        time.sleep(0.6)
        assert node.sup.state == "READY"  # recovery: auto
    finally:
        finish()
    assert node.bus_errors["BUS_OFF"] == 1


def test_error_frames_of_other_adapters_are_counted_not_decoded(contract):
    """A frame with the SocketCAN bus-off bits from an adapter with its own layout does
    not put the node bus-off; on a bus that carries SocketCAN's layout it does."""
    for cls, bus_off in ((OtherLayoutBus, False), (AgedBus, True)):
        ch = _channel()
        bus = cls(ch)
        inj = can.Bus(interface="virtual", channel=ch)
        node, finish = closed_loop(bus, contract)
        try:
            time.sleep(0.4)
            errors_before = node.parser.bus.error_frames
            inj.send(errframes.error_frame(["BusOff"]))
            time.sleep(0.2)
            assert node.parser.bus.error_frames == errors_before + 1
            assert (node.bus_state == 3) is bus_off, cls.__name__
            assert (node.sup.fault == "BUS_OFF") is bus_off
        finally:
            finish()
            inj.shutdown()
