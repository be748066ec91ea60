"""The paper's Fig. 8 on the four-wheel car: the controller's four channels against the
vehicle emulator, in lock-step without a bus (the same frames as on the bus), read back
from the recorded log as the report reads it.

- wet concrete from 35 mph (the paper's test): no wheel locks above 2 m/s, the slip of
  every wheel tracks its target, window efficiency >= 0.95 with the speed estimated
  from the wheels and the accelerometer (the paper's indirect reference);
- without ABS all four wheels lock;
- split mu: rear select-low keeps the car straighter than four independent channels.
"""

from __future__ import annotations

import numpy as np
import pytest

from abs_common.logs import read_log
from abs_testcell import report
from abs_testcell.inproc import run_inproc


def metrics(tmp_path, scenario, tag="", **kw):
    res = run_inproc(scenario, tmp_path / (scenario + tag), **kw)
    data = read_log(res.log_path, res.node.contract)
    assert len(data.contract.channels) == 4
    m = report.compute(data)
    m["data"] = data
    return m


def test_fig8_wet_concrete_four_wheels(tmp_path):
    m = metrics(tmp_path, "fig8_wet_concrete_35mph")
    r = m["run"]
    assert r["stopped"] and r["initial_speed_mps"] == pytest.approx(15.65, abs=0.05)
    assert r["efficiency"] >= 0.95, r
    wheels = m["wheels"]
    assert set(wheels) == {"front_left", "front_right", "rear_left", "rear_right"}
    for name, w in wheels.items():
        assert w["lock_events"] == 0, (name, w)
        assert w["control_start_s"] is not None, name
        assert w["slip_rms_error"] < 0.05, (name, w["slip_rms_error"])  # measured 0.005-0.006 (0.005-0.034 before 82d77df)
    se = m["speed_estimate"]
    assert se["max_abs_error_mps"] < 0.5, se


def test_without_abs_every_wheel_locks(tmp_path):
    m = metrics(tmp_path, "vehicle_no_abs_wet")
    for name, w in m["wheels"].items():
        assert w["lock_events"] >= 1, (name, w)
    with_abs = metrics(tmp_path, "fig8_wet_concrete_35mph")
    assert m["run"]["stopping_distance_m"] > 1.05 * with_abs["run"]["stopping_distance_m"]


def test_split_mu_select_low_keeps_the_car_straighter(tmp_path):
    ind = metrics(tmp_path, "vehicle_split_mu")
    sl = metrics(tmp_path, "vehicle_split_mu", "_sl", abs_overrides={"controller": {"rear_select_low": True}})
    # select-low: one command for both rear valves; individual: each its own
    for m, same in ((sl, True), (ind, False)):
        cmd = m["data"]["VALVE_CMD"]
        on = cmd.get("Mode_RL") > 0.5
        assert on.sum() > 100
        assert np.array_equal(cmd.get("Duty_RL")[on], cmd.get("Duty_RR")[on]) == same
    for m in (ind, sl):
        assert m["run"]["stopped"]
        assert all(w["lock_events"] == 0 for w in m["wheels"].values()), m["wheels"]
    yi, ys = abs(ind["vehicle"]["peak_yaw_rate_deg_s"]), abs(sl["vehicle"]["peak_yaw_rate_deg_s"])
    assert ys < yi, (ys, yi)
    # the price: a longer stop (the high-mu rear wheel brakes at the low-mu wheel's level)
    assert sl["run"]["stopping_distance_m"] >= ind["run"]["stopping_distance_m"]


def test_select_low_needs_four_channels():
    from abs_common.config import ConfigError
    from abs_node.config import load_abs
    from abs_node.node import AbsNode

    with pytest.raises(ConfigError, match="rear_select_low needs a car's four channels"):
        AbsNode(load_abs(None, {"controller": {"rear_select_low": True}}))


def test_a_stuck_rear_right_sensor_on_the_car_names_its_wheel(tmp_path):
    scen = tmp_path / "fault.yaml"
    scen.write_text(
        "description: car, the rear right wheel sensor sticks mid-stop\nplant_preset: sedan\nduration_s: 3.0\n"
        "initial_speed_mps: 15.65\npedal: {apply_at_s: 1.0, ramp_s: 0.05}\nsurfaces: {front: wet_concrete, rear: wet_concrete}\n"
        "controller: {dbc: dbc/abs_vehicle.dbc, rear: {brake_gain_nm_per_bar: 8.0}}\n"
        "faults:\n  - {kind: wheel_stuck, wheel: rear_right, at_s: 2.0}\nexpect_faults: [WHEEL_SPEED_STUCK]\n"
    )
    res = run_inproc(str(scen), tmp_path / "run")
    data = read_log(res.log_path, res.node.contract)
    c = data.contract
    st = data["ABS_STATUS"]
    k = np.nonzero(st.get("State") == c.choices("ABS_STATUS", "State")["FAULT"])[0]
    assert len(k), "the stuck sensor latched no fault"
    t_fault = st.t[k[0]]
    assert 2.0 < t_fault <= 2.06, t_fault  # within 60 ms of a wheel stuck under control
    assert c.choice_name("ABS_STATUS", "FaultCode", int(st.get("FaultCode")[k[0]])) == "WHEEL_SPEED_STUCK"
    assert st.get("FaultWheel")[k[0]] == 8  # bit 3: rear right
    cmd = data["VALVE_CMD"]
    after = cmd.t > t_fault + 0.006
    for sfx in ("_FL", "_FR", "_RL", "_RR"):
        assert np.all(cmd.get("Mode" + sfx)[after] == 0)  # every valve passive: base braking


def test_a_car_log_replays_bit_exact(tmp_path):
    import sys
    import subprocess

    res = run_inproc("fig8_wet_concrete_35mph", tmp_path / "run")
    p = subprocess.run([sys.executable, "-m", "abs_node.cli", "replay", str(res.log_path), "--config", str(tmp_path / "run" / "abs_node.yaml")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-1500:]
    out = p.stdout + p.stderr
    assert "AGREE" in out and "bit-exact yes" in out, out[-800:]


def test_a_four_channel_node_steps_before_its_brake_frames_came():
    # a car's node whose wheel-speed frame arrives first (live, or a capture's start)
    from abs_node.config import load_abs
    from abs_node.node import AbsNode

    node = AbsNode(load_abs(None, {"dbc": "dbc/abs_vehicle.dbc"}))
    assert node.n == 4
    frames = node.step(0)
    assert [f.arbitration_id for f in frames][-1] == node.contract.message("VALVE_CMD").frame_id
    assert node.sup.state == "INIT"
