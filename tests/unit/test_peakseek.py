"""The peak seeker on a wheel whose slip follows the target through a first-order loop,
on the emulator's tyre curves: it climbs to the peak, stays on a peak it starts at,
holds while the valve saturates and measures afresh after a jump of the road."""

from __future__ import annotations

import math

import numpy as np
import pytest

from abs_node.config import PeakSeekConfig, load_abs
from abs_node.controller import WheelController, make_law
from abs_node.inputs import Measurements
from abs_node.peakseek import PeakSeeker, SeekState
from plant_node.tyre import peak_surface

DT = 0.005
B3 = 1.4  # 1/(kg m^2)
FZ_R = 3000.0 * 0.3  # wheel load times radius, N m


def drive(surface, start: float, seconds: float, duty: float = 0.0, noise: float = 0.0, jump_at: float | None = None,
          after=None, seed: int = 1, relay: bool = False, spike_at: float | None = None, swing: float = 0.0,
          cfg: PeakSeekConfig | None = None):
    """Slip magnitude follows the seeker's target with a 15 ms lag; returns the target centres.
    ``noise``: the speed reading's white noise, rad/s (the sensor's: not in the wheel's motion);
    ``swing``: a 3 Hz swing of the slip around it, as a share (a limit cycle's, not the dither's)."""
    rng = np.random.default_rng(seed)
    cfg = cfg or PeakSeekConfig(enabled=True)
    seeker, st = PeakSeeker(cfg, B3, relay=relay), SeekState()
    x1, lam = 60.0, start
    seeker.start(st, start, x1 * (1 - lam))
    target = start
    centres = []
    omega_prev = x1 * (1 - lam)
    for k in range(int(seconds / DT)):
        t = k * DT
        surf = after if (jump_at is not None and t >= jump_at) else surface
        lam += (target * (1.0 + swing * math.sin(2.0 * math.pi * 3.0 * t)) - lam) * DT / 0.015
        x1 -= 0.6 * 9.81 / 0.3 * DT  # the vehicle decelerates
        omega = x1 * (1 - lam)
        road = FZ_R * float(surf.mu(lam))
        tb = road - (1.0 / B3) * (omega - omega_prev) / DT  # the brake torque that makes this motion
        omega_prev = omega
        omega += noise * rng.standard_normal()  # the reading
        if spike_at is not None and abs(t - spike_at) < DT / 2:
            tb += 1.5 * road  # one sample's pressure reading far off (a noisy sensor)
        target = seeker.step(st, 1 - omega / x1, tb, omega, DT, duty(k) if callable(duty) else duty)
        centres.append(st.lam_c)
    return np.array(centres)


@pytest.mark.parametrize("peak", [0.2, 0.25])
def test_climbs_to_a_peak_beyond_the_start(peak):
    surf = peak_surface(peak, 0.8)
    c = drive(surf, 0.1, 2.0)
    assert float(surf.mu(0.1)) < 0.9 * 0.8  # where it starts, a tenth of the force is lost
    # within 0.6 s on the curve's flat top: 98 % of the peak's force (the top is flat; the
    # seeker overshoots a little and stays where the slope is within its deadband)
    assert all(float(surf.mu(x)) > 0.98 * 0.8 for x in c[int(0.6 / DT):])


def test_stays_on_a_peak_it_starts_at():
    c = drive(peak_surface(0.1, 0.6), 0.1, 3.0, noise=0.02)
    assert np.all(np.abs(c - 0.1) < 0.025)


def test_comes_down_from_beyond_the_peak():
    c = drive(peak_surface(0.08, 0.6), 0.25, 3.0)
    assert c[-1] < 0.14


def test_holds_while_the_valve_saturates():
    c = drive(peak_surface(0.25, 0.8), 0.1, 2.0, duty=1.0)
    assert np.all(c == pytest.approx(0.1))


def test_a_slope_past_the_peak_brings_the_target_down_while_the_valve_saturates():
    """Held at a limit, the target never goes up (above); past the peak it still comes
    down, the stable side (a target above a sharp peak holds a fast valve in a limit cycle
    of full releases and reapplies: its limits are the curve's); not under a relay law."""
    c = drive(peak_surface(0.08, 0.6), 0.25, 3.0, duty=1.0, swing=0.3)
    assert c[-1] < 0.14
    c = drive(peak_surface(0.08, 0.6), 0.25, 3.0, duty=1.0, swing=0.3, relay=True)
    assert np.all(c == pytest.approx(0.25))
    c = drive(peak_surface(0.25, 0.8), 0.1, 2.0, duty=1.0, swing=0.3)  # below the peak: never up
    assert np.all(c == pytest.approx(0.1))


