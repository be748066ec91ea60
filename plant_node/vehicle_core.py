"""The car's physics core (kind: vehicle): a pure step function over flat float arrays.

``advance(S, Q, C, pitch, n, h)`` integrates the four-wheel car for ``n`` fixed
sub-steps of ``h`` seconds, in place: the master cylinder (the pedal profile), the
rear proportioning valve, per wheel the test cell's PWM inlet/outlet valves (or its
pressure-rate model) with their lag and the caliper, the brake torque, the tyre
(``tyre.py``), the wheel and its toothed sensor wheel; the body's longitudinal
motion with the quasi-static pitch load transfer, and a linear single-track
lateral/yaw model with the steering straight. No I/O, no clock, no randomness.

Conventions: wheels i = 0 front left, 1 front right, 2 rear left, 3 rear right;
x forward, y to the left, yaw rate positive to the left (counter-clockwise seen
from above). The tyre force F_i is the test cell's: positive when the wheel is
slower than the road (braking), it spins the wheel up and pushes the car back, so
the car's longitudinal force is -F_i.

- Normal loads: per wheel half its axle's, the axle's the static share plus the
  pitch transfer -m a h / L (front) / +m a h / L (rear), ``a`` the longitudinal
  acceleration of the previous sub-step (the loop through the load converges
  within sub-steps: its gain is (mu_rear - mu_front) h / L).
- Longitudinal: m u' = -sum F_i - drag + m v r; the wheels and u advanced together
  by the test cell's linearly implicit Euler step (the stabilising tyre Jacobian
  implicit), the same stiction lock; the wheel's ground speed is u - y_i r.
- Lateral (above the minimum speed; a small-angle model): slip angles
  alpha_f = (v + lf r)/u, alpha_r = (v - lr r)/u; per tyre the elastic force
  -C alpha with its cornering stiffness C reduced by sqrt(1 - (F/(mu_peak Fz))^2)
  while its slip is below the peak and to 0 beyond it (a sliding or locked wheel
  has no elastic lateral force), plus, for the rest, the sliding friction it
  transmits acting against its direction of sliding, -(1 - share) |F| sin(alpha)
  (small at small angles, what keeps a spinning car's energy accounted);
  m v' = Fyf + Fyr - m u r, Iz r' = lf Fyf - lr Fyr + (track/2) (Fx_right - Fx_left).
  Explicit (its time constants are tens of ms). Below the minimum speed v and r
  are scaled down with u to the stop (the energy they lose counted in E_LAT).

Written in the subset numba compiles, like ``core.py`` (whose pedal, hydraulics,
tyre, stiction, implicit-step and tooth-counting pieces it calls with its own
state layout, ``LAYOUT``).
"""

from __future__ import annotations

import math

import numpy as np

from . import core
from .core import (
    accelerometer,
    drag_force,
    implicit_step,
    jit,
    pedal_pressure,
    wheel_close,
    wheel_hydraulics,
    wheel_speed_new,
    wheel_tyre,
)

JIT = core.JIT
NW = 4
# lateral position of each wheel (in half tracks): left +1, right -1
SIDE = (1.0, -1.0, 1.0, -1.0)

