"""The physics core: a pure step function over flat float arrays.

``advance(S, Q, C, pitch, n, h)`` integrates the test cell for ``n`` fixed
sub-steps of ``h`` seconds: the master cylinder (pedal profile), per wheel
the PWM-driven inlet and outlet solenoid valves with their first-order lag,
orifice flow into and out of the caliper, the brake torque, the tyre-drum
friction, the wheel and the drum, and the teeth of the speed-sensor wheels
passing their pick-ups. No I/O, no clock, no randomness: the same arrays in
give the same arrays out.

Integration: the valves and pressures are explicit (their time constants are
milliseconds, the sub-step at most 0.1 ms); the drum and the two wheels are
advanced together by a linearly implicit Euler step, with the stabilising
part of the tyre force Jacobian taken implicitly, so the stiff slip dynamics
at low speed neither chatter nor blow up. Wheel lock is stiction: a wheel at
rest stays at rest while the brake torque exceeds the other torques on it;
wheel speeds never go negative; the drum stops exactly at zero.

The code is written in the subset numba compiles; when numba is installed
it is compiled once (and cached), otherwise it runs as plain Python.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .tyre import dmu_of, mu_of

try:  # pragma: no cover - exercised whichever way the machine is set up
    if os.environ.get("ABS_PLANT_JIT", "1") == "0":
        raise ImportError
    from numba import njit as _njit

    def jit(fn):  # type: ignore[no-untyped-def]
        try:
            return _njit(cache=True, nogil=True)(fn)
        except RuntimeError:  # no writable cache location (a read-only install): compile each run
            return _njit(cache=False, nogil=True)(fn)

    JIT = True
except ImportError:  # pragma: no cover

    def jit(fn):  # type: ignore[no-untyped-def]
        return fn

    JIT = False

_mu = jit(mu_of)
_dmu = jit(dmu_of)

# ---- state S -------------------------------------------------------------
T = 0  # simulation time, s
V = 1  # drum surface speed, m/s
X = 2  # drum surface distance, m
W = 3  # wheel angular speed, rad/s: W + i (i = 0 front, 1 rear)
TH = 5  # wheel angle, rad
P = 7  # caliper pressure, bar
SI = 9  # inlet valve opening 0..1
SO = 11  # outlet valve opening 0..1
NEXT_EDGE = 13  # wheel angle of the next tooth edge, rad
TOOTH = 15  # index of the next tooth pitch
E_BRAKE = 17  # energy dissipated by the brakes, J
E_SLIP = 18  # by tyre slip
E_VISC = 19  # by wheel viscous friction
E_DRAG = 20  # by drum drag
E_DRIVE = 21  # supplied by drive torques
E_DYNO = 22  # supplied by the dynamometer while it holds the speed
N_EDGES = 23  # tooth edges counted since the caller last reset: N_EDGES + i
T_EDGE = 25  # time of the last tooth edge: T_EDGE + i
ACC_F = 27  # drum acceleration through the accelerometer's first-order lag, m/s^2
ACC = 28  # drum acceleration of the last sub-step, m/s^2
PMC = 29  # master-cylinder pressure, bar
MU = 30  # friction coefficient transmitted: MU + i (signed, + drives the wheel forward)
SLIP = 32  # slip in the paper's sign: SLIP + i
TB = 34  # brake torque: TB + i, N m
LOCKED = 36  # 1 while the wheel is held at rest by the brake: LOCKED + i
ACC_SUM = 38  # sum of ACC_F over the sub-steps since the accelerometer was last read
ACC_N = 39  # number of sub-steps in ACC_SUM
NS = 40

# ---- parameters Q --------------------------------------------------------
Q_M = 0  # drum equivalent mass at its surface, kg
Q_DRAG0 = 1  # N
Q_DRAG2 = 2  # N/(m/s)^2
Q_HOLD_UNTIL = 3  # the dynamometer holds the drum speed until this time, s
Q_PRES = 4  # reservoir pressure, bar
Q_PED_T0 = 5  # pedal: start of apply, s
Q_PED_RAMP = 6  # apply ramp, s
Q_PED_P = 7  # full-pedal master pressure, bar
Q_PED_T1 = 8  # start of release, s (inf: never)
Q_PED_RRAMP = 9  # release ramp, s
Q_PWM_T = 10  # PWM period, s
Q_VALVE_ALPHA = 11  # solenoid lag factor per sub-step, 1 - exp(-h/tau)
Q_ACC_ALPHA = 12  # accelerometer lag factor per sub-step
Q_LAMINAR = 13  # bar
Q_K_APPLY = 14  # bar/s/sqrt(bar)
Q_K_RELEASE = 15
Q_K_CHECK = 16
Q_PUMP = 17  # pump pressure the inlet valves see while active (antispin), bar
Q_ACT_MODEL = 18  # actuator: 0 PWM solenoid valves with orifice flow, 1 pressure-rate (an integrator)
QW = 20  # first per-wheel parameter; wheel i at QW + i * QW_N
QW_N = 16
QW_N_LOAD = 0  # normal load, N
QW_R = 1  # rolling radius, m
QW_J = 2  # inertia, kg m^2
QW_C = 3  # viscous friction, N m s
QW_KB = 4  # brake gain, N m / bar
QW_MODEL = 5  # tyre model id
QW_P1 = 6  # tyre parameters p1..p4 at QW_P1 .. QW_P1 + 3
QW_DRIVE = 10  # drive torque, N m
QW_RATE_APPLY = 11  # rate model: pressure rate at full apply duty, bar/s
QW_RATE_RELEASE = 12  # rate model: at full release duty, bar/s
NQ = QW + 2 * QW_N

# ---- valve command C (per wheel i at 3 * i) -------------------------------
C_PASSIVE = 0  # 1: valves de-energised (inlet open, outlet closed)
C_APPLY = 1  # inlet duty 0..1
C_RELEASE = 2  # outlet duty 0..1
NC = 6


@jit
def pedal_pressure(Q: np.ndarray, t: float) -> float:
    t0 = Q[Q_PED_T0]
    if t < t0:
        return 0.0
    ramp = Q[Q_PED_RAMP]
    p = Q[Q_PED_P] if ramp <= 0.0 or t >= t0 + ramp else Q[Q_PED_P] * (t - t0) / ramp
    t1 = Q[Q_PED_T1]
    if t >= t1:
        rr = Q[Q_PED_RRAMP]
        f = 0.0 if rr <= 0.0 else 1.0 - (t - t1) / rr
        if f < 0.0:
            f = 0.0
        p = p * f
    return p


@jit
def _cum_on(tau: float, duty: float, period: float) -> float:
    """On-time of a PWM signal (on at the start of each period) from 0 to tau."""
    u = tau / period
    k = math.floor(u)
    frac = (u - k) * period
    on = duty * period
    return k * on + (frac if frac < on else on)


@jit
def _orifice(dp: float, laminar: float) -> float:
    """Signed flow shape of an orifice: sqrt law, linear below ``laminar`` bar."""
    return dp / math.sqrt(abs(dp) + laminar)


@jit
def tyre_force(Q: np.ndarray, base: int, n: float, v: float, w: float) -> tuple:
    """Force on the wheel (forward positive) under the normal load ``n`` (N) at the road
    speed ``v``, dF/dv, dF/dw (stabilising part), slip s, mu."""
    r = Q[base + QW_R]
    wr = w * r
    if v >= wr:
        if v <= 1e-9:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        s = (v - wr) / v
        ds_dv = wr / (v * v)
        ds_dw = -r / v
    else:
        s = (v - wr) / wr
        ds_dv = 1.0 / wr
        ds_dw = -v / (w * w * r)
    sa = abs(s)
    model = int(Q[base + QW_MODEL])
    p1 = Q[base + QW_P1]
    p2 = Q[base + QW_P1 + 1]
    p3 = Q[base + QW_P1 + 2]
    p4 = Q[base + QW_P1 + 3]
    mu = _mu(model, p1, p2, p3, p4, sa)
    dmu = _dmu(model, p1, p2, p3, p4, sa)
    if dmu < 0.0:
        dmu = 0.0  # beyond the peak the slip mode is unstable: leave it explicit
    mu_signed = mu if s >= 0.0 else -mu
    return n * mu_signed, n * dmu * ds_dv, n * dmu * ds_dw, s, mu_signed


# ---- per-wheel kernel pieces, shared with vehicle_core.py -----------------------
# A kernel's state layout: the index of wheel 0's entry in S of each per-wheel
# quantity (wheel i at index + i) and of the energy totals, as a tuple in this order.
LAYOUT = (W, TH, P, SI, SO, NEXT_EDGE, TOOTH, N_EDGES, T_EDGE, MU, SLIP, TB, LOCKED, E_BRAKE, E_VISC, E_DRIVE)


@jit
def wheel_hydraulics(S: np.ndarray, Q: np.ndarray, C: np.ndarray, lay: tuple, i: int, t: float, h: float, supply_in: float) -> float:
    """One sub-step of wheel ``i``'s valves and caliper from its supply pressure (bar):
    the PWM solenoid valves with orifice flow, or the pressure-rate model; returns the
    brake torque, N m."""
    _w, _th, p_, si_, so_, _ne, _to, _n, _te, _mu1, _sl, _tb, _lk, _eb, _ev, _ed = lay
    c = 3 * i
    qb = QW + i * QW_N
    pres = Q[Q_PRES]
    lam = Q[Q_LAMINAR]
    pwm_t = Q[Q_PWM_T]
    valve_a = Q[Q_VALVE_ALPHA]
    rate_model = Q[Q_ACT_MODEL] > 0.5
    if C[c + C_PASSIVE] > 0.5:
        u_in = 1.0
        u_out = 0.0
    elif rate_model:  # the duty acts as a continuous rate command (no PWM ripple)
        u_in = C[c + C_APPLY]
        u_out = C[c + C_RELEASE]
    else:
        u_in = (_cum_on(t + h, C[c + C_APPLY], pwm_t) - _cum_on(t, C[c + C_APPLY], pwm_t)) / h
        u_out = (_cum_on(t + h, C[c + C_RELEASE], pwm_t) - _cum_on(t, C[c + C_RELEASE], pwm_t)) / h
    S[si_ + i] += (u_in - S[si_ + i]) * valve_a
    S[so_ + i] += (u_out - S[so_ + i]) * valve_a
    p = S[p_ + i]
    supply = supply_in
    if C[c + C_PASSIVE] < 0.5 and Q[Q_PUMP] > supply:
        supply = Q[Q_PUMP]  # the active valve block connects the pump (traction control)
    if rate_model:
        # pressure-rate hydraulics: dp/dt = rate_apply * inlet - rate_release * outlet,
        # never above the supply (the master cylinder or the pump); above it (pedal
        # released) the pressure follows the supply down at the release rate
        inc = h * Q[qb + QW_RATE_APPLY] * S[si_ + i]
        if p + inc > supply:
            inc = supply - p if supply > p else 0.0
        p += inc - h * Q[qb + QW_RATE_RELEASE] * S[so_ + i]
        if p > supply:
            p = max(supply, p - h * Q[qb + QW_RATE_RELEASE])
    else:
        q = Q[Q_K_APPLY] * S[si_ + i] * _orifice(supply - p, lam)
        if p > supply:
            q -= Q[Q_K_CHECK] * _orifice(p - supply, lam)
        if p > pres:
            q -= Q[Q_K_RELEASE] * S[so_ + i] * _orifice(p - pres, lam)
        p += h * q
    if p < pres:
        p = pres
    S[p_ + i] = p
    return Q[qb + QW_KB] * (p - pres)


@jit
def drag_force(Q: np.ndarray, v: float) -> tuple:
    """Drag (N) at the speed ``v`` and its derivative."""
    drag = 0.0
    ddrag = 0.0
    if v > 0.0:
        drag = Q[Q_DRAG0] + Q[Q_DRAG2] * v * v
        ddrag = 2.0 * Q[Q_DRAG2] * v
    return drag, ddrag


@jit
def wheel_tyre(S: np.ndarray, Q: np.ndarray, lay: tuple, i: int, n: float, v: float, tb: float) -> tuple:
    """Wheel ``i``'s tyre force under the load ``n`` at the road speed ``v`` (its mu and
    slip stored in S) and the stiction lock: returns the force, dF/dv, dF/dw, the
    locked flag and the net torque on the wheel."""
    w_, _th, _p, _si, _so, _ne, _to, _n, _te, mu_, slip_, _tb, _lk, _eb, _ev, _ed = lay
    base = QW + i * QW_N
    w = S[w_ + i]
    f, fv, fw, s, mu_s = tyre_force(Q, base, n, v, w)
    S[mu_ + i] = mu_s
    S[slip_ + i] = -s
    torque = Q[base + QW_R] * f + Q[base + QW_DRIVE] - Q[base + QW_C] * w
    if w <= 0.0 and torque <= tb and torque >= -tb:
        return f, fv, fw, 1.0, 0.0  # stiction: the brake holds the wheel
    return f, fv, fw, 0.0, torque - tb


@jit
def wheel_implicit(Q: np.ndarray, i: int, dfv: float, dfw: float, tq: float, m: float, h: float) -> tuple:
    """A free wheel's part of the linearly implicit Euler step: its diagonal term d_i,
    its coupling a_iv, its explicit increment dw0 and what it adds to the speed
    equation's numerator and takes from its denominator."""
    base = QW + i * QW_N
    r = Q[base + QW_R]
    j = Q[base + QW_J]
    a_ii = (r * dfw - Q[base + QW_C]) / j
    d_i = 1.0 - h * a_ii
    a_iv = r * dfv / j
    a_vi = -dfw / m
    dw0 = h * tq / j
    return d_i, a_iv, dw0, h * a_vi * dw0 / d_i, h * a_vi * h * a_iv / d_i