def test_a_duty_chattering_between_its_limits_is_no_valve_at_its_limit():
    """A noisy speed reading can throw the duty from full apply to full release and back
    (seen on a 1 N m/ms valve: 10 % of the cycles at a limit, the target held at 0.1 on a
    0.25 peak, 0.899 -> 0.991 with this rule); the valve follows the mean of such a duty,
    so the seeker still climbs. Held at one limit, it holds (above)."""
    surf = peak_surface(0.25, 0.8)
    c = drive(surf, 0.1, 2.0, duty=lambda k: 1.0 if k % 2 else -1.0)
    assert float(surf.mu(c[-1])) > 0.98 * 0.8
    # a relay law's duty is at its limits by design, thrown or held: the target holds
    c = drive(surf, 0.1, 2.0, duty=lambda k: 1.0 if k % 2 else -1.0, relay=True)
    assert np.all(c == pytest.approx(0.1))


def test_a_jump_of_the_road_is_not_a_slope():
    # dry to wet at 1 s: the force falls sixfold at the same slip; the target must not run off
    c = drive(peak_surface(0.1, 0.6), 0.1, 2.0, jump_at=1.0, after=peak_surface(0.1, 0.1))
    assert np.all(np.abs(c - 0.1) < 0.03)


def test_config_rejects_an_empty_range():
    with pytest.raises(ValueError, match="slip_range"):
        PeakSeekConfig(slip_range=(0.3, 0.1))


def test_dither_is_a_share_of_the_target():
    seeker, st = PeakSeeker(PeakSeekConfig(enabled=True), B3), SeekState()
    seeker.start(st, 0.2, 50.0)
    st.t = 1.0 / (4 * seeker.cfg.dither_hz)  # the sine's crest
    assert seeker.target(st) == pytest.approx(0.2 * (1 + seeker.cfg.dither))
    assert math.isclose(st.lam_c, 0.2)


def test_the_target_holds_below_the_seekers_minimum_speed():
    # below peak_seeking.min_speed_mps the wheel gives too few tooth edges for a slope
    cfg = load_abs(None, {"controller": {"peak_seeking": {"enabled": True, "min_speed_mps": 5.0}}}, "test")
    lw, _ = make_law(cfg)
    w = WheelController(cfg, cfg.front, 0, lw)
    r = cfg.front.radius_m

    def at(v, slip):
        om = v / r * (1 - slip)
        m = Measurements(fresh=True, complete=True, omega=(om, v / r), rim=(om * r, v), accel_mps2=-5.0,
                         pedal=True, pressure_bar=(60.0, 60.0), master_bar=60.0)
        return w.update(m, v, True)

    at(4.0, 0.12)
    assert w.active and w.seeker is not None
    steps = []
    orig = w.seeker.step
    w.seeker.step = lambda *a, **k: steps.append(1) or orig(*a, **k)
    for k in range(200):
        at(4.0 - 0.005 * k, 0.12 + 0.05 * math.sin(k / 3))
    assert steps == [] and w.braking_target == cfg.front.target_slip
    at(6.0, 0.12)
    assert steps == [1]


def _released(valve_rate: float, seconds: float, full_rate: float = 20.0, relay: bool = False, slip: float = 0.25,
              near_s: float = 0.2, jump: bool = False) -> tuple[list[float], PeakSeekConfig, int]:
    """The slip on its target of 0.1 for ``near_s``, then at ``slip`` with a full release every
    sample (a wheel running away past a sharp peak); ``jump``: the road's torque halves as the
    runaway begins and stays there (a new, slipperier surface). Returns the target centres and
    the sample the runaway begins at."""
    cfg = PeakSeekConfig(enabled=True)
    seeker, st = PeakSeeker(cfg, B3, valve_rate, full_rate, relay), SeekState()
    x1 = 60.0
    seeker.start(st, 0.1, x1 * 0.9)
    out = []
    k0 = int(near_s / DT)
    for k in range(int(seconds / DT)):
        lam, duty = (0.1, 0.0) if k < k0 else (slip, -1.0)
        road = 250.0 if jump and k >= k0 else 500.0
        seeker.step(st, lam, road, x1 * (1.0 - lam), DT, duty, 1000.0)  # a pedal of 1000 N m
        out.append(st.lam_c)
    return out, cfg, k0


