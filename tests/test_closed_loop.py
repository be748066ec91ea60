"""abs-testcell: the controller against the emulator, two processes on one bus, lock-step.

The paper's phenomena as numbers, computed from the recorded logs.
"""

from __future__ import annotations

import pytest

from abs_testcell.logdata import read_log
from abs_testcell.report import compute

from .conftest import run_py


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


@pytest.mark.vcan
def test_closed_loop_over_vcan(tmp_path, vcan):
    m, out = run(tmp_path, "fig5_dry_slip010", "-i", "socketcan", "-c", vcan)
    assert m["run"]["efficiency"] >= 0.97
    assert wheels(m, "lock_events") == [0, 0]
    from abs_testcell.inproc import run_inproc

    assert run_inproc("fig5_dry_slip010", tmp_path / "inproc").log_path.read_bytes() == (out / "run.log").read_bytes()