@jit
def implicit_step(Q: np.ndarray, locked: np.ndarray, dFv: np.ndarray, dFw: np.ndarray, tq: np.ndarray,
                  dw0: np.ndarray, a_iv: np.ndarray, d_i: np.ndarray, m: float, h: float, hold: bool,
                  v: float, f_v: float, a_vv: float) -> tuple:
    """The linearly implicit Euler step of the speed ``v`` (explicit rate ``f_v``, its own
    Jacobian ``a_vv``) coupled with the free wheels (``wheel_implicit``, whose terms it
    leaves in ``dw0``, ``a_iv`` and ``d_i``); held (``hold``), the speed does not change.
    Returns the new speed, never negative, and its change."""
    den = 1.0 - h * a_vv
    num = h * f_v
    for i in range(locked.shape[0]):
        dw0[i] = 0.0
        a_iv[i] = 0.0
        d_i[i] = 1.0
        if locked[i] > 0.5:
            continue
        d_i[i], a_iv[i], dw0[i], dnum, dden = wheel_implicit(Q, i, dFv[i], dFw[i], tq[i], m, h)
        num += dnum
        den -= dden
    dv = 0.0 if hold else num / den
    v_new = v + dv
    if v_new < 0.0:
        v_new = 0.0
    return v_new, v_new - v


