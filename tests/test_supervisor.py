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

T_FAULT = 2.3
PERIOD = 0.005

CASES = [
    # kind, extra fault keys, expected code, periods allowed
    ("frames_stopped", {"message": "sensors"}, "WHEEL_SPEED_TIMEOUT", 3),
    ("frames_stopped", {"message": "VEHICLE_MOTION"}, "MOTION_TIMEOUT", 3),
    ("frames_stopped", {"message": "BRAKE_STATUS"}, "BRAKE_STATUS_TIMEOUT", 3),
    ("crc_corrupt", {"message": "WHEEL_SPEEDS"}, "E2E_CRC", 3),
    ("crc_corrupt", {"message": "VEHICLE_MOTION"}, "E2E_CRC", 3),
    ("counter_frozen", {"message": "WHEEL_SPEEDS"}, "E2E_COUNTER", 3),
    ("counter_jump", {"message": "BRAKE_STATUS"}, "E2E_COUNTER", 3),
    ("wrong_dlc", {"message": "WHEEL_SPEEDS"}, "WRONG_DLC", 3),
    ("wheel_quality", {"wheel": "rear"}, "WHEEL_SPEED_QUALITY", 3),
    ("accel_quality", {}, "ACCEL_QUALITY", 3),
    ("wheel_spike", {"wheel": "front", "value": 30.0}, "WHEEL_SPEED_IMPLAUSIBLE", 3),
    ("wheel_dropout", {"wheel": "front"}, "WHEEL_SPEED_IMPLAUSIBLE", 3),
    ("wheel_stuck", {"wheel": "rear"}, "WHEEL_SPEED_STUCK", 6),  # 5 identical readings in a row
    ("accel_bias_jump", {"value": 3.0}, "ACCEL_OUT_OF_RANGE", 3),
    ("accel_stuck", {}, "ACCEL_STUCK", 11),  # a frozen reading shows only by repeating (10 in a row)
]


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
    assert passive[idx[0]:].all(), "FAULT is latched: passive to the end"
    st = data["ABS_STATUS"]
    k = np.searchsorted(st.t, t_pass)
    return t_pass - T_FAULT, int(st.get("State")[k]), int(st.get("FaultCode")[k])


@pytest.mark.parametrize("kind,extra,code,periods", CASES, ids=[f"{c[0]}-{c[2]}" for c in CASES])
def test_fault_reaches_passive_in_time(tmp_path, contract, kind, extra, code, periods):
    data = fault_run(tmp_path, kind, extra)
    latency, state, fault = reaction(data)
    assert latency <= periods * PERIOD + 1e-3, latency
    assert contract.choice_name("ABS_STATUS", "State", state) == "FAULT"
    assert contract.choice_name("ABS_STATUS", "FaultCode", fault) == code
    # no command ever outside its limits
    cmd = data["VALVE_CMD"]
    for sig in ("ApplyDuty_F", "ReleaseDuty_F", "ApplyDuty_R", "ReleaseDuty_R"):
        assert cmd.get(sig).min() >= 0 and cmd.get(sig).max() <= 100


def test_loop_overrun_is_a_fault(contract):
    from abs_node.config import load_abs
    from abs_node.node import AbsNode
    from abs_common.wire import Encoder

    node = AbsNode(load_abs(), contract)
    enc = Encoder(contract, ["WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS"])
    sig = {
        "WHEEL_SPEEDS": {"WheelQual_F": 0, "WheelQual_R": 0, "WheelSpeed_F": 50.0, "WheelSpeed_R": 50.0},
        "VEHICLE_MOTION": {"AccelQual": 0, "DrumQual": 0, "AccelX": 0.0, "DrumSpeed": 15.0},
        "BRAKE_STATUS": {"PedalSwitch": 0, "MasterCylPressure": 0.0, "CaliperPressure_F": 0.0, "CaliperPressure_R": 0.0},
    }
    for k in range(10):
        now = k * 5_000_000
        for name in ("BRAKE_STATUS", "VEHICLE_MOTION", "WHEEL_SPEEDS"):
            s = dict(sig[name])
            if name == "VEHICLE_MOTION":
                s["AccelX"] = 0.001 * (k % 3)
            node.feed(enc.encode(name, s), now)
        node.step(now)
        node.timing.record(100.0, 500.0 if k >= 5 else -1.0)  # late from cycle 5 on
        if k < 7:
            assert node.sup.state != "FAULT"
    assert node.sup.state == "FAULT" and node.sup.fault == "LOOP_OVERRUN"
    assert node.passive_command().data[1] & 0x30 == 0  # Mode_F, Mode_R passive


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
