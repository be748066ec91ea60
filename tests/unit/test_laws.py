"""The closed-loop theory of the paper, checked on the controller's own code.

The plant here is the paper's linear discrete model,
    lam(k+1) = lam(k) + dt*D2(k) - dt*(b3/x1)*Tb(k),
with the valve an integrator of gain ga (the torque reaches the commanded value
within the period), so beta = (b3*ga)/(b3_hat*ga_hat).
"""

from __future__ import annotations

import numpy as np
import pytest

from abs_node.control import WheelControlState
from abs_node.design import error_sum, optimal_kv_dt
from abs_node.stability import eq13b_bound, eq15_kv_dt

from abs_node.design import B3_HAT, DT, GA_HAT, X1, bisect, closed_loop, diverges, law  # noqa: E402,F401


def fitted_poles(e):
    # e(k+2) = a e(k+1) + c e(k)  ->  z^2 - a z - c
    A = np.column_stack([e[1:-1], e[:-2]])
    a, c = np.linalg.lstsq(A, e[2:], rcond=None)[0]
    return np.sort_complex(np.roots([1.0, -a, -c]))


@pytest.mark.parametrize("beta,kv_dt", [(0.3, 0.5), (0.5, 1.25), (1.5, 0.3), (0.8, 0.2)])
def test_simulated_poles_match_eq12(beta, kv_dt):
    e, _, _ = closed_loop(beta, kv_dt, n=40, e0=1e-5)
    e = e[:25]
    expected = np.sort_complex(np.roots([1.0, -((2 - beta) - kv_dt * beta), 1 - beta]))
    assert np.allclose(fitted_poles(e), expected, atol=1e-4), (fitted_poles(e), expected)


def test_stability_boundary_beta_2():
    b = bisect(lambda beta: diverges(beta, 0.01), 1.5, 2.5)
    assert b == pytest.approx(4 / (2 + 0.01), rel=0.02)  # Eq. 13b at kv*dt = 0.01, which tends to 2
    assert b == pytest.approx(2.0, rel=0.02)


@pytest.mark.parametrize("beta", [0.5, 1.0, 1.2, 1.6])
def test_stability_boundary_kv(beta):
    k = bisect(lambda kv: diverges(beta, kv), 0.01, 8.0)
    assert k == pytest.approx(eq13b_bound(beta), rel=0.02)


@pytest.mark.parametrize("beta", [0.5, 1.0, 1.5])
def test_error_bound_eq16(beta):
    kv = eq15_kv_dt(beta)
    rng = np.random.default_rng(1)
    db = 0.5  # D2 changes by at most 0.5 1/s per period
    steps = rng.choice([-db, db], size=400)
    e, _, _ = closed_loop(beta, kv, n=400, e0=0.0, d_steps=steps, ga_hat=1e6)
    bound = DT * db / beta if beta <= 1 else DT * db / (2 - beta)
    assert np.abs(e).max() <= bound * (1 + 1e-6)
    # the design's numerical criterion reproduces Eq. 16 for the paper's loop
    assert error_sum("integrator", 0.0, 0.0, 1.2, eq15_kv_dt(1.2), DT) == pytest.approx(1 / (2 - 1.2), rel=1e-3)


def test_zero_steady_state_error_under_constant_disturbance():
    steps = np.zeros(300)
    steps[10] = 5.0  # D2 steps once and stays
    e, _, _ = closed_loop(0.7, 0.8, n=300, e0=0.0, d_steps=steps)
    assert abs(e[11]) > 1e-3
    assert abs(e[-1]) < 1e-9