@jit
def wheel_speed_new(w: float, locked: float, dw0: float, a_iv: float, d_i: float, dv: float, h: float) -> float:
    """The wheel's speed after the sub-step (0 while locked, never negative)."""
    if locked > 0.5:
        return 0.0
    w_new = w + (dw0 + h * a_iv * dv) / d_i
    if w_new < 0.0:
        w_new = 0.0
    return w_new


@jit
def wheel_close(S: np.ndarray, Q: np.ndarray, pitch: np.ndarray, lay: tuple, i: int, tb: float, locked: float,
                w_new: float, w_mid: float, t: float, h: float) -> None:
    """Store wheel ``i``'s new speed, brake torque and lock, its brake, viscous and drive
    energy over the sub-step, and the teeth passing its pick-up."""
    w_, th_, _p, _si, _so, ne_, to_, n_, te_, _mu1, _sl, tb_, lk_, eb_, ev_, ed_ = lay
    base = QW + i * QW_N
    S[eb_] += tb * w_mid * h
    S[ev_] += Q[base + QW_C] * w_mid * w_mid * h
    S[ed_] += Q[base + QW_DRIVE] * w_mid * h
    S[w_ + i] = w_new
    S[tb_ + i] = tb
    S[lk_ + i] = locked
    # teeth passing the pick-up
    teeth = pitch.shape[1]
    th0 = S[th_ + i]
    th1 = th0 + w_mid * h
    S[th_ + i] = th1
    while th1 >= S[ne_ + i]:
        frac = (S[ne_ + i] - th0) / (th1 - th0) if th1 > th0 else 1.0
        S[te_ + i] = t + frac * h
        S[n_ + i] += 1.0
        k = int(S[to_ + i])
        S[ne_ + i] += pitch[i, k]
        S[to_ + i] = float((k + 1) % teeth)


