"""Fail-safe: every fault kind ends in passive valves, with the right fault code, in time.

Each case runs the controller against the emulator in lock-step without a bus
(the same frames as on the bus) with one fault injected at 2.3 s, while ABS
control is active, and reads the reaction from the recorded log.
"""

from __future__ import annotations

import numpy as np
import pytest

from abs_testcell.inproc import run_inproc
from abs_common.logs import read_log
from abs_testcell import report
from abs_testcell.faultmatrix import FAULTS

T_FAULT = 2.3
PERIOD = 0.005

# the fault catalogue (abs_testcell.faultmatrix.FAULTS): each fault the controller itself
# detects from its inputs, injected at 2.3 s while ABS control is active
CASES = [f for f in FAULTS if f.kind not in ("command_loss", "bus_error")]


def fault_run(tmp_path, kind, extra):
    fault = {"kind": kind, "at_s": T_FAULT, **extra}
    body = "\n".join(f"    {k}: {v}" for k, v in fault.items())
    scen = tmp_path / "fault.yaml"
    scen.write_text(
        "description: fault case\nduration_s: 2.6\nend: duration\n"
        "pedal: {apply_at_s: 1.5, ramp_s: 0.05}\n"
        f"faults:\n  - \n{body}\n".replace("  - \n    ", "  - ", 1)
    )
    res = run_inproc(str(scen), tmp_path / "run")
    return read_log(res.log_path)


def reaction(data):
    cmd = data["VALVE_CMD"]
    passive = (cmd.get("Mode_F") < 0.5) & (cmd.get("Mode_R") < 0.5)
    before = cmd.t < T_FAULT
    assert not passive[before][-20:].any(), "ABS control must be active before the fault"
    idx = np.nonzero(passive & ~before)[0]
    assert len(idx), "never went passive"
    t_pass = cmd.t[idx[0]]
    assert passive[idx[0]:].all(), "passive to the end (FAULT is latched; a lasting timeout latches it)"
    st = data["ABS_STATUS"]
    k = np.searchsorted(st.t, t_pass)
    return t_pass - T_FAULT, int(st.get("State")[k]), int(st.get("FaultCode")[k])


@pytest.mark.parametrize("fault", CASES, ids=[f.name for f in CASES])
def test_fault_reaches_passive_in_time(tmp_path, contract, fault):
    data = fault_run(tmp_path, fault.kind, fault.extra)
    latency, state, code = reaction(data)
    assert latency <= fault.periods * PERIOD + 1e-3, latency
    name = contract.choice_name("ABS_STATUS", "State", state)
    assert contract.choice_name("ABS_STATUS", "FaultCode", code) in fault.codes
    if fault.kind == "frames_stopped":  # a timeout: DEGRADED at once, FAULT once it lasts (timeout_latch_ms)
        assert name == "DEGRADED"
        st = data["ABS_STATUS"]
        states = [contract.choice_name("ABS_STATUS", "State", int(x)) for x in st.get("State")[st.t >= T_FAULT + latency + 0.1 + 2 * PERIOD]]
        assert states and set(states) - {"SHUTDOWN"} == {"FAULT"}, set(states)
    else:
        assert name == "FAULT"
    # no command ever outside its limits
    cmd = data["VALVE_CMD"]
    for sig in ("ApplyDuty_F", "ReleaseDuty_F", "ApplyDuty_R", "ReleaseDuty_R"):
        assert cmd.get(sig).min() >= 0 and cmd.get(sig).max() <= 100


PERIOD_NS = round(PERIOD * 1e9)


class _RollingNode:
    """A node fed the frames of a vehicle rolling free (no pedal), one cycle at a time, with
    the loop's lateness recorded by hand."""

    def __init__(self, contract) -> None:  # noqa: ANN001
        from abs_common.wire import Encoder
        from abs_node.config import load_abs
        from abs_node.node import AbsNode

        self.node = AbsNode(load_abs(), contract)
        self.enc = Encoder(contract, ["WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS"])
        self.sig = {
            "WHEEL_SPEEDS": {"WheelQual_F": 0, "WheelQual_R": 0, "WheelSpeed_F": 50.0, "WheelSpeed_R": 50.0},
            "VEHICLE_MOTION": {"AccelQual": 0, "DrumQual": 0, "AccelX": 0.0, "DrumSpeed": 15.0},
            "BRAKE_STATUS": {"PedalSwitch": 0, "MasterCylPressure": 0.0, "CaliperPressure_F": 0.0, "CaliperPressure_R": 0.0},
        }

    def cycle(self, k: int, lateness_us: float) -> None:
        """Cycle ``k``: its frames, the step on the trigger, its lateness recorded."""
        now = k * PERIOD_NS
        for name in ("BRAKE_STATUS", "VEHICLE_MOTION", "WHEEL_SPEEDS"):
            s = dict(self.sig[name])
            if name == "VEHICLE_MOTION":
                s["AccelX"] = 0.001 * (k % 3)
            self.node.feed(self.enc.encode(name, s), now)
        self.node.step(now)
        self.node.timing.record(100.0, lateness_us)


def test_loop_overrun_is_a_fault(contract):
    r = _RollingNode(contract)
    node = r.node
    for k in range(10):
        r.cycle(k, 500.0 if k >= 5 else -1.0)  # late from cycle 5 on
        if k < 7:
            assert node.sup.state != "FAULT"
    assert node.sup.state == "FAULT" and node.sup.fault == "LOOP_OVERRUN"
    assert node.passive_command().data[1] & 0x30 == 0  # Mode_F, Mode_R passive


def test_one_late_cycle_before_silence_is_a_timeout_not_an_overrun(contract):
    """Seen in CI: the plant killed mid-stop right after one late cycle; the watchdog steps
    that followed counted that cycle again and again and LOOP_OVERRUN beat the timeout."""
    r = _RollingNode(contract)
    node = r.node
    for k in range(6):
        r.cycle(k, 500.0 if k == 5 else -1.0)  # the last trigger cycle was late
    codes = []
    for j in range(1, 8):  # silence: the watchdog steps on the period, nothing recorded
        node.step((5 + j) * PERIOD_NS)
        codes.append(node.sup.fault)
    assert "LOOP_OVERRUN" not in codes, codes
    assert node.sup.state in ("DEGRADED", "FAULT") and node.sup.fault.endswith("TIMEOUT"), (node.sup.state, node.sup.fault)


def test_recovery_after_fault_needs_standstill_and_pedal_release(tmp_path):
    scen = tmp_path / "rec.yaml"
    scen.write_text(
        "duration_s: 9.0\nend: duration\npedal: {apply_at_s: 1.5, ramp_s: 0.05, release_at_s: 7.5}\n"
        "faults:\n  - {kind: crc_corrupt, message: WHEEL_SPEEDS, at_s: 2.3, duration_s: 0.05}\n"
    )
    data = read_log(run_inproc(str(scen), tmp_path / "run").log_path)
    st = data["ABS_STATUS"]
    state = st.get("State")
    t = st.t
    assert (state[(t > 2.4) & (t < 8.5)] == 3).all()  # latched through the stop and until recovery_s after release
    assert state[-2] == 1  # READY once at standstill with the pedal released for recovery_s (1 s)
    assert state[-1] == 4  # then SHUTDOWN: the node's goodbye as it is stopped
    m = report.compute(data)
    assert m["run"]["stopped"]