def test_anti_windup_keeps_w_consistent_and_recovers_fast():
    # the pedal allows only 300 N m while the target needs 800: saturated for 100 periods
    ctl = law(0.5)
    st = WheelControlState()
    ctl.start(st, 0, -0.1, X1, 300.0)
    b3, ga = B3_HAT, GA_HAT * 1000.0
    d = (b3 / X1) * 800.0
    lam, tb = -0.05, 300.0
    for k in range(160):
        tb_max = 300.0 if k < 100 else 2000.0
        u = ctl.step(st, lam, -0.1, X1, tb_max, DT)
        tb = min(tb_max, max(0.0, tb + ga * DT * u))
        lam = max(-1.0, min(0.0, lam + DT * d - DT * (b3 / X1) * tb))
        assert st.tbc <= tb_max + 1e-9
        assert st.w == pytest.approx(-(B3_HAT / X1) * st.tbc)  # w is the torque really commanded
        if k == 99:
            assert st.tbc == pytest.approx(300.0)
    assert abs(lam + 0.1) < 0.005  # tracking again within 60 periods of the ceiling lifting


def test_optimal_kv_for_modelled_loops_is_stable_and_smaller():
    for model in ("integrator_ramp", "integrator_lag"):
        k = optimal_kv_dt(model, 4.0, 1.5, 1.2, DT)
        assert 0 < k < eq15_kv_dt(1.2)
        assert np.isfinite(error_sum(model, 4.0, 1.5, 1.2, k, DT))


def test_a_heavier_slip_filter_gets_a_gain_within_its_damping_bound_that_settles():
    """The design models the slip filter itself, which the law's anti-windup low-passes its
    torque by: the gain stays where the filter and the law's integral action are damped
    0.5 or more (kv*dt/(1 + kv*dt)^2 <= alpha) and the loop settles."""
    alphas = (0.5, 0.2, 0.05, 0.02)
    ks = [optimal_kv_dt("integrator_ramp", 4.0, 0.5, 1.2, DT, a) for a in alphas]
    for a, k in zip(alphas, ks):
        assert 0.002 < k and k / (1 + k) ** 2 <= a * 1.001, (a, k)
        assert np.isfinite(error_sum("integrator_ramp", 4.0, 0.5, 1.2, k, DT, a))
    assert ks[2] < ks[0] and ks[3] < ks[2]  # a filter of 0.05 or 0.02: the bound, below the light filter's optimum


def _noisy_loop(alpha, sigma, as_delay=False, n=4000, seed=1):
    """Share of cycles at a duty limit: the robust law (integrator_ramp model, half a
    period of delay, slip filter ``alpha``, the designed gain) on the linear loop near its
    target, the slip read with white noise ``sigma``, on a valve of 1 N m/ms. ``as_delay``:
    the anti-windup takes the filter for a further delay of its mean lag instead."""
    from abs_node.control import SlipLaw

    kv_dt = optimal_kv_dt("integrator_ramp", 1.0, 0.5, 1.2, DT, alpha)
    delay, filt = (0.5 + (1 - alpha) / alpha, 1.0) if as_delay else (0.5, alpha)
    ctl = SlipLaw.from_params(law="robust", b3_hat=B3_HAT, ga_hat_nm_per_ms=1.0, kv=kv_dt / DT, smc_gain=1.0, boundary_layer=1.0,
                              model="integrator_ramp", lag_ms=1.0, dt=DT, measurement_delay=delay, edges_per_rev=0, slip_filter=filt)
    rng = np.random.default_rng(seed)
    st = WheelControlState()
    tb = 300.0
    ctl.start(st, 0, -0.1, X1, tb)
    d_eq = (B3_HAT / X1) * tb
    lam, lam_f, prev_avg, u_out = -0.1, -0.1, tb, []
    for _ in range(n):
        lam_f += alpha * (lam + sigma * rng.standard_normal() - lam_f)
        u = ctl.step(st, lam_f, -0.1, X1, 1e9, DT, min(delay, 3.0))
        tb1 = tb + 1000.0 * DT * u  # the valve: 1 N m/ms
        avg = 0.5 * (tb + tb1)
        lam += DT * d_eq - DT * (B3_HAT / X1) * (0.5 * avg + 0.5 * prev_avg)  # half a period late
        tb, prev_avg = tb1, avg
        u_out.append(u)
    return float(np.mean(np.abs(np.asarray(u_out[500:])) >= 0.999))