def test_a_runaway_beyond_the_target_lowers_it():
    # seen in the family campaign: a peak at slip 0.05, mu 1.2; the target held at 0.1 and the
    # wheel ran away past the peak again and again with the valve at full release
    c, cfg, k0 = _released(20.0, 0.45)
    assert all(x == pytest.approx(0.1) for x in c[:k0])
    n = int(0.08 / DT)
    assert c[k0 + n] < 0.1 - 0.8 * cfg.rate_per_s * n * DT  # then down at about rate_per_s
    assert c[-1] == pytest.approx(cfg.slip_range[0])  # while it lasts, to the range's floor
    # the entry's own overshoot is not one: the slip has not yet been back near the target
    c, _, _ = _released(20.0, 0.45, near_s=0.0)
    assert all(x == pytest.approx(0.1) for x in c)
    # nor a slip a noisy reading's distance beyond it (seen on the noisy sensor: releases at
    # slip 0.10-0.13 on a target of 0.09 took a 30 m/s low-mu stop's target to 0.07, 0.981 -> 0.958)
    c, _, _ = _released(20.0, 0.45, slip=0.14)
    assert all(x == pytest.approx(0.1) for x in c)


def test_a_runaway_is_a_sustained_release_on_the_laws_slip():
    cfg = PeakSeekConfig(enabled=True)

    def run(duties, lam_law=None):
        seeker, st = PeakSeeker(cfg, B3, 20.0, 20.0), SeekState()
        seeker.start(st, 0.1, 54.0)
        for k in range(int(0.45 / DT)):
            near = k < int(0.2 / DT)
            seeker.step(st, 0.1 if near else 0.25, 500.0, 54.0 - (0.0 if near else 8.0), DT, 0.0 if near else duties(k), 1000.0,
                        None if near else lam_law)
        return st.lam_c

    assert run(lambda k: -0.6) < 0.07  # a partial release held: the slip ran away as well
    # one sample's release at a time (a noisy reading's: the valve follows its mean) is not one
    assert run(lambda k: -1.0 if k % 2 else 0.3) == pytest.approx(0.1)
    # nor a raw reading beyond while the law's filtered slip is not
    assert run(lambda k: -1.0, lam_law=0.12) == pytest.approx(0.1)


def test_the_runaway_a_new_surface_begins_with_is_not_the_curve():
    # a mu drop: the slip runs deep while the wheel recovers on the new surface; seen taking a
    # heavy wheel's target from the wet drum's peak at 0.11 to 0.05 (0.990 -> 0.985)
    c, _, k0 = _released(20.0, 0.6, jump=True)
    assert min(c) > 0.095  # a sample's step before the jump is seen
    assert all(x == pytest.approx(0.1) for x in c[k0 + 5:])  # then the new surface's start, and no lowering


def test_a_recovery_down_the_curves_rising_side_is_no_new_surface():
    # seen on a sharp peak (0.05): the wheel's recovery from each runaway, the slip falling to
    # 0.01 and the road's torque with it, taken for a new surface: the target back at the
    # configured 0.1 above the peak, and the next runaway
    cfg = PeakSeekConfig(enabled=True)
    seeker, st = PeakSeeker(cfg, B3, 20.0, 20.0), SeekState()
    omega = 50.0  # the speed steady: the road's torque is the brake's
    seeker.start(st, 0.1, omega)
    for k in range(int(0.3 / DT) + 16):
        runaway = k >= int(0.3 / DT)
        seeker.step(st, 0.25 if runaway else 0.1, 400.0 if runaway else 500.0, omega, DT, -1.0 if runaway else 0.0, 1000.0)
    # the recovery: slip and torque fall together, far from their means (the first sample's
    # torque is still the runaway's: the slope of its last sample)
    seeker.step(st, 0.01, 200.0, omega, DT, 1.0, 1000.0)
    lowered = st.lam_c
    assert lowered < 0.07
    for _ in range(12):
        seeker.step(st, 0.01, 200.0, omega, DT, 1.0, 1000.0)
    assert st.lam_c == pytest.approx(lowered)