@jit
def accelerometer(S: np.ndarray, acc_i: int, acc_f: int, acc_sum: int, acc_n: int, acc: float, acc_a: float) -> None:
    """The sub-step's acceleration through the accelerometer's lag, summed for its reading."""
    S[acc_i] = acc
    S[acc_f] += (acc - S[acc_f]) * acc_a
    S[acc_sum] += S[acc_f]
    S[acc_n] += 1.0


@jit
def advance(S: np.ndarray, Q: np.ndarray, C: np.ndarray, pitch: np.ndarray, n: int, h: float) -> None:
    """Integrate ``n`` sub-steps of ``h`` seconds in place."""
    m = Q[Q_M]
    acc_a = Q[Q_ACC_ALPHA]
    F = np.zeros(2)
    dFv = np.zeros(2)
    dFw = np.zeros(2)
    tq = np.zeros(2)
    locked = np.zeros(2)
    tb = np.zeros(2)
    dw0 = np.zeros(2)
    a_iv = np.zeros(2)
    d_i = np.zeros(2)
    for _ in range(n):
        t = S[T]
        pmc = pedal_pressure(Q, t)
        S[PMC] = pmc
        # -- valves and hydraulics (explicit)
        for i in range(2):
            tb[i] = wheel_hydraulics(S, Q, C, LAYOUT, i, t, h, pmc)
        # -- tyres, wheels and drum (linearly implicit Euler)
        v = S[V]
        hold = t < Q[Q_HOLD_UNTIL]
        drag, ddrag = drag_force(Q, v)
        f_v = -drag / m
        a_vv = -ddrag / m
        for i in range(2):
            f, fv, fw, locked[i], tq[i] = wheel_tyre(S, Q, LAYOUT, i, Q[QW + i * QW_N + QW_N_LOAD], v, tb[i])
            F[i] = f
            dFv[i] = fv
            dFw[i] = fw
            f_v -= f / m
            a_vv -= fv / m
        v_new, dv = implicit_step(Q, locked, dFv, dFw, tq, dw0, a_iv, d_i, m, h, hold, v, f_v, a_vv)
        if hold:
            S[E_DYNO] += -(f_v * m) * v * h  # the dyno cancels every force on the drum
        for i in range(2):
            w = S[W + i]
            w_new = wheel_speed_new(w, locked[i], dw0[i], a_iv[i], d_i[i], dv, h)
            w_mid = 0.5 * (w + w_new)
            S[E_SLIP] += F[i] * (0.5 * (v + v_new) - w_mid * Q[QW + i * QW_N + QW_R]) * h
            wheel_close(S, Q, pitch, LAYOUT, i, tb[i], locked[i], w_new, w_mid, t, h)
        S[E_DRAG] += drag * 0.5 * (v + v_new) * h
        accelerometer(S, ACC, ACC_F, ACC_SUM, ACC_N, dv / h, acc_a)
        S[V] = v_new
        S[X] += 0.5 * (v + v_new) * h
        S[T] = t + h


