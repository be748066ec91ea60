"""Gain design: Eq. 15 of the paper, and its generalisation to the modelled loop.

For the paper's loop (actuator model ``integrator``: the torque reaches Tbc
at once, no measurement delay) Eq. 15 gives kv* = (2 - beta)/(beta dt),
taken at the top of the configured beta range (where the loop is closest to
its stability limit), as the paper does.

For the ``integrator_ramp`` and ``integrator_lag`` models the loop also has
the torque ramp over the period, the solenoid lag and the measurement delay.
There ``optimal`` is the kv that minimises the paper's own criterion, the sum
of the absolute impulse response from a change of the disturbance D2 to the
slip (the error bound of Eq. 16), for that loop at the top of the beta range.
The loop is simulated with the controller's own step function against a
linear plant, so the design and the code cannot disagree.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from abs_common.errors import ConfigError

from .config import AbsConfig
from .control import SlipLaw, WheelControlState, reading_delay
from .stability import check_kv_dt, eq13b_bound, eq15_kv_dt

N_STEPS = 160


@lru_cache(maxsize=64)
def error_sum(model: str, lag_ms: float, delay: float, beta: float, kv_dt: float, dt: float, alpha: float = 1.0) -> float:
    """sum_k |lam(k) - lamT| after a unit step of D2 (times 1/dt), for the linear loop.

    ``model`` is the controller's actuator model; the plant always has the
    solenoid lag ``lag_ms`` (0: none) and a slip measurement ``delay`` periods
    late, low-passed by the controller's slip filter ``alpha`` (1: none) before the law
    sees it; the law aligns its torque model with ``delay`` and low-passes it by ``alpha``,
    as it does on the rig. Returns inf if the response does not settle."""
    if kv_dt >= eq13b_bound(min(max(beta, 0.01), 1.99)):
        return math.inf
    law_delay = delay if model != "integrator" else 0.0
    # the filter's pole and the law's integral action (about 1 - kv_dt per period) must settle too
    n_steps = min(N_STEPS + int(10.0 * (1.0 - alpha) / alpha + 7.0 / kv_dt), 6000)
    b3_hat, ga_hat = 1.4, 20.0  # only the ratios matter: beta scales the true plant
    law = SlipLaw.from_params(
        law="robust",
        b3_hat=b3_hat,
        ga_hat_nm_per_ms=ga_hat,
        kv=kv_dt / dt,
        smc_gain=1.0,
        boundary_layer=1.0,
        model=model,
        lag_ms=max(lag_ms, 0.1),
        dt=dt,
        measurement_delay=law_delay,
        edges_per_rev=0,
        slip_filter=alpha,
    )
    x1, b3, ga = 60.0, b3_hat, beta * ga_hat * 1000.0
    tb0 = 800.0
    st = WheelControlState()
    law.start(st, 0, -0.1, x1, tb0)
    tau = lag_ms / 1000.0
    p = math.exp(-dt / tau) if tau > 0 else 0.0
    le = tau * (1 - p)
    la = tau * (1 - le / dt) if tau > 0 else 0.0
    step = 1e-4  # small disturbance step, so nothing saturates
    d_eq = (b3 / x1) * tb0
    n_hist = max(4, int(delay) + 3)
    lam, hist, tb, s = -0.1, [-0.1] * n_hist, tb0, 0.0
    lam_f = -0.1
    total = 0.0
    errs = []
    d_int = int(delay)
    f = delay - d_int
    for k in range(n_steps):
        meas = (1 - f) * hist[-1 - d_int] + f * hist[-2 - d_int] if delay > 0 else lam
        lam_f += alpha * (meas - lam_f)
        u = law.step(st, lam_f, -0.1, x1, 1e9, dt, law_delay)
        if model == "integrator" and tau <= 0:
            tb_new = tb + ga * dt * u
            avg = tb_new
        else:
            tb_new = tb + ga * (u * dt + (s - u) * le)
            avg = tb + ga * (0.5 * u * dt + (s - u) * la)
            s = u + (s - u) * p
        dist = d_eq + (step / dt if k >= 1 else 0.0)
        lam = lam + dt * dist - dt * (b3 / x1) * avg
        tb = tb_new
        hist.append(lam)
        del hist[:-n_hist]
        e = abs(lam + 0.1)
        if not math.isfinite(e) or e > 1.0:
            return math.inf
        total += e
        errs.append(e)
    if max(errs[-20:]) > 1e-3 * max(errs):  # has not settled: unstable or nearly so
        return math.inf
    return total / step


@lru_cache(maxsize=32)
def optimal_kv_dt(model: str, lag_ms: float, delay: float, beta: float, dt: float, alpha: float = 1.0) -> float:
    """Eq. 15 for the paper's loop; else the minimiser of ``error_sum`` over kv*dt."""
    if model == "integrator":
        return eq15_kv_dt(beta)
    grid = [0.002 * 1.1**i for i in range(70)]  # 0.002 .. 1.5, geometric: a heavy slip filter wants a small gain

    def cost(k: float) -> float:
        return error_sum(model, lag_ms, delay, beta, round(k, 6), dt, alpha)

    # the slip filter and the law's integral action make a second-order loop (without the
    # delay: z^2 - (2 - alpha - k alpha) z + (1 - alpha), k = kv*dt), damped 0.5 or more only
    # for k/(1 + k)^2 <= alpha; the error sum alone takes lightly damped gains, and a slow
    # valve's saturation turns their swing into a limit cycle
    grid = [k for k in grid if k / (1.0 + k) ** 2 <= alpha] or grid[:1]
    i = min(range(len(grid)), key=lambda j: cost(grid[j]))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    g = (math.sqrt(5) - 1) / 2
    for _ in range(20):
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        if cost(a) < cost(b):
            hi = b
        else:
            lo = a
    return round(0.5 * (lo + hi), 4)