def test_a_slow_valves_full_release_is_the_valves_not_the_curves():
    c, _, _ = _released(0.001, 0.45)  # a valve that cannot swing the dither's torque
    assert all(x == pytest.approx(0.1) for x in c)
    # nor one that takes longer than release_reach_s to take the pedal's 1000 N m away (1 N m/ms:
    # 1 s): seen lowering the target to the range's floor on a wet road (efficiency 0.62)
    c, _, _ = _released(20.0, 0.45, full_rate=1.0)
    assert all(x == pytest.approx(0.1) for x in c)


def test_a_relay_laws_full_release_is_its_design():
    # bang-bang releases in full whenever the slip is beyond the target: seen taking the
    # baselines' targets to the range's floor (bang-bang 0.770 -> 0.562 on the 0.25 peak)
    c, _, _ = _released(20.0, 0.45, relay=True)
    assert all(x == pytest.approx(0.1) for x in c)
    from abs_node.config import load_abs
    from abs_node.controller import make_law

    laws = {name: make_law(load_abs(None, {"controller": {"law": name}}, "test"))[0].relay
            for name in ("robust", "smc", "smc_boundary_layer", "bang_bang", "rule_based")}
    assert laws == {"robust": False, "smc": True, "smc_boundary_layer": False, "bang_bang": True, "rule_based": True}


def test_a_new_surface_starts_the_target_afresh():
    # seen in the family campaign: the target found on a wet drum (0.15-0.19) kept onto a dry
    # one whose peak is at 0.1, the slip past that peak (window efficiency 0.949 -> 0.989)
    c = drive(peak_surface(0.25, 0.3), 0.1, 2.2, jump_at=1.5, after=peak_surface(0.1, 0.8))
    assert c[int(1.49 / DT)] > 0.18  # it had climbed towards the old peak
    assert c[int(1.55 / DT)] == pytest.approx(0.1)  # confirmed within a few samples: the configured target
    assert np.all(np.abs(c[int(1.55 / DT):] - 0.1) < 0.03)

    # not under a relay law: its own apply and release phases make the road's torque jump
    # (seen: rule-based ABS 0.800 -> 0.788 over the family with the restart)
    c = drive(peak_surface(0.25, 0.3), 0.1, 2.2, jump_at=1.5, after=peak_surface(0.1, 0.8), relay=True)
    assert c[int(1.55 / DT)] > 0.15


def test_one_samples_jump_is_no_new_surface():
    # a road torque beyond the mean for one sample only is a noisy reading: the target found
    # stays (seen: sensor_noisy on the 0.25 peak, a restart on every such sample, 0.981 -> 0.953)
    c = drive(peak_surface(0.25, 0.3), 0.1, 2.0, spike_at=1.5)
    assert c[int(1.49 / DT)] > 0.18 and c[int(1.6 / DT)] > 0.18


def test_the_dither_takes_a_share_of_a_slow_valves_rate():
    # seen behind a 1 N m/ms valve on the 0.25 peak: the configured dither took the valve's
    # whole rate at speed, the duty at a limit in 0.148 of the cycles (0.090 with it shrunk)
    cfg = PeakSeekConfig(enabled=True)
    x1, lam, road = 60.0, 0.1, 500.0
    w_d = 2.0 * math.pi * cfg.dither_hz
    need = cfg.dither * w_d * (0.5 * road + x1 * lam * w_d / B3)  # N m/s, the configured dither's torque rate

    def swing(valve_nm_per_s: float) -> tuple[float, bool]:
        seeker, st = PeakSeeker(cfg, B3, valve_rate_nm_per_ms=valve_nm_per_s / 1000.0), SeekState()
        seeker.start(st, lam, x1 * (1 - lam))
        targets = [seeker.step(st, lam, road, x1 * (1 - lam), DT) for _ in range(int(0.2 / DT))]
        return max(abs(t / lam - 1.0) for t in targets), st.slow

    assert swing(need / 0.2) == (pytest.approx(cfg.dither, rel=0.01), False)  # a fast valve: the configured
    # the configured one would take 0.7 of the rate: shrunk to the 0.35 share, half of it
    assert swing(need / 0.7) == (pytest.approx(0.5 * cfg.dither, rel=0.01), False)
    assert swing(need / 1.2) == (0.0, True)  # more than the whole rate: slow, no dither