# ---- state S ---------------------------------------------------------------
T = core.T  # simulation time, s (0)
V = core.V  # longitudinal speed u, m/s (1)
X = core.X  # distance travelled (along the car), m (2)
W = 3  # wheel angular speed, rad/s: W + i
TH = W + NW  # wheel angle, rad
P = TH + NW  # caliper pressure, bar
SI = P + NW  # inlet valve opening 0..1
SO = SI + NW  # outlet valve opening 0..1
NEXT_EDGE = SO + NW  # wheel angle of the next tooth edge, rad
TOOTH = NEXT_EDGE + NW  # index of the next tooth pitch
N_EDGES = TOOTH + NW  # tooth edges since the sensor's last reading
T_EDGE = N_EDGES + NW  # time of the last tooth edge, s
MU = T_EDGE + NW  # friction coefficient transmitted (signed as the tyre force)
SLIP = MU + NW  # slip in the paper's sign (negative braking)
TB = SLIP + NW  # brake torque, N m
LOCKED = TB + NW  # 1 while the brake holds the wheel at rest
FZ = LOCKED + NW  # normal load, N
FX = FZ + NW  # longitudinal force of the road on the car, N (forward positive)
VY = FX + NW  # lateral velocity v, m/s (to the left)
R = VY + 1  # yaw rate r, rad/s (to the left)
PSI = R + 1  # yaw angle, rad
YPOS = PSI + 1  # lateral offset from the initial line, m
FY_F = YPOS + 1  # front axle lateral force, N
FY_R = FY_F + 1  # rear axle lateral force, N
ACC_F = FY_R + 1  # longitudinal acceleration through the accelerometer's lag, m/s^2
ACC = ACC_F + 1  # longitudinal acceleration (specific force) of the last sub-step, m/s^2
ACC_SUM = ACC + 1  # sum of ACC_F over the sub-steps since the accelerometer was last read
ACC_N = ACC_SUM + 1
PMC = ACC_N + 1  # master-cylinder pressure, bar
PREAR = PMC + 1  # rear supply after the proportioning valve, bar
E_BRAKE = PREAR + 1  # energy dissipated by the brakes, J
E_SLIP = E_BRAKE + 1  # by longitudinal tyre slip
E_VISC = E_SLIP + 1  # by wheel viscous friction
E_DRAG = E_VISC + 1  # by aerodynamic and rolling drag
E_DRIVE = E_DRAG + 1  # supplied by drive torques
E_ENGINE = E_DRIVE + 1  # supplied while the engine held the speed
E_LAT = E_ENGINE + 1  # dissipated by lateral tyre slip
NS = E_LAT + 1
# the per-wheel layout core.py's wheel pieces take (core.LAYOUT's order)
LAYOUT = (W, TH, P, SI, SO, NEXT_EDGE, TOOTH, N_EDGES, T_EDGE, MU, SLIP, TB, LOCKED, E_BRAKE, E_VISC, E_DRIVE)

# ---- parameters Q (shared indices with core.py where the meaning is the same) --
Q_M = core.Q_M  # vehicle mass, kg
Q_DRAG0 = core.Q_DRAG0  # rolling resistance, N (while moving)
Q_DRAG2 = core.Q_DRAG2  # aerodynamic drag, N/(m/s)^2
Q_HOLD_UNTIL = core.Q_HOLD_UNTIL  # the engine holds the speed until this time, s
Q_PRES = core.Q_PRES
Q_PWM_T = core.Q_PWM_T
Q_VALVE_ALPHA = core.Q_VALVE_ALPHA
Q_ACC_ALPHA = core.Q_ACC_ALPHA
Q_LAMINAR = core.Q_LAMINAR
Q_K_APPLY = core.Q_K_APPLY
Q_K_RELEASE = core.Q_K_RELEASE
Q_K_CHECK = core.Q_K_CHECK
Q_PUMP = core.Q_PUMP
Q_ACT_MODEL = core.Q_ACT_MODEL
QW = core.QW  # first per-wheel block; wheel i at QW + i * QW_N, core's offsets
QW_N = core.QW_N
QW_R = core.QW_R
QW_J = core.QW_J
QW_C = core.QW_C
QW_KB = core.QW_KB
QW_MODEL = core.QW_MODEL
QW_P1 = core.QW_P1
QW_DRIVE = core.QW_DRIVE
QW_RATE_APPLY = core.QW_RATE_APPLY
QW_RATE_RELEASE = core.QW_RATE_RELEASE
QW_MU_PEAK = 13  # the surface's peak mu
QW_S_PEAK = 14  # and its slip
QW_CORNER = 15  # cornering stiffness, N/rad
QV = QW + NW * QW_N  # the car's parameters
Q_LF = QV + 0  # cg to front axle, m
Q_LR = QV + 1  # cg to rear axle, m
Q_H = QV + 2  # cg height, m
Q_TRACK = QV + 3  # track, m
Q_IZ = QV + 4  # yaw inertia, kg m^2
Q_FZ0_F = QV + 5  # static load per front wheel, N
Q_FZ0_R = QV + 6  # per rear wheel, N
Q_KNEE = QV + 7  # proportioning knee, bar
Q_SLOPE = QV + 8  # proportioning slope above it
Q_YAW = QV + 9  # 1: lateral/yaw model on
Q_VMIN = QV + 10  # lateral states frozen below this speed, m/s
NQ = QV + 11

