"""The supervisor alone: its rules on a real parser fed with encoded frames."""

from __future__ import annotations

import pytest

from abs_common.wire import Encoder, Parser
from abs_node.config import load_abs
from abs_node.supervisor import FAULT_CODES, Link, Supervisor, SupervisorState

P = 5_000_000  # ns, one period
SENSORS = ("WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS")


class Rig:
    """A parser fed like the node's, a supervisor, and frames from an encoder."""

    def __init__(self, contract, **cfg_over):
        self.cfg = load_abs(None, cfg_over, "test") if cfg_over else load_abs()
        self.parser = Parser(contract, SENSORS)
        self.enc = Encoder(contract, SENSORS)
        self.sup = Supervisor(self.cfg, SENSORS)
        self.st = SupervisorState()
        self.k = 0
        self.omega = 50.0

    def cycle(self, *, omega=None, accel=-0.3, pedal=1, skip=(), link=Link(), **flags):
        now = self.k * P
        w = self.omega + 0.01 * (self.k % 5) if omega is None else omega  # a healthy sensor's readings differ
        frames = {
            "WHEEL_SPEEDS": {"WheelQual_F": flags.get("wq", 0), "WheelQual_R": 0, "WheelSpeed_F": w, "WheelSpeed_R": w},
            "VEHICLE_MOTION": {"AccelQual": flags.get("aq", 0), "DrumQual": 0, "AccelX": accel + 0.0001 * (self.k % 7), "DrumSpeed": 15.0},
            "BRAKE_STATUS": {"PedalSwitch": pedal, "MasterCylPressure": 50.0 * pedal, "CaliperPressure_F": 50.0 * pedal, "CaliperPressure_R": 50.0 * pedal},
        }
        for name, sig in frames.items():
            if name not in skip:
                self.parser.feed(self.enc.encode(name, sig), now)
        self.sup.check(self.st, self.parser, now, True, w * 0.3, (pedal > 0, pedal > 0), (False, False), False, 0.005, link)
        self.k += 1
        return self.st


def test_init_until_every_input_was_seen_then_ready(contract):
    r = Rig(contract)
    assert r.cycle(skip=("BRAKE_STATUS",)).state == "INIT"
    assert r.cycle().state == "READY"


@pytest.mark.parametrize("missing,code", [("WHEEL_SPEEDS", "WHEEL_SPEED_TIMEOUT"), ("VEHICLE_MOTION", "MOTION_TIMEOUT"), ("BRAKE_STATUS", "BRAKE_STATUS_TIMEOUT")])
def test_timeout_after_three_cycle_times(contract, missing, code):
    r = Rig(contract)
    for _ in range(5):
        r.cycle()
    for k in range(3):  # 15 ms without the message: still within 3 cycle times
        assert r.cycle(skip=(missing,)).state == "READY", k
    st = r.cycle(skip=(missing,))
    assert (st.state, st.fault) == ("FAULT", code)


@pytest.mark.parametrize("link,code", [(Link(bus_off=True), "BUS_OFF"), (Link(foreign_frames=1), "FOREIGN_SENDER"), (Link(tx_fail_streak=3), "TX_FAILURE")])
def test_link_faults_are_the_supervisors(contract, link, code):
    r = Rig(contract)
    r.cycle()
    st = r.cycle(link=link)
    assert (st.state, st.fault) == ("FAULT", code)


def test_foreign_frames_only_counted_when_configured(contract):
    r = Rig(contract, supervisor={"foreign_sender": "count"})
    r.cycle()
    assert r.cycle(link=Link(foreign_frames=5)).state == "READY"


def test_quality_bits_trip_in_the_same_cycle(contract):
    r = Rig(contract)
    r.cycle()
    st = r.cycle(wq=1)
    assert (st.fault, st.fault_wheel) == ("WHEEL_SPEED_QUALITY", 1)


def test_implausible_wheel_step(contract):
    r = Rig(contract)
    r.cycle()
    r.cycle()
    st = r.cycle(omega=80.0)  # +30 rad/s in 5 ms: 1800 m/s^2 at the rim
    assert (st.fault, st.fault_wheel) == ("WHEEL_SPEED_IMPLAUSIBLE", 1)


def test_stuck_wheel_needs_five_repeats_while_decelerating(contract):
    r = Rig(contract)
    for k in range(5):
        r.cycle(omega=50.0 - 0.2 * k)
    states = [r.cycle(omega=49.0).state for _ in range(6)]
    assert states[:4] == ["READY"] * 4 and r.st.fault == "WHEEL_SPEED_STUCK"


def test_latched_fault_recovers_only_at_standstill_with_the_pedal_released(contract):
    r = Rig(contract)
    r.cycle()
    r.cycle(wq=1)
    for _ in range(300):  # 1.5 s: rolling, pedal released: latched
        r.cycle(pedal=0)
    assert r.st.state == "FAULT"
    for _ in range(199):  # standstill, released: 1 s of good input (recovery_s) is needed
        r.cycle(omega=0.0, pedal=0, accel=0.0)
    assert r.st.state == "FAULT"
    for _ in range(3):
        r.cycle(omega=0.0, pedal=0, accel=0.0)
    assert (r.st.state, r.st.fault) == ("READY", "NONE")


def test_every_dbc_fault_code_can_be_latched(contract):
    """The DBC's value table and the supervisor's codes are the same set."""
    table = set(contract.message("ABS_STATUS").signals["FaultCode"].choices.values()) - {"NONE"}
    assert table == set(FAULT_CODES)
