"""abs-testcell: the controller against the emulator, two processes on one bus, lock-step.

The paper's phenomena as numbers, computed from the recorded logs.
"""

from __future__ import annotations

import pytest

from abs_common.logs import read_log
from abs_testcell.report import compute

from ..conftest import run_py, wait_ready


def run(tmp_path, scenario, *bus):
    out = tmp_path / scenario
    p = run_py(["-m", "abs_testcell.cli", "run", scenario, "--out", str(out), "--no-plot", *bus], timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    m = compute(read_log(out / "run.log"))
    return m, out


def wheels(m, key):
    return [m["wheels"][w][key] for w in ("front", "rear")]


@pytest.fixture(scope="module")
def udp_runs(tmp_path_factory):
    import random

    base = tmp_path_factory.mktemp("closed_loop")
    port = random.randint(40000, 60000)
    res = {}
    for sc in ("fig5_dry_slip010", "fig5_dry_slip030", "no_abs_dry", "fig6_wet_slip050"):
        res[sc] = run(base, sc, "-i", "udp_multicast", "--bus-kwargs", f"port={port}")
    return res


def test_dry_010_smooth_and_efficient(udp_runs):
    m, out = udp_runs["fig5_dry_slip010"]
    assert m["run"]["efficiency"] >= 0.97
    assert max(wheels(m, "slip_rms_error")) < 0.03
    assert wheels(m, "lock_events") == [0, 0]
    assert m["speed_estimate"]["max_relative_error"] < 0.01
    assert (out / "report.json").exists() and (out / "abs_node.yaml").exists()


def test_dry_030_oscillates_more_than_010(udp_runs):
    m1, _ = udp_runs["fig5_dry_slip010"]
    m3, _ = udp_runs["fig5_dry_slip030"]
    assert min(wheels(m3, "slip_rms_error")) > 3 * max(wheels(m1, "slip_rms_error"))
    assert m3["run"]["efficiency"] < m1["run"]["efficiency"] - 0.05


def test_without_abs_the_wheels_lock(udp_runs):
    m, _ = udp_runs["no_abs_dry"]
    assert wheels(m, "lock_events") == [1, 1]
    assert max(wheels(m, "time_to_first_lock_s")) < 0.3  # at once
    assert m["run"]["efficiency"] < 0.75


def test_wet_050_tight_and_smooth(udp_runs):
    m, _ = udp_runs["fig6_wet_slip050"]
    assert max(wheels(m, "slip_rms_error")) < 0.03
    assert max(wheels(m, "pressure_tv_bar_per_s")) < 60
    assert wheels(m, "lock_events") == [0, 0]


def test_two_lockstep_runs_give_identical_logs(udp_runs, tmp_path, udp_port):
    _, out = udp_runs["fig5_dry_slip010"]
    _, again = run(tmp_path, "fig5_dry_slip010", "-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}")
    assert (out / "run.log").read_bytes() == (again / "run.log").read_bytes()


def test_inprocess_lockstep_log_equals_bus_log(udp_runs, tmp_path):
    from abs_testcell.inproc import run_inproc

    _, out = udp_runs["fig5_dry_slip010"]
    res = run_inproc("fig5_dry_slip010", tmp_path / "inproc")
    assert res.log_path.read_bytes() == (out / "run.log").read_bytes()


def test_the_car_two_processes_on_a_bus_equals_in_process(tmp_path, udp_port):
    """Fig. 8: the four-channel controller and the vehicle emulator as two processes; the
    log reads as the car's (its own DBC, picked from the frames) and equals the
    in-process lock-step log byte for byte."""
    from abs_common.logs import guess_contract
    from abs_testcell.inproc import run_inproc

    out = tmp_path / "fig8"
    p = run_py(["-m", "abs_testcell.cli", "run", "fig8_wet_concrete_35mph", "--out", str(out), "--no-plot",
                "-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}"], timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    c = guess_contract(out / "run.log")
    assert [ch.suffix for ch in c.channels] == ["_FL", "_FR", "_RL", "_RR"]
    m = compute(read_log(out / "run.log", c))
    assert m["run"]["efficiency"] >= 0.95
    assert [w["lock_events"] for w in m["wheels"].values()] == [0, 0, 0, 0]
    assert run_inproc("fig8_wet_concrete_35mph", tmp_path / "inproc").log_path.read_bytes() == (out / "run.log").read_bytes()


@pytest.mark.vcan
def test_closed_loop_over_vcan(tmp_path, vcan):
    m, out = run(tmp_path, "fig5_dry_slip010", "-i", "socketcan", "-c", vcan)
    assert m["run"]["efficiency"] >= 0.97
    assert wheels(m, "lock_events") == [0, 0]
    from abs_testcell.inproc import run_inproc

    assert run_inproc("fig5_dry_slip010", tmp_path / "inproc").log_path.read_bytes() == (out / "run.log").read_bytes()


@pytest.mark.vcan
def test_the_car_over_vcan(tmp_path, vcan):
    """The four-channel controller against the vehicle emulator on SocketCAN."""
    from abs_common.dbc import load_contract

    out = tmp_path / "fig8"
    p = run_py(["-m", "abs_testcell.cli", "run", "fig8_wet_concrete_35mph", "--out", str(out), "--no-plot",
                "-i", "socketcan", "-c", vcan], timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    m = compute(read_log(out / "run.log", load_contract("abs_vehicle.dbc")))
    assert m["run"]["efficiency"] >= 0.95
    assert [w["lock_events"] for w in m["wheels"].values()] == [0, 0, 0, 0]


def test_estimator_goal_with_bias_and_noise(tmp_path):
    """Dry stop from 40 mph, 0.02 g accelerometer bias plus sensor noise: the estimate
    stays within 1 % of the true speed down to 2 m/s (seeds 1 to 3)."""
    from abs_testcell.inproc import run_inproc

    from ..conftest import ROOT

    base = tmp_path / "b.yaml"
    text = (ROOT / "configs" / "scenarios" / "accel_bias.yaml").read_text()
    for seed in (1, 2, 3):
        base.write_text(f"seed: {seed}\n" + text)
        m = compute(read_log(run_inproc(str(base), tmp_path / f"s{seed}").log_path))
        assert m["speed_estimate"]["max_relative_error"] < 0.01, (seed, m["speed_estimate"])


def test_abs_node_sigterm_sends_passive_and_exits_0(tmp_path, udp_port):
    import subprocess
    import sys
    import time

    import can

    from abs_common.bus import BusSpec, open_bus

    from ..conftest import ROOT

    ready = tmp_path / "ready"
    bus, _ = open_bus(BusSpec("udp_multicast", "239.74.163.2", None, {"port": udp_port}))
    try:
        p = subprocess.Popen(
            [sys.executable, "-m", "abs_node.cli", "run", "-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}",
             "--ready-file", str(ready)], cwd=ROOT, stderr=subprocess.PIPE, text=True)
        wait_ready(p, ready)
        time.sleep(0.2)
        p.terminate()
        _, err = p.communicate(timeout=30)
        assert p.returncode == 0, err
        got = None
        for _ in range(50):
            m = bus.recv(timeout=0.2)
            if m is not None and m.arbitration_id == 0x0A0:
                got = m
                break
        assert got is not None, "no passive command on SIGTERM"
        assert got.data[1] & 0x30 == 0  # Mode_F and Mode_R PASSIVE
        assert isinstance(got, can.Message)
    finally:
        bus.shutdown()


def test_a_controller_that_dies_mid_run_ends_the_run_as_a_failure(tmp_path, udp_port):
    """Lock-step: with the controller gone the plant would wait out every cycle for a
    command; the runner sees the controller exit, stops the plant and fails at once."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from ..conftest import ROOT

    scen = tmp_path / "long.yaml"
    scen.write_text((ROOT / "configs/scenarios/realtime_10s.yaml").read_text().replace("duration_s: 10.0", "duration_s: 300"))
    out = tmp_path / "out"
    run = subprocess.Popen(
        [sys.executable, "-m", "abs_testcell.cli", "run", str(scen), "--out", str(out), "--no-plot",
         "-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        pid = None
        for _ in range(1200):  # the controller's pid, once the plant runs and frames are logged
            pids = _pids_with(f"--config\0{out}/abs_node.yaml")
            log = out / "run.log"
            if pids and log.exists() and log.stat().st_size > 50_000:
                pid = pids[0]
                break
            time.sleep(0.05)
        assert pid is not None, "the run never got going"
        os.kill(pid, signal.SIGKILL)
        _, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 1, err[-1500:]
    assert "error: abs-node exited (-9) during the run" in err, err[-1500:]
    assert not _pids_with(f"--config\0{out}/plant.yaml")  # the plant was stopped too


def _pids_with(arg: str) -> list[int]:
    """Processes whose command line (NUL-separated, from /proc) contains ``arg``."""
    from pathlib import Path

    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if arg in (d / "cmdline").read_bytes().decode(errors="replace"):
                    found.append(int(d.name))
            except OSError:
                continue
    return found
