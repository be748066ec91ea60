"""The speed estimator alone: a pure step on rim speeds, acceleration and pressures."""

from __future__ import annotations

import math

import pytest

from abs_node.config import load_abs
from abs_node.estimator import G, EstimatorState, SpeedEstimator

DT = 0.005


def run(est, st, cycles, v0, accel_true, bias_mps2, braked=(False, False), pedal=False, wheels=None):
    """``cycles`` steps of a vehicle decelerating at ``accel_true``; the wheels follow it
    (or ``wheels(k, v)`` gives their rim speeds); the accelerometer reads true + bias."""
    v = v0
    for k in range(cycles):
        v = max(0.0, v + accel_true * DT)
        rim = wheels(k, v) if wheels else (v, v)
        pressure = tuple(50.0 if b else 0.0 for b in braked)
        est.update(st, rim, accel_true + bias_mps2, pressure, braked, pedal, DT)
    return v


def test_free_rolling_learns_the_bias_and_tracks_the_wheels():
    est, st = SpeedEstimator(load_abs()), EstimatorState()
    v = run(est, st, 600, 17.88, 0.0, 0.02 * G)  # 3 s rolling at a steady speed, 0.02 g bias
    assert st.v == pytest.approx(v, abs=0.02)
    assert st.bias == pytest.approx(0.02 * G, rel=0.05) and st.corrected and st.confidence > 99.0
    assert st.sigma_v < 0.01 and math.sqrt(st.p_bb) < 0.005  # the filter knows what it learned


def test_braking_on_the_accelerometer_alone_keeps_the_learned_bias():
    est, st = SpeedEstimator(load_abs()), EstimatorState()
    run(est, st, 600, 17.88, 0.0, 0.02 * G)  # learn the bias first
    v0 = st.v
    # 2 s of braking at 6 m/s^2 with both wheels controlled (no reference): integration only,
    # the wheels far below the vehicle (slipping) do not pull the estimate down
    v = run(est, st, 400, v0, -6.0, 0.02 * G, braked=(True, True), pedal=True, wheels=lambda k, v: (0.8 * v, 0.8 * v))
    assert not st.corrected
    assert st.v == pytest.approx(v, abs=0.05)  # 12 m/s of speed lost, error from the bias's residue only
    assert 0.005 < st.sigma_v < 0.05 and st.confidence < 100.0  # the uncertainty grows on the accelerometer alone
    assert not st.probe  # a short stop needs no probe


def test_a_recovering_wheel_faster_than_the_estimate_lifts_it():
    est, st = SpeedEstimator(load_abs()), EstimatorState()
    run(est, st, 100, 15.0, 0.0, 0.0)
    st.v = 10.0  # the estimate has drifted low while braking
    est.update(st, (14.0, 9.0), 0.0, (50.0, 50.0), (True, True), True, DT)
    assert st.v == pytest.approx(14.0 / 1.005)


def test_far_off_estimate_snaps_to_free_wheels():
    """An estimate far from two free, steady wheels (start-up, after a long fault) is
    reset to them; a wheel that jumps is not free rolling and does not move it."""
    est, st = SpeedEstimator(load_abs()), EstimatorState()
    run(est, st, 10, 10.0, 0.0, 0.0)
    st.v = 5.0
    est.update(st, (10.0, 10.0), 0.0, (0.0, 0.0), (False, False), False, DT)
    assert st.v == 10.0
    est.update(st, (30.0, 30.0), 0.0, (0.0, 0.0), (False, False), False, DT)  # +20 m/s in 5 ms
    assert st.v == pytest.approx(10.0, abs=1e-6) and not st.corrected


def test_never_negative():
    est, st = SpeedEstimator(load_abs()), EstimatorState()
    run(est, st, 400, 0.5, -9.0, 0.0, braked=(True, True), pedal=True, wheels=lambda k, v: (0.0, 0.0))
    assert st.v == 0.0


def test_a_long_stop_asks_for_a_probe_and_the_free_rear_wheel_corrects_speed_and_bias():
    """40 s on the accelerometer alone with a bias learned from 0.5 s of rolling: the
    uncertainty passes the tolerance, the estimator asks for the rear wheel; released, it
    spins up to the vehicle's speed, and its measurement takes out the drift and the bias."""
    est, st = SpeedEstimator(load_abs()), EstimatorState()
    bias = 0.02 * G
    v = run(est, st, 100, 30.0, 0.0, bias)  # 0.5 s: a rough bias
    k, probed_at = 0, None
    while v > 6.0 and k < 10000:
        k += 1
        v = max(0.0, v - 0.8 * DT)
        if st.probe and probed_at is None:
            probed_at = v
        released = st.probe and probed_at is not None
        # the rear wheel: at slip 0.1 while controlled, spinning up to the speed over 40 ms once released
        rear = v if released and (st.probe_s > 0.04) else (v * 0.9 + (0.1 * v * st.probe_s / 0.04 if released else 0.0))
        est.update(st, (0.9 * v, rear), -0.8 + bias, (10.0, 0.0 if released else 10.0), (True, not released), True, DT)
        if probed_at is not None and not st.probe:
            break
    assert probed_at is not None and st.probes == 1
    assert st.v == pytest.approx(v, abs=0.05)  # drift taken out
    assert st.bias == pytest.approx(bias, abs=0.005)  # and the bias, from the drift over the time since


def test_a_probed_wheel_still_held_by_a_low_mu_roads_last_bars_measures_nothing():
    """On a low-mu road a bar or two still hold a released wheel at about 1 % slip (a slow
    valve's probe at mu 0.08: 1.7 bar, 0.19 m/s slow). The probed wheel, braked with 9 bar
    as the probe began, measures the speed only once its pressure is below
    probe_free_share of that."""
    cfg = load_abs()
    est, st = SpeedEstimator(cfg), EstimatorState()
    bias = 0.02 * G
    v = run(est, st, 100, 30.0, 0.0, bias)
    k = 0
    while not st.probe and k < 20000:  # braking on the accelerometer alone until a probe is asked for
        k += 1
        v = max(0.0, v - 0.8 * DT)
        est.update(st, (0.9 * v, 0.9 * v), -0.8 + bias, (9.0, 9.0), (True, True), True, DT)
    assert st.probe
    err_before = st.v - v

    def probe_cycles(n, rear_of, pressure):
        nonlocal v
        for _ in range(n):
            v = max(0.0, v - 0.8 * DT)
            est.update(st, (0.9 * v, rear_of(v)), -0.8 + bias, (9.0, pressure), (True, False), True, DT)

    probe_cycles(1, lambda v: 0.9 * v, 9.0)  # the release begins from 9 bar
    probe_cycles(8, lambda v: 0.9 * v + 0.09 * v * 0.5, 5.0)  # spinning up (past 0.3 g relative)
    probe_cycles(20, lambda v: 0.99 * v, 1.7)  # 1 % slow, held by 1.7 bar: below free_rolling_bar
    assert st.probe and st.v - v == pytest.approx(err_before, abs=0.02)  # not measured: it kept its drift
    assert abs(st.v - 0.99 * v) > 0.05
    probe_cycles(20, lambda v: v, 0.3)  # free below 5 % of 9 bar
    assert not st.probe and st.v == pytest.approx(v, abs=0.03)
