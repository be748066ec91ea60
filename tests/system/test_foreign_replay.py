"""abs-node replay on a real car's log (tests/data/rav4: a Toyota RAV4 2019, lossy capture)
through the RAV4 map and profile: vehicle: the report, the gaps, the gates."""

from __future__ import annotations

import json

import pytest

from ..conftest import ROOT, run_py

LOG = ROOT / "tests" / "data" / "rav4" / "rav4_2019_drive.log.gz"
MAP = ROOT / "configs" / "maps" / "rav4_2019.yaml"
CFG = ROOT / "configs" / "maps" / "vehicle_abs.yaml"


def replay_cli(*args, timeout=300):
    return run_py(["-m", "abs_node.cli", "replay", *map(str, args)], timeout=timeout)


@pytest.fixture(scope="module")
def bridged(tmp_path_factory):
    out = tmp_path_factory.mktemp("rav4")
    p = replay_cli(LOG, "--map", MAP, "--config", CFG, "--out", out, "--no-report", "--fail-on", "fault", "--fail-on", "activation")
    return p, out


def test_rav4_replays_without_activation_or_fault(bridged):
    p, out = bridged
    assert p.returncode == 0, p.stderr + p.stdout
    rep = json.loads((out / "report.json").read_text())
    assert rep["profile"] == "vehicle" and rep["period_ms"] == 10.0
    assert rep["activations"] == []
    assert [f for f in rep["faults"] if not f["in_capture_gap"]] == []
    assert all(d["in_capture_gap"] for d in rep["degraded"])
    assert rep["timeline"][-1]["state"] == "READY"
    assert "0 activations; 0 faults" in p.stdout


def test_rav4_gaps_are_found_and_listed(bridged):
    _, out = bridged
    cap = json.loads((out / "report.json").read_text())["capture"]
    assert cap["mode"] == "bridge" and cap["gaps"] > 200 and cap["longest_s"] > 0.6
    assert cap["bus_rate_per_s"] > 2 * cap["log_rate_per_s"]  # the capture holds a quarter of the bus
    assert len(cap["intervals_s"]) == cap["gaps"]
    src = json.loads((out / "report.json").read_text())["sources"]
    assert src["WHEEL_SPEEDS"]["cycle_ms"] == 10.0 and src["WHEEL_SPEEDS"]["cycle_from"] == "measured"
    assert src["VSC1S29"]["checks"] == ["checksum toyota"] and src["VSC1S29"]["rejected"] == 0


def test_rav4_estimate_against_the_cars_speed(bridged):
    _, out = bridged
    e = json.loads((out / "report.json").read_text())["estimate"]
    o = e["outside_gaps"]
    assert e["reference"] == "SPEED.SPEED" and o["compared"] > 500
    assert o["rms_error_pct"] < 2.0 and o["max_error_kmh"] < 2.0
    assert (out / "report.png").stat().st_size > 10_000 and "## Activations" in (out / "report.md").read_text()


def test_rav4_live_gaps_latch_a_fault_the_report_puts_in_a_gap(tmp_path):
    p = replay_cli(LOG, "--map", MAP, "--config", CFG, "--out", tmp_path, "--no-report", "--gaps", "live", "--fail-on", "fault")
    assert p.returncode == 0, p.stderr + p.stdout  # the fault is the capture's: not the gate's business
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["capture"]["mode"] == "live" and rep["faults"]
    assert all(f["in_capture_gap"] for f in rep["faults"]) and rep["faults"][0]["frames_before"]


def test_activation_gate_and_map_help(tmp_path):
    # antispin on, at a 1 % target: the car's wheels spread that much when driven; the gate says so
    cfg = tmp_path / "abs.yaml"
    cfg.write_text("profile: vehicle\nactivation: {antispin: true, slip_fraction: 0.1}\ncontroller: {supply_bar: 100}\n"
                   "front: {spin_target_slip: 0.01}\nrear: {spin_target_slip: 0.01}\n")
    p = replay_cli(LOG, "--map", MAP, "--config", cfg, "--fail-on", "activation")
    assert p.returncode == 1 and "--fail-on: " in p.stderr and "activation" in p.stderr, p.stderr + p.stdout
    h = replay_cli("--map-help")
    assert h.returncode == 0 and "reference:" in h.stdout and "checksum: {kind: toyota" in h.stdout