def kinetic_energy(S: np.ndarray, Q: np.ndarray) -> float:
    return wheels_kinetic_energy(S, Q, 0.5 * Q[Q_M] * S[V] ** 2, 2, W)


def wheels_kinetic_energy(S: np.ndarray, Q: np.ndarray, e: float, nw: int, w_idx: int) -> float:
    """``e`` (J) plus the kinetic energy of ``nw`` wheels, their speeds at ``w_idx`` in S."""
    for i in range(nw):
        e += 0.5 * Q[QW + i * QW_N + QW_J] * S[w_idx + i] ** 2
    return float(e)


def warm_up_arrays(ns: int, nq: int, nc: int, nw: int, w_idx: int, edge_idx: int, mass: float) -> tuple:
    """S, Q and C of a kernel's warm-up: ``nw`` passive wheels rolling at 10 m/s."""
    S = np.zeros(ns)
    Q = np.zeros(nq)
    Q[Q_M] = mass
    Q[Q_PWM_T] = 0.005
    Q[Q_LAMINAR] = 0.5
    Q[Q_PED_T1] = math.inf
    for i in range(nw):
        b = QW + i * QW_N
        Q[b + QW_R] = 0.3
        Q[b + QW_J] = 0.7
        Q[b + QW_P1 : b + QW_P1 + 3] = (0.6, 50.0, 0.2)
        S[w_idx + i] = 10.0 / 0.3
        S[edge_idx + i] = 0.1
    S[V] = 10.0
    C = np.zeros(nc)
    for i in range(nw):
        C[3 * i + C_PASSIVE] = 1.0
    return S, Q, C


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel before any real-time loop starts."""
    S, Q, C = warm_up_arrays(NS, NQ, NC, 2, W, NEXT_EDGE, 750.0)
    for i in range(2):
        Q[QW + i * QW_N + QW_N_LOAD] = 4000.0
    advance(S, Q, C, np.full((2, 4), 0.1), 3, 1e-4)