def design_delay(cfg: AbsConfig) -> float:
    """The slip reading's delay the gain is designed for, in periods: the configured one
    plus the half tooth interval the law adds at the lowest speed it runs at
    (activation.min_speed_mps, on the larger wheel), capped as the law caps it (3)."""
    c = cfg.controller
    omega = cfg.activation.min_speed_mps / max(cfg.front.radius_m, cfg.rear.radius_m)
    return reading_delay(c.measurement_delay, c.wheel_edges_per_rev if omega > 0 else 0, omega, cfg.dt)


def resolve_kv_dt(cfg: AbsConfig) -> float:
    """The law's kv * dt for ``cfg``: ``kv_dt: optimal`` resolved by ``optimal_kv_dt`` at
    the top of the beta range (a numeric value was checked against Eq. 13b at load)."""
    c = cfg.controller
    if c.kv_dt != "optimal":
        return float(c.kv_dt)
    kv_dt = optimal_kv_dt(c.actuator.model, c.actuator.lag_ms, design_delay(cfg), c.beta_range[1], cfg.dt, c.slip_filter)
    try:
        check_kv_dt(kv_dt, c.beta_range[1], cfg.period_ms)
    except ValueError as exc:  # (the optimum lies inside the bound by construction)
        raise ConfigError(str(exc)) from None
    return kv_dt


# ---------------------------------------------------------------- the paper's linear loop, on the law's own code
# lam(k+1) = lam(k) + dt*D2(k) - dt*(b3/x1)*Tb(k), the valve an integrator of gain ga (the
# torque reaches the commanded value within the period), so beta = (b3*ga)/(b3_hat*ga_hat)

DT = 0.005  # s, the linear loop's period
X1 = 60.0  # rad/s, vehicle speed as wheel angular speed
B3_HAT, GA_HAT = 1.4, 20.0  # the law's estimates; the true plant differs by beta in ga


def law(kv_dt: float, model: str = "integrator", law_name: str = "robust", k: float = 25.0, phi: float = 0.05,
        ga_hat: float = GA_HAT) -> SlipLaw:
    return SlipLaw.from_params(
        law=law_name, b3_hat=B3_HAT, ga_hat_nm_per_ms=ga_hat, kv=kv_dt / DT, smc_gain=k, boundary_layer=phi,
        model=model, lag_ms=4.0, dt=DT, measurement_delay=0.0, edges_per_rev=0,
    )


def closed_loop(beta, kv_dt, n=200, e0=1e-6, d_steps=None, target=-0.1, tb_max=1e9, law_name="robust", ga_hat=GA_HAT):
    """Error sequence lam - lamT of the linear loop. ``d_steps``: change of D2 per period (1/s).
    A large ``ga_hat`` keeps the duty far from saturation (the loop stays linear)."""
    ctl = law(kv_dt, law_name=law_name, ga_hat=ga_hat)
    st = WheelControlState()
    tb = 800.0
    ctl.start(st, 0, target, X1, tb)
    b3 = B3_HAT  # the mismatch is carried by ga
    ga = beta * ga_hat * 1000.0
    d = (b3 / X1) * tb
    lam = target + e0
    out = []
    for k in range(n):
        u = ctl.step(st, lam, target, X1, tb_max, DT)
        tb = tb + ga * DT * u
        if d_steps is not None:
            d += d_steps[k]
        lam = lam + DT * d - DT * (b3 / X1) * tb
        out.append(lam - target)
    return np.asarray(out), st, ctl


def diverges(beta, kv_dt):
    e, _, _ = closed_loop(beta, kv_dt, n=1500, e0=1e-6, ga_hat=1e6)
    return float(np.abs(e[-100:]).max()) > 1e-6  # a stable loop has decayed far below the initial error


def bisect(f, lo, hi, iters=30):
    """f(lo) stable, f(hi) unstable -> the boundary."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if not f(mid) else (lo, mid)
    return 0.5 * (lo + hi)
