"""Commissioning on every member of the plant family: the constants found are within
15 % of the plant's true ones (b3, the actuator's torque rates, the peak slip), the
radius within 2 %, the delay and lag within half a period where the pressure sensor can
see them."""

from __future__ import annotations

import math

import pytest
import yaml

from abs_common import config as cfgmod
from abs_common.logs import read_log
from abs_node.config import load_abs
from abs_node.identify import fragment, identify
from abs_testcell.inproc import run_inproc
from plant_node.config import PlantConfig, plants_dir, resolve_surface

from ..conftest import ROOT, run_py

# the test cell's family (commissioning lifts a wheel off the drum: a car's presets have none)
MEMBERS = sorted(p.stem for p in plants_dir().glob("*.yaml") if "kind: vehicle" not in p.read_text())
TOL = 0.15


def true_rates(plant: PlantConfig, wheel: str, lo: float, hi: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """(apply, release) (min, max) torque rates at full duty, N m/ms, over [lo, hi] bar."""
    hy = plant.hydraulics
    if hy.model == "rate":
        return (hy.apply_rate_nm_per_ms,) * 2, (hy.release_rate_nm_per_ms,) * 2
    kb = getattr(plant, wheel).brake_gain_nm_per_bar
    ps = [lo + (hi - lo) * k / 200 for k in range(201)]
    ap = [kb * hy.apply_coeff * (hy.master_max_bar - p) / math.sqrt(hy.master_max_bar - p + hy.laminar_bar) / 1000 for p in ps]
    rl = [kb * hy.release_coeff * (p - hy.reservoir_bar) / math.sqrt(p - hy.reservoir_bar + hy.laminar_bar) / 1000 for p in ps]
    return (min(ap), max(ap)), (min(rl), max(rl))


def commission(member: str, tmp_path):
    sc = yaml.safe_load((ROOT / "configs" / "scenarios" / "commissioning.yaml").read_text())
    sc["plant_preset"] = member
    path = tmp_path / f"{member}.yaml"
    path.write_text(yaml.safe_dump(sc))
    res = run_inproc(str(path), tmp_path / member)
    plant = cfgmod.build(PlantConfig, yaml.safe_load((tmp_path / member / "plant.yaml").read_text()), "plant")
    cfg = load_abs(tmp_path / member / "abs_node.yaml")
    return res, plant, cfg, sc


@pytest.mark.parametrize("member", MEMBERS)
def test_identification_within_15_percent(member, tmp_path):
    res, plant, cfg, sc = commission(member, tmp_path)
    found = identify(read_log(res.log_path), cfg)
    for i, wheel in enumerate(("front", "rear")):
        w, wc = found.wheels[i], getattr(plant, wheel)
        assert w.b3 == pytest.approx(1.0 / wc.inertia_kgm2, rel=TOL), (wheel, w)
        assert w.radius_m == pytest.approx(wc.radius_m, rel=0.02), (wheel, w)
        assert w.peak_slip == pytest.approx(resolve_surface(sc["surfaces"][wheel]).peak[0], rel=TOL), (wheel, w)
        (amin, amax), (rmin, rmax) = true_rates(plant, wheel, *w.pressure_range_bar)
        assert w.apply_nm_per_ms[0] == pytest.approx(amin, rel=TOL) and w.apply_nm_per_ms[1] == pytest.approx(amax, rel=TOL), (wheel, w)
        assert w.release_nm_per_ms[0] == pytest.approx(rmin, rel=TOL) and w.release_nm_per_ms[1] == pytest.approx(rmax, rel=TOL), (wheel, w)
        hy = plant.hydraulics
        lag = hy.lag_ms if hy.lag_ms is not None else 1000.0 / (2 * math.pi * hy.valve_bandwidth_hz)
        if amin * 1000 / wc.brake_gain_nm_per_bar * 0.005 >= 1.0:  # the sensor sees >= 1 bar a period
            total = lag + plant.timing.command_latency_ms
            assert sum(w.delay_ms) == pytest.approx(total, abs=max(2.5, TOL * total)), (wheel, w.delay_ms, total)


def test_the_fragment_is_a_valid_controller_config(tmp_path):
    res, plant, cfg, _ = commission("rate_3", tmp_path)
    frag = fragment(identify(read_log(res.log_path), cfg), cfg)
    c = frag["controller"]
    assert c["beta_range"][1] == 1.2 and 0 < c["beta_range"][0] < 1.2
    assert c["ga_hat_nm_per_ms"] == pytest.approx(3.0 / 1.2, rel=TOL)  # the largest rate at beta 1.2
    built = cfgmod.build(type(cfg), cfgmod.deep_merge(cfgmod.to_dict(cfg), frag), "fragment")
    assert built.front.target_slip == pytest.approx(-0.1, rel=TOL)
    # the loop's delays for the gain design: the member's 4 ms solenoid, and at most a period
    # of dead time (the pressure is sampled once a period)
    assert c["actuator"]["lag_ms"] == pytest.approx(4.0, abs=1.5)
    assert 0.5 <= c["measurement_delay"] <= 1.5
    assert c["slip_filter"] == 0.5  # 3 N m/ms outruns the sensor's noise: no filter beyond the default


def test_a_slow_valve_gets_a_slip_filter_and_a_gain_for_it(tmp_path):
    from abs_node.design import resolve_kv_dt

    res, plant, cfg, _ = commission("rate_0p3", tmp_path)
    found = identify(read_log(res.log_path), cfg)
    assert all(w.speed_noise_rad_s and 0.005 < w.speed_noise_rad_s < 0.1 for w in found.wheels), [w.speed_noise_rad_s for w in found.wheels]
    frag = fragment(found, cfg)
    a = frag["controller"]["slip_filter"]
    assert 0.02 < a < 0.15  # 0.3 N m/ms: the noise's torque demand must stay within the valve's step
    # sized at the drum's speed there (40 mph); above it the controller filters harder
    assert frag["controller"]["slip_filter_speed_mps"] == pytest.approx(17.88, abs=0.1)
    built = cfgmod.build(type(cfg), cfgmod.deep_merge(cfgmod.to_dict(cfg), frag), "fragment")
    # the design's gain for that filtered loop, within the filter's damping bound (0.0511)
    kv = resolve_kv_dt(built)
    assert 0.002 < kv < 0.1 and kv / (1.0 + kv) ** 2 <= a, (kv, a)


def test_identify_command(tmp_path):
    res, _, _, _ = commission("drum", tmp_path)
    out = tmp_path / "constants.yaml"
    p = run_py(["-m", "abs_node.cli", "identify", str(res.log_path), "--config", str(tmp_path / "drum" / "abs_node.yaml"), "--out", str(out)])
    assert p.returncode == 0, p.stderr
    assert "b3 1/(kg m^2)" in p.stdout and "front" in p.stdout and "rear" in p.stdout
    frag = yaml.safe_load(out.read_text())
    assert frag["controller"]["b3_hat"] == pytest.approx(1.4, rel=TOL)
    # a log that is no commissioning run: one line, exit 1
    p = run_py(["-m", "abs_testcell.cli", "run", "fig5_dry_slip010", "--out", str(tmp_path / "f5"), "--no-plot"])
    q = run_py(["-m", "abs_node.cli", "identify", str(tmp_path / "f5" / "run.log")])
    assert q.returncode == 1 and q.stderr.strip().startswith("error:") and "no commissioning run: the controller ran the robust law" in q.stderr, q.stderr


@pytest.mark.parametrize("member, lo, hi", [("drum", 0.4, 0.8), ("sensor_ideal", 0.0, 0.2)])
def test_the_speed_readings_timing_for_the_peak_seeker(member, lo, hi, tmp_path):
    """A toothed sensor's reading is its speed's mean over the period before it (about half a
    period older than the pressure sampled with it); an ideal sensor's is instantaneous. The
    peak seeker pairs torque and deceleration by it (a wrong pairing biases its slope)."""
    res, _, cfg, _ = commission(member, tmp_path)
    found = identify(read_log(res.log_path), cfg)
    assert all(lo <= w.speed_delay_periods <= hi for w in found.wheels), [w.speed_delay_periods for w in found.wheels]
    assert lo <= fragment(found, cfg)["controller"]["peak_seeking"]["torque_align"] <= hi


@pytest.mark.parametrize("member, noisy", [("drum", False), ("sensor_noisy", True)])
def test_a_noisy_speed_reading_gets_the_seekers_band_limit_and_significance_test(member, noisy, tmp_path):
    """The peak seeker's road torque is the speed's central difference: 0.3 rad/s on each
    reading is about 31 N m of it, a 48-tooth sensor's about 8. Above NOISY_TORQUE_NM the
    fragment band-limits the slope's signals and tests the slope; below, the seeker is left
    as it is (the band's delay and the test cost the noise-free members' sharp peaks)."""
    res, _, cfg, _ = commission(member, tmp_path)
    found = identify(read_log(res.log_path), cfg)
    seek = fragment(found, cfg)["controller"]["peak_seeking"]
    if noisy:
        assert all(0.25 < w.speed_noise_rad_s < 0.35 for w in found.wheels), [w.speed_noise_rad_s for w in found.wheels]
        assert seek["band_hz"] == pytest.approx(4.0 * cfg.controller.peak_seeking.dither_hz) and seek["significance"] == 1.5
    else:
        assert "band_hz" not in seek and "significance" not in seek