def test_the_anti_windup_low_passes_its_torque_as_the_slip_is_filtered():
    """A heavy slip filter on a slow valve: the law's anti-windup takes its torque through
    the same filter, and the filtered noise holds the duty at a limit in at most half the
    cycles it did when the filter was taken for a further delay of its mean lag (the
    minor loop then near marginal: 0.19 -> 0.10 at alpha 0.2, 0.10 -> 0.04 at 0.3)."""
    for alpha, sigma in ((0.2, 0.001), (0.3, 0.0005)):
        filtered, as_delay = _noisy_loop(alpha, sigma), _noisy_loop(alpha, sigma, as_delay=True)
        assert filtered <= 0.55 * as_delay, (alpha, filtered, as_delay)
    assert _noisy_loop(0.1, 0.001) < 0.002


def test_the_papers_loop_never_low_passes_its_torque():
    """The integrator model is Eq. 10b exactly: w(k-1) from the torque commanded, however the
    controller filters the slip this cycle (the factor it passes was once applied: 850 N m
    where 900 had been commanded)."""
    from abs_node.control import SlipLaw

    law = SlipLaw.from_params(law="robust", b3_hat=B3_HAT, ga_hat_nm_per_ms=20.0, kv=20.0, smc_gain=1.0, boundary_layer=1.0,
                              model="integrator", lag_ms=4.0, dt=DT, measurement_delay=0.5, edges_per_rev=0, slip_filter=0.5)
    st = WheelControlState()
    law.start(st, 0, -0.1, X1, 800.0)
    law.step(st, -0.05, -0.1, X1, 1e9, DT, 0.0, None, 0.0, 0.5)
    assert st.acted_f == st.tbc > 800.0


def test_slip_filter_from_noise_and_valve_rate():
    from abs_node.identify import NOISE_SHARE, slip_filter

    # the drum's valve (about 12 N m/ms) and sensor (0.03 rad/s): no filter beyond the configured 0.5
    assert slip_filter(0.03, 12.0, 1.4, DT, 0.5) == 0.5
    # a valve of 1 N m/ms: the noise's torque demand alpha sigma / (b3 dt) is NOISE_SHARE of ga dt
    a = slip_filter(0.03, 1.0, 1.4, DT, 0.5)
    assert a * 0.03 / (1.4 * DT) == pytest.approx(NOISE_SHARE * 1000.0 * DT)
    assert slip_filter(10.0, 0.1, 1.4, DT, 0.5) == 0.01  # the floor


def test_sliding_mode_chatters_linear_law_does_not():
    """On the linear plant at equilibrium, sgn() makes the command switch every period."""
    e_r, st_r, _ = closed_loop(0.8, 0.5, n=200, e0=1e-3)
    signs = []
    ctl = law(0.5, law_name="smc")
    st = WheelControlState()
    ctl.start(st, 0, -0.1, X1, 800.0)
    lam, tb, d = -0.1 + 1e-3, 800.0, (B3_HAT / X1) * 800.0
    for _ in range(200):
        u = ctl.step(st, lam, -0.1, X1, 1e9, DT)
        signs.append(np.sign(u))
        tb += 0.8 * GA_HAT * 1000 * DT * u
        lam = lam + DT * d - DT * (B3_HAT / X1) * tb
    flips = np.sum(np.abs(np.diff(signs[100:])) > 0)
    assert flips > 30  # keeps switching around the surface
    assert abs(e_r[-1]) < 1e-9  # the robust law settles