# ---- valve command C (per wheel i at 3 * i, as core.py) ------------------------
C_PASSIVE = core.C_PASSIVE
C_APPLY = core.C_APPLY
C_RELEASE = core.C_RELEASE
NC = 3 * NW


@jit
def proportioned(Q: np.ndarray, pmc: float) -> float:
    """Rear supply pressure (bar) from the master pressure ``pmc`` (bar)."""
    knee = Q[Q_KNEE]
    return pmc if pmc <= knee else knee + Q[Q_SLOPE] * (pmc - knee)


@jit
def lateral_share(Q: np.ndarray, base: int, f: float, n: float, s: float) -> float:
    """Share 0..1 of a tyre's cornering stiffness left by its longitudinal force ``f`` (N)
    under the load ``n`` (N) at slip ``s``: sqrt(1 - (f/(mu_peak n))^2) below the peak
    slip, 0 beyond it (the tyre slides)."""
    if n <= 0.0 or abs(s) >= Q[base + QW_S_PEAK]:
        return 0.0
    cap = Q[base + QW_MU_PEAK] * n
    if cap <= 0.0:
        return 0.0
    ratio = f / cap
    x = 1.0 - ratio * ratio
    return math.sqrt(x) if x > 0.0 else 0.0


@jit
def advance(S: np.ndarray, Q: np.ndarray, C: np.ndarray, pitch: np.ndarray, n: int, h: float) -> None:
    """Integrate ``n`` sub-steps of ``h`` seconds in place."""
    m = Q[Q_M]
    acc_a = Q[Q_ACC_ALPHA]
    lf = Q[Q_LF]
    lr = Q[Q_LR]
    wb = lf + lr
    half_track = 0.5 * Q[Q_TRACK]
    iz = Q[Q_IZ]
    yaw_on = Q[Q_YAW] > 0.5
    vmin = Q[Q_VMIN]
    F = np.zeros(NW)
    dFv = np.zeros(NW)
    dFw = np.zeros(NW)
    tq = np.zeros(NW)
    locked = np.zeros(NW)
    tb = np.zeros(NW)
    fz = np.zeros(NW)
    vx = np.zeros(NW)
    dw0 = np.zeros(NW)
    a_iv = np.zeros(NW)
    d_i = np.zeros(NW)
    for _ in range(n):
        t = S[T]
        pmc = pedal_pressure(Q, t)
        prear = proportioned(Q, pmc)
        S[PMC] = pmc
        S[PREAR] = prear
        # -- valves and hydraulics (explicit)
        for i in range(NW):
            tb[i] = wheel_hydraulics(S, Q, C, LAYOUT, i, t, h, pmc if i < 2 else prear)
        # -- normal loads: static plus the pitch transfer of the last sub-step's acceleration
        dz = m * S[ACC] * Q[Q_H] / (2.0 * wb)
        fzf = Q[Q_FZ0_F] - dz
        fzr = Q[Q_FZ0_R] + dz
        if fzf < 0.0:
            fzf = 0.0
        if fzr < 0.0:
            fzr = 0.0
        # -- tyres, wheels and body (linearly implicit Euler)
        u = S[V]
        vy = S[VY]
        r_yaw = S[R]
        hold = t < Q[Q_HOLD_UNTIL]
        drag, ddrag = drag_force(Q, u)
        lateral = yaw_on and not hold and u > vmin  # the single-track model runs this sub-step
        f_v = -drag / m
        if lateral:
            f_v += vy * r_yaw  # the body frame turns: m u' = ... + m v r
        a_vv = -ddrag / m
        for i in range(NW):
            fz[i] = fzf if i < 2 else fzr
            v_i = u - SIDE[i] * half_track * r_yaw if lateral else u
            if v_i < 0.0:
                v_i = 0.0
            vx[i] = v_i
            f, fv, fw, locked[i], tq[i] = wheel_tyre(S, Q, LAYOUT, i, fz[i], v_i, tb[i])
            F[i] = f
            dFv[i] = fv
            dFw[i] = fw
            S[FZ + i] = fz[i]
            S[FX + i] = -f
            f_v -= f / m
            a_vv -= fv / m
        u_new, du = implicit_step(Q, locked, dFv, dFw, tq, dw0, a_iv, d_i, m, h, hold, u, f_v, a_vv)
        if hold:
            S[E_ENGINE] += -f_v * m * u * h  # the engine cancels the longitudinal forces
        for i in range(NW):
            w = S[W + i]
            w_new = wheel_speed_new(w, locked[i], dw0[i], a_iv[i], d_i[i], du, h)
            w_mid = 0.5 * (w + w_new)
            S[E_SLIP] += F[i] * (vx[i] + 0.5 * du - w_mid * Q[QW + i * QW_N + QW_R]) * h
            wheel_close(S, Q, pitch, LAYOUT, i, tb[i], locked[i], w_new, w_mid, t, h)
        S[E_DRAG] += drag * 0.5 * (u + u_new) * h
        # -- lateral velocity and yaw (explicit), on the sub-step's tyre forces
        fyf = 0.0
        fyr = 0.0
        if yaw_on and not hold:
            if lateral:
                lat_f = vy + lf * r_yaw  # lateral velocity of the front axle, m/s
                lat_r = vy - lr * r_yaw
                for i in range(NW):
                    base = QW + i * QW_N
                    share = lateral_share(Q, base, F[i], fz[i], S[SLIP + i])
                    lat = lat_f if i < 2 else lat_r
                    # elastic (linear in the slip angle lat/u) while the tyre grips; the sliding
                    # part of its friction against the direction of sliding (sin of the angle)
                    fy = -share * Q[base + QW_CORNER] * lat / u - (1.0 - share) * abs(F[i]) * lat / math.sqrt(u * u + lat * lat)
                    if i < 2:
                        fyf += fy
                    else:
                        fyr += fy
                mz = lf * fyf - lr * fyr + half_track * ((F[0] + F[2]) - (F[1] + F[3]))
                S[E_LAT] += -(fyf * (vy + lf * r_yaw) + fyr * (vy - lr * r_yaw)) * h
                S[VY] = vy + h * ((fyf + fyr) / m - u * r_yaw)
                S[R] = r_yaw + h * mz / iz
            else:  # frozen: scaled down with the speed to the stop (the energy taken counted in E_LAT)
                f_scale = u_new / u if u > 0.0 else 0.0
                S[VY] = vy * f_scale
                S[R] = r_yaw * f_scale
                S[E_LAT] += (0.5 * m * vy * vy + 0.5 * iz * r_yaw * r_yaw) * (1.0 - f_scale * f_scale)
        S[FY_F] = fyf
        S[FY_R] = fyr
        psi = S[PSI]
        S[PSI] = psi + 0.5 * (r_yaw + S[R]) * h
        S[YPOS] += (0.5 * (u + u_new) * math.sin(psi) + vy * math.cos(psi)) * h
        acc = du / h - (vy * r_yaw if lateral else 0.0)  # the body-fixed accelerometer: the specific force along x
        if hold:
            acc = 0.0
        accelerometer(S, ACC, ACC_F, ACC_SUM, ACC_N, acc, acc_a)
        S[V] = u_new
        S[X] += 0.5 * (u + u_new) * h
        S[T] = t + h


def kinetic_energy(S: np.ndarray, Q: np.ndarray) -> float:
    """Kinetic energy of the body (translation and yaw) and the four wheels, J."""
    return core.wheels_kinetic_energy(S, Q, 0.5 * Q[Q_M] * (S[V] ** 2 + S[VY] ** 2) + 0.5 * Q[Q_IZ] * S[R] ** 2, NW, W)


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel before any real-time loop starts."""
    S, Q, C = core.warm_up_arrays(NS, NQ, NC, NW, W, NEXT_EDGE, 1500.0)
    Q[Q_LF] = 1.12
    Q[Q_LR] = 1.68
    Q[Q_TRACK] = 1.5
    Q[Q_IZ] = 2500.0
    Q[Q_FZ0_F] = 4400.0
    Q[Q_FZ0_R] = 2900.0
    Q[Q_YAW] = 1.0
    Q[Q_VMIN] = 3.0
    for i in range(NW):
        b = QW + i * QW_N
        Q[b + QW_MU_PEAK] = 0.55
        Q[b + QW_S_PEAK] = 0.1
        Q[b + QW_CORNER] = 60000.0
    advance(S, Q, C, np.full((NW, 4), 0.1), 3, 1e-4)