def test_below_a_peak_it_found_the_target_keeps_a_margin_that_grows_as_the_speed_falls():
    """The slip reading's error is about a fixed speed, so once the seeker has lowered the
    target (a peak at or below the configured one), the law holds it low_speed_margin_mps
    over the speed below, at most half of it; a target the seeker has not lowered (a peak
    beyond it: more slip is more force) keeps none."""
    cfg = PeakSeekConfig(enabled=True, low_speed_margin_mps=0.03)
    seeker, st = PeakSeeker(cfg, B3), SeekState()
    seeker.start(st, 0.1, 50.0)
    assert seeker.with_margin(st, 0.1, 3.0) == 0.1  # not lowered: no margin
    st.lam_c = 0.04  # lowered, as by a runaway past a 0.05 peak
    assert seeker.with_margin(st, 0.04, 15.0) == pytest.approx(0.04 - 0.002)
    assert seeker.with_margin(st, 0.04, 3.0) == pytest.approx(0.04 - 0.01)
    assert seeker.with_margin(st, 0.04, 1.0) == pytest.approx(0.02)  # at most half
    off = PeakSeeker(PeakSeekConfig(enabled=True, low_speed_margin_mps=0.0), B3)
    assert off.with_margin(st, 0.04, 3.0) == 0.04


def test_the_margin_is_the_target_the_law_holds_and_reports():
    """The wheel controller hands the law, and ABS_DIAG, the target with its margin."""
    cfg = load_abs(None, {"controller": {"peak_seeking": {"enabled": True}}}, "test")
    law, _ = make_law(cfg)
    wc = WheelController(cfg, cfg.front, 0, law)
    r = cfg.front.radius_m
    v = 3.0
    m = Measurements(True, True, cfg.dt, (v * 0.94 / r, v / r), (v * 0.94, v), -9.0, 0.0, True, (60.0, 40.0), 100.0)
    wc.update(m, v, True)  # activates (slip 0.06 beyond half the 0.1 target)
    assert wc.active
    wc.seek.lam_c = 0.06  # the seeker lowered the target
    wc.update(m, v, True)
    assert wc.target() == pytest.approx(-wc.seeker.with_margin(wc.seek, -wc.braking_target, v))
    assert abs(wc.target()) < abs(wc.braking_target) - 0.009


NOISY = PeakSeekConfig(enabled=True, band_hz=20.0, significance=1.5)  # identify.py's for a noisy reading


def test_a_noisy_readings_slope_is_measured_within_the_dithers_band():
    # 0.3 rad/s on each reading is about 30 N m of the road torque's central difference, a
    # tenth of it at mu 0.3: unfiltered, the jump test fires on it and restarts the averages
    # (seen: sensor_noisy's rear on the 0.25 peak, every 0.17 s, its target held at 0.1)
    surf = peak_surface(0.25, 0.3)
    held = [drive(surf, 0.1, 1.0, noise=0.3, seed=s)[-1] for s in range(1, 6)]
    assert min(held) < 0.12
    for seed in range(1, 6):
        c = drive(surf, 0.1, 3.0, noise=0.3, seed=seed, cfg=NOISY)
        assert c[int(1.0 / DT)] > 0.25, seed  # up the rising side within a second
        assert all(float(surf.mu(x)) > 0.98 * 0.3 for x in c[int(1.0 / DT):]), seed


def test_a_noisy_slope_on_a_low_mu_road_moves_no_target():
    # at mu 0.1 the same noise is a third of the road torque: every slope estimate is noise.
    # Band-limited alone, the target wanders on it; the significance test holds it
    surf = peak_surface(0.1, 0.1)
    band = PeakSeekConfig(enabled=True, band_hz=20.0)
    assert max(drive(surf, 0.1, 3.0, noise=0.3, seed=s, cfg=band).max() for s in range(1, 6)) > 0.15
    for seed in range(1, 6):
        c = drive(surf, 0.1, 3.0, noise=0.3, seed=seed, cfg=NOISY)
        assert np.all(np.abs(c - 0.1) < 0.012), (seed, c.min(), c.max())


def test_the_band_limit_keeps_a_noise_free_seeker_on_its_peaks():
    for peak in (0.1, 0.25):
        surf = peak_surface(peak, 0.8)
        c = drive(surf, 0.1, 3.0, cfg=NOISY)
        assert all(float(surf.mu(x)) > 0.98 * 0.8 for x in c[int(1.0 / DT):]), peak
