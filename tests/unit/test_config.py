"""Configs: typed, frozen, and every mistake is one line naming file, key and expectation."""

from __future__ import annotations

import dataclasses

import pytest

from abs_common import config as cfgmod
from abs_common.config import ConfigError
from abs_node.config import AbsConfig, load_abs
from plant_node.config import PlantConfig, Scenario, load_plant, load_scenario

from ..conftest import ROOT, run_py


def test_shipped_configs_and_scenarios_load():
    assert isinstance(load_abs(), AbsConfig)
    assert isinstance(load_plant(), PlantConfig)
    for path in sorted((ROOT / "configs" / "scenarios").glob("*.yaml")):
        sc, _ = load_scenario(str(path))
        assert isinstance(sc, Scenario) and sc.description
        load_plant(None, sc, str(path))
        load_abs(None, sc.controller, str(path))


def test_configs_are_frozen():
    cfg = load_abs()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.period_ms = 10  # type: ignore[misc]


CASES = [
    ("controller:\n  lawz: robust\n", "abs", "controller.lawz: unknown key"),
    ("period_ms: fast\n", "abs", "period_ms: expected a number, got 'fast'"),
    ("period_ms: 0.5\n", "abs", "period_ms: expected a value >= 1 and <= 100, got 0.5"),
    ("controller:\n  law: magic\n", "abs", "controller.law: expected one of"),
    ("controller:\n  kv_dt: 1.9\n", "abs", "kv*dt = 1.9 is outside the stability bound of Eq. 13b"),
    ("front:\n  surface: mud\n", "plant", "front.surface: unknown surface 'mud'"),
    ("hydraulics:\n  valve_bandwidth_hz: 80\n", "plant", "hydraulics.valve_bandwidth_hz: expected a value > 1 and < 50"),
    ("drum: [1, 2]\n", "plant", "drum: expected a mapping"),
    ("front:\n  radius_m: 0.3\n  radius_m: 0.31\n", "plant", "duplicate key 'radius_m'"),
    ("front:\n  radius_m: [0.3\n", "plant", "YAML syntax error: line 3"),
]


@pytest.mark.parametrize("text,kind,expected", CASES)
def test_config_errors_are_one_line(tmp_path, text, kind, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_abs(path) if kind == "abs" else load_plant(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(str(path))
    assert expected in msg


def test_scenario_errors(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("faults:\n  - {kind: wheel_dropout}\n")
    with pytest.raises(ConfigError, match=r"faults\[0\]\.at_s: missing"):
        load_scenario(str(p))
    p.write_text("surface_changes:\n  - {front: wet_drum}\n")
    with pytest.raises(ConfigError, match=r"surface_changes\[0\]: give exactly one of at_s and at_m"):
        load_scenario(str(p))
    with pytest.raises(ConfigError, match="no such scenario file"):
        load_scenario("no_such_scenario")


def test_kv_optimal_is_eq15_for_the_paper_model():
    from abs_node.design import resolve_kv_dt
    from abs_node.node import AbsNode

    cfg = cfgmod.build(AbsConfig, {"controller": {"kv_dt": "optimal", "actuator": {"model": "integrator"}, "beta_range": [0.2, 1.2]}}, "x")
    assert resolve_kv_dt(cfg) == pytest.approx((2 - 1.2) / 1.2)
    node = AbsNode(cfg)  # the law is built with it
    assert node.kv_dt == resolve_kv_dt(cfg) and node.law.kv == pytest.approx(node.kv_dt / 0.005)


@pytest.mark.parametrize(
    "cmd",
    [
        ["-m", "abs_node.cli", "run", "--config", "BAD"],
        ["-m", "plant_node.cli", "run", "--config", "BAD", "--scenario", "dry_peak"],
        ["-m", "abs_testcell.cli", "run", "BAD_SCENARIO", "--out", "OUT"],
    ],
)
def test_cli_config_error_exit_2_no_traceback(tmp_path, cmd):
    bad = tmp_path / "bad.yaml"
    bad.write_text("period_ms: -5\nhydraulics: {pwm_frequency_hz: 0}\n")
    args = [str(bad) if a == "BAD" else str(tmp_path / "out") if a == "OUT" else a for a in cmd]
    if "BAD_SCENARIO" in args:
        args[args.index("BAD_SCENARIO")] = str(bad)
    p = run_py(args, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(bad) in lines[0]