def _rebuild_run(share=0.5, v0=15.0, ga=23.0, tb_max=1400.0, jump_at=0.6, start=-0.1, law_name="robust", seconds=1.2):
    """The robust law on one wheel (b3 0.7, load x radius 2000 N m, integrator valve of
    ``ga`` N m/ms) whose road jumps from wet (mu 0.1) to dry (mu 0.6) at ``jump_at``, the
    wheel integrated at 0.5 ms; rows (t, slip, duty, rebuilding)."""
    from abs_node.control import SlipLaw
    from plant_node.tyre import peak_surface

    ctl = SlipLaw.from_params(law=law_name, b3_hat=0.7, ga_hat_nm_per_ms=ga, kv=0.2 / DT, smc_gain=25.0, boundary_layer=0.05,
                              model="integrator", lag_ms=4.0, dt=DT, measurement_delay=0.0, edges_per_rev=0, rebuild_share=share)
    wet, dry = peak_surface(0.1, 0.1), peak_surface(0.1, 0.6)
    nr, b3, r, target = 2000.0, 0.7, 0.3, -0.1
    v, lam = v0, start
    x1 = v / r
    omega, tb = x1 * (1 + lam), nr * float(wet.mu(abs(lam)))
    st = WheelControlState()
    ctl.start(st, 0, lam, x1, tb)
    rows = []
    for k in range(int(seconds / DT)):
        surf = dry if k * DT >= jump_at else wet
        u = ctl.step(st, lam, target, x1, tb_max, DT, 0.0, None, v)
        tb = min(max(tb + ga * 1000.0 * DT * u, 0.0), tb_max)
        for _ in range(10):
            omega += b3 * (nr * float(surf.mu(abs(lam))) - tb) * DT / 10
            v -= 0.5 * DT / 10
            x1 = v / r
            lam = min((omega - x1) / x1, 0.0)
        rows.append((k * DT, lam, u, st.rebuilding))
    return np.array(rows, dtype=float)


def test_rebuild_applies_in_full_after_a_settled_slip_falls_far_below_its_target():
    a = _rebuild_run()
    on = a[:, 3] > 0.5
    assert 3 <= on.sum() <= 20  # a few periods right after the jump, none before it
    assert np.all(a[on, 0] >= 0.6) and np.all(a[on, 2] == 1.0)
    after = a[a[:, 0] >= 0.6]
    assert after[:, 1].min() > -0.3  # no overshoot into the falling side
    assert np.abs(after[after[:, 0] >= 0.8, 1] + 0.1).max() < 0.01  # back on the target


@pytest.mark.parametrize("case", ["off", "no settled target", "low speed", "slow valve", "sliding mode"])
def test_rebuild_stays_out_where_it_would_be_a_relay_or_a_guess(case):
    kw = {"off": dict(share=0.0), "no settled target": dict(jump_at=99.0, start=-0.005),
          "low speed": dict(v0=4.0, seconds=0.9), "slow valve": dict(ga=1.0),  # 1400 N m at 1 N m/ms: 1.4 s
          "sliding mode": dict(law_name="smc")}[case]
    a = _rebuild_run(**kw)
    assert not np.any(a[:, 3] > 0.5)


def _rebuild_after(slips, settle_s=0.15):
    """Whether the robust law is rebuilding after ``slips`` (given samples at 5 ms) that
    follow ``settle_s`` of slip on its target (-0.1), at 15 m/s on a 23 N m/ms valve."""
    from abs_node.control import SlipLaw

    ctl = SlipLaw.from_params(law="robust", b3_hat=0.7, ga_hat_nm_per_ms=23.0, kv=0.2 / DT, smc_gain=25.0, boundary_layer=0.05,
                              model="integrator", lag_ms=4.0, dt=DT, measurement_delay=0.0, edges_per_rev=0, rebuild_share=0.5)
    st = WheelControlState()
    ctl.start(st, 0, -0.1, 50.0, 500.0)
    for lam in [-0.1] * int(settle_s / DT) + list(slips):
        ctl.step(st, lam, -0.1, 50.0, 1400.0, DT, 0.0, None, 15.0)
    return st.rebuilding


def test_rebuild_only_after_a_fall_from_the_target_not_after_a_swing_past_it():
    assert _rebuild_after([-0.07, -0.04, -0.03])  # a fall from the settled target: a grippier road
    assert not _rebuild_after([-0.2, -0.2, -0.03])  # a swing to twice the target, then back: a sharp peak
    assert not _rebuild_after([-0.03], settle_s=0.05)  # not settled long enough
