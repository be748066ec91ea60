"""Slip control laws of Tan and Tomizuka (1990) and the baselines.

Each law is a pure step on a small per-wheel state: measured slip, the
reference speed, the torque ceiling and the sample period in; the valve
command out, as a signed duty u in [-1, 1] (positive: the inlet (apply)
valve is open for u of the period; negative: the outlet (release) valve for
-u; zero: hold). Time is an argument, never read from a clock.

Braking (Eqs. 10a, 10b):   Tbc(k) = -(x1(k)/b3_hat) w(k)
                           w(k) = w(k-1) - [lam(k) - lam(k-1)]/dt - kv [lam(k) - lamT]
Antispin (Eqs. 18a, 18b):  Tbc(k) = -[x2(k) / ((1 - lam(k)) b3_hat)] w(k), same w.

Actuator prefilter (Eqs. 20, 21) for the configured actuator model:
- integrator Ga = ga/s: the first difference u(k) = [Tbc(k) - Tbc(k-1)]/(ga_hat dt);
- integrator with lag Ga = ga/(s (tau s + 1)): the same first difference
  followed by the causal inverse of the lag's zero-order-hold model,
  (1 - p z^-1)/(1 - p) with p = exp(-dt/tau).

Saturation: the commanded torque stays within [0, Tb_max] (what the pedal,
or the pump in antispin, can supply) and the duty within [-1, 1]; w is then
recomputed from the torque really commanded (anti-windup), so the minor loop
never integrates what the actuator could not do. That torque is taken as the
slip reading sees it: delayed by the reading's delay and low-passed by the
controller's slip filter, so the minor loop's difference of filtered slips
meets the torque that made it.

Baselines on the same inputs and outputs: zeroth-order sliding mode, sliding
mode with the minor loop, boundary-layer sliding mode (the paper's steps
towards Eq. 10b) and a rule-based apply/hold/release ABS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from .config import AbsConfig

BRAKE = 0
SPIN = 1
MAX_HOLD = 3  # periods a stale wheel speed may hold the valves before the law steps anyway
COLLAPSE_MARGIN = 0.1  # slip beyond the target (at least half the target more) at which a release goes on between edges
MAX_READING_DELAY = 3.0  # periods: the longest delay the minor loop aligns its torque model with


@dataclass
class WheelControlState:
    """State of one wheel's slip controller."""

    active: bool = False
    mode: int = BRAKE
    w: float = 0.0  # the paper's w(k-1), 1/s
    lam: float = 0.0  # lam(k-1)
    tbc: float = 0.0  # commanded brake torque Tbc(k-1), N m
    v_prev: float = 0.0  # the first-difference output before the lag prefilter (integrator_lag)
    u: float = 0.0  # last valve command
    avg_hist: list[float] = field(default_factory=list)  # model torque averaged over recent periods, newest first
    acted_f: float = 0.0  # the torque that acted, delayed and low-passed as the slip reading is, N m
    phase: int = 0  # rule-based phase
    omega_prev: float = 0.0  # rule-based: wheel speed of the last cycle
    lam_f: float = 0.0  # filtered slip (controller.slip_filter)
    omega_seen: float = -1.0  # last wheel-speed value received
    held: int = 0  # periods held since the last fresh slip sample
    held_s: float = 0.0  # time since the last slip sample used, s (the samples' own dt summed)
    probing: bool = False  # released for the speed estimator's probe (or reapplying after it)
    tb_before: float = 0.0  # the brake torque as the probe began, N m
    settled_s: float = 0.0  # s the slip has stayed near its target (the robust law's rebuild)
    rebuilding: bool = False  # full apply after the slip fell far below a settled target
    unsettled_s: float = 0.0  # s since the slip left the band about its target


@dataclass(slots=True)
class LawInput:
    """What a law needs in one cycle for one wheel."""

    lam: float  # measured (filtered) slip
    target: float  # lambdaT of the wheel's mode
    x1: float  # vehicle speed as wheel angular speed, rad/s
    x2: float  # wheel angular speed, rad/s
    tb_max: float  # torque ceiling: what the pedal (or the pump) supplies, N m
    radius_m: float
    dt: float  # control period, s: the time the duty acts for
    new_edge: bool  # the wheel speed is a new reading (not a repeat of the last)
    pressure_bar: float = 0.0  # the wheel's brake pressure
    supply_bar: float = 0.0  # what the pedal (or the pump) supplies, bar
    brake_gain: float = 1.0  # the wheel's brake torque per bar, N m/bar
    dt_sample: float = 0.0  # time since the previous sample (trigger frame), s; 0: dt
    filter_alpha: float = 1.0  # the slip filter's factor this cycle (1: unfiltered)
    target_centre: float = 0.0  # the target without the peak seeker's dither (0: the target)


def reading_delay(base: float, edges_per_rev: int, omega: float, dt: float) -> float:
    """Periods a slip reading trails its sample: ``base`` plus, for a toothed wheel of
    ``edges_per_rev`` edges a revolution (0: unknown), half its tooth interval at the
    wheel's ``omega`` rad/s over the period ``dt`` s; capped at MAX_READING_DELAY."""
    d = base
    if edges_per_rev > 0:
        d += math.pi / (edges_per_rev * max(omega, 1e-3) * dt)
    return min(d, MAX_READING_DELAY)


class Law(Protocol):
    """A wheel's slip law: the robust law of the paper, its sliding-mode steps and the
    rule-based baseline. ``update`` returns the signed valve duty in [-1, 1]."""

    updates_omega_prev: bool  # keeps WheelControlState.omega_prev itself while active
    filtered: bool  # takes the low-passed slip (controller.slip_filter); a relay takes the latest
    always_active: bool  # active whenever the pedal is applied (no activation by slip, no exit by speed)
    relay: bool  # its duty sits at a limit by design (full apply or release): a saturated duty says nothing about the tyre

    def enter(self, st: "WheelControlState", mode: int, lam: float, x1: float, x2: float, tb_now: float, omega: float) -> None: ...

    def update(self, st: "WheelControlState", inp: LawInput) -> float: ...


REBUILD_REACH_S = 0.3  # s: the rebuild only where full apply takes the pedal's torque within this long
REBUILD_MIN_SPEED_MPS = 5.0  # and above this vehicle speed
REBUILD_SETTLED_S = 0.1  # after the slip stayed this long within REBUILD_BAND of its target
REBUILD_BAND = 0.25  # share of the target
REBUILD_FALL_S = 0.03  # the settling counts this long after the slip left that band
REBUILD_SWING = 1.5  # a slip beyond this many targets has swung past it (a sharp peak): no settling


def gain_x(mode: int, x1: float, x2: float, lam: float) -> float:
    """The factor x in Tbc = -(x / b3_hat) w: x1 braking (Eq. 10a), x2 / (1 - lam)
    antispin (Eq. 18a)."""
    if mode == SPIN:
        return x2 / max(1e-3, 1.0 - lam)
    return x1


def sat(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def slip_braking(x1: float, x2: float) -> float:
    """lam = (x2 - x1)/x1 for x2 < x1 (braking), (x2 - x1)/x2 otherwise; in [-1, 1]."""
    if x2 < x1:
        return (x2 - x1) / x1 if x1 > 1e-6 else 0.0
    return (x2 - x1) / x2 if x2 > 1e-6 else 0.0


class SlipLaw:
    """One of the paper's laws (robust, smc, smc_minor_loop, smc_boundary_layer)
    with the actuator prefilter and the anti-windup of the configured model.

    The controller keeps a model of the brake torque its valve commands
    produce (``tb``: torque at the end of the last period; ``s``: solenoid
    opening for the lag model). Per cycle:

    1. w(k) from the law, with w(k-1) taken as the torque the model says
       acted during the last period (``w_eff``): the commanded torque for the
       ``integrator`` model (exactly Eq. 10b), the period's average for the
       ``integrator_ramp`` and ``integrator_lag`` models, always after
       saturation (anti-windup), delayed as the slip reading is and, for the
       modelled valves, low-passed by the slip filter's factor;
    2. Tbc(k) = -(x/b3_hat) w(k) (Eq. 10a / 18a);
    3. the duty that takes the model torque to Tbc(k) by the end of the period
       (Eqs. 20-21: the first difference for the integrators, the exact
       one-step inverse of the zero-order-hold lag model for integrator_lag),
       saturated to [-1, 1];
    4. the model advanced with that duty and clamped to [0, Tb_max]. The duty
       is not recomputed from the clamp: a release that the model cannot
       follow below zero torque still releases.
    """

    updates_omega_prev = False
    filtered = True
    always_active = False
    relay = False  # the pure sliding mode (``smc``) is one: set in _setup

    def __init__(self, cfg: AbsConfig, kv_dt: float) -> None:
        """``kv_dt``: the gain times the period, resolved by ``design.resolve_kv_dt``."""
        c = cfg.controller
        self._setup(
            law=c.law,
            b3_hat=c.b3_hat,
            ga_hat_nm_per_ms=c.ga_hat_nm_per_ms,
            kv=kv_dt / cfg.dt,
            smc_gain=c.smc_gain,
            boundary_layer=c.boundary_layer,
            model=c.actuator.model,
            lag_ms=c.actuator.lag_ms,
            dt=cfg.dt,
            measurement_delay=c.measurement_delay,
            edges_per_rev=c.wheel_edges_per_rev,
            rebuild_share=c.rebuild_share,
            slip_filter=c.slip_filter,
        )

    @classmethod
    def from_params(cls, **kw: float | str) -> "SlipLaw":
        law = cls.__new__(cls)
        law._setup(**kw)  # type: ignore[arg-type]
        return law

    def _setup(
        self,
        *,
        law: str,
        b3_hat: float,
        ga_hat_nm_per_ms: float,
        kv: float,
        smc_gain: float,
        boundary_layer: float,
        model: str,
        lag_ms: float,
        dt: float,
        measurement_delay: float,
        edges_per_rev: int,
        rebuild_share: float = 0.0,
        slip_filter: float = 1.0,
    ) -> None:
        self.law = law
        self.relay = law == "smc"
        self.b3_hat = b3_hat
        self.ga_hat = ga_hat_nm_per_ms * 1000.0  # N m/s
        self.kv = kv
        self.k = smc_gain
        self.phi = boundary_layer
        self.model = model
        self.tau = lag_ms / 1000.0
        self.p = math.exp(-dt / self.tau)
        self.lag_end = self.tau * (1.0 - self.p)  # integral of the lag's response over a period, per unit step
        self.lag_avg = self.tau * (1.0 - self.lag_end / dt)
        self.d = measurement_delay
        self.alpha = slip_filter  # the anti-windup low-passes its torque as the controller does the slip
        self.teeth = edges_per_rev
        self.rebuild = rebuild_share if law == "robust" else 0.0

    def enter(self, st: WheelControlState, mode: int, lam: float, x1: float, x2: float, tb_now: float, omega: float) -> None:
        """Bumpless start: the torque model and w match the torque applied now."""
        self.start(st, mode, lam, gain_x(mode, x1, x2, lam), tb_now)

    def update(self, st: WheelControlState, inp: LawInput) -> float:
        """A law step on a fresh slip sample; where the wheel speed repeats (no new tooth
        edge), hold the valves for up to MAX_HOLD periods and then step over the time
        since the last sample."""
        since = st.held_s + (inp.dt_sample or inp.dt)
        if inp.new_edge or st.held >= MAX_HOLD:
            x = gain_x(st.mode, inp.x1, inp.x2, inp.lam)
            d = self.measurement_delay(inp.x2, inp.dt)
            u = self.step(st, inp.lam, inp.target, x, inp.tb_max, inp.dt, d, since, inp.x1 * inp.radius_m, inp.filter_alpha,
                          inp.target_centre or None)
            st.held = 0
            st.held_s = 0.0
            return u
        st.held += 1
        st.held_s = since
        if st.u < 0.0 and inp.lam < inp.target - max(COLLAPSE_MARGIN, 0.5 * abs(inp.target)):
            # no new tooth edge while a release is under way on a wheel slipping far beyond
            # its target (collapsing: a mu drop): the wheel has turned less than a tooth, so
            # it is no faster than its last reading and its slip at least as deep; holding
            # here let such a wheel lock between edges. Keep releasing. (Near the target the
            # hold stays: a slow wheel at a deep target sees few edges, and releasing on
            # through them made its slip swing.)
            return self.continue_release(st, inp.tb_max, inp.dt, gain_x(st.mode, inp.x1, inp.x2, inp.lam), self.measurement_delay(inp.x2, inp.dt),
                                         inp.filter_alpha)
        return self.hold(st, self.measurement_delay(inp.x2, inp.dt), inp.filter_alpha)

    def start(self, st: WheelControlState, mode: int, lam: float, x: float, tb_now: float) -> None:
        """Bumpless start with the law's gain factor ``x`` given."""
        st.active = True
        st.mode = mode
        st.lam = lam
        st.lam_f = lam
        st.tbc = tb_now
        st.avg_hist = [tb_now] * 4
        st.acted_f = tb_now
        st.w = -self.b3_hat * tb_now / max(x, 1e-3)
        st.v_prev = 0.0  # solenoid opening of the lag model (passive valves: apply side open)
        st.u = 0.0
        st.held = 0
        st.held_s = 0.0
        st.settled_s = st.unsettled_s = 0.0
        st.rebuilding = False

    def measurement_delay(self, omega: float, dt: float) -> float:
        """Periods the slip reading trails its sample before the slip filter (none for the
        integrator model, the paper's loop): ``reading_delay``."""
        if self.model == "integrator":
            return 0.0
        return reading_delay(self.d, self.teeth, omega, dt)

    def hold(self, st: WheelControlState, d: float = 0.0, alpha: float | None = None) -> float:
        """A period without a new slip sample: hold the valves, the model torque stays (and
        the filtered torque follows the slip filter, which took the repeated reading)."""
        st.avg_hist.insert(0, st.tbc)
        del st.avg_hist[4:]
        self._filter_acted(st, d, alpha)
        st.u = 0.0
        return 0.0

    def step(
        self,
        st: WheelControlState,
        lam: float,
        lam_t: float,
        x: float,
        tb_max: float,
        dt: float,
        d: float = 0.0,
        dt_sample: float | None = None,
        v_mps: float = 0.0,
        alpha: float | None = None,
        lam_c: float | None = None,
    ) -> float:
        """One control step. ``dt`` is the period the duty will act for; ``dt_sample``
        the time since the last slip sample used (dt unless periods were held); ``v_mps``
        the vehicle's estimated speed (the rebuild acts only above REBUILD_MIN_SPEED_MPS);
        ``alpha`` the slip filter's factor this cycle (None: the configured one); ``lam_c``
        the target's centre, without the peak seeker's dither (None: ``lam_t``)."""
        e = lam - lam_t
        ds = (lam - st.lam) / (dt_sample or dt)
        if self.law == "robust":
            w = st.w - ds - self.kv * e
        elif self.law == "smc":
            w = -self.k * (1.0 if e > 0 else -1.0 if e < 0 else 0.0)
        elif self.law == "smc_minor_loop":
            w = st.w - ds - self.k * (1.0 if e > 0 else -1.0 if e < 0 else 0.0)
        else:  # smc_boundary_layer
            w = st.w - ds - self.k * sat(e / self.phi, -1.0, 1.0)
        x = max(x, 1e-3)
        tbc = -(x / self.b3_hat) * w
        ga = self.ga_hat
        tb0 = st.tbc
        if self.model == "integrator_lag":
            need = (tbc - tb0) / ga - st.v_prev * self.lag_end
            u = sat(need / (dt - self.lag_end), -1.0, 1.0)
        else:
            u = sat((tbc - tb0) / (ga * dt), -1.0, 1.0)
        if self.rebuild > 0.0 and self._rebuild(st, lam, lam_t if lam_c is None else lam_c, tb_max, dt_sample or dt, v_mps):
            u = 1.0
        self._advance(st, u, tb_max, dt, x, d, alpha)
        st.lam = lam
        return u

    def _rebuild(self, st: WheelControlState, lam: float, lam_t: float, tb_max: float, dt: float, v_mps: float) -> bool:
        """Whether this step is a full-apply rebuild: the slip, settled near the target for
        REBUILD_SETTLED_S, fell below rebuild_share of it (a grippier road), until it is back
        above that share. There the law's torque rises only by (x/b3_hat) kv e per period,
        which a stiff tyre's rising side absorbs (seen: 130 ms back to the target after a
        wet-to-dry step). ``lam_t`` is the target's centre: the slip follows the peak
        seeker's dither a little late, and measured against the dithered target it left
        the band at every swing, the settling lost just before a jump. Only where the valve takes the pedal's torque within
        REBUILD_REACH_S (a slower one would rebuild for the whole stop: a relay), above
        REBUILD_MIN_SPEED_MPS (below it a wheel's few tooth edges per period make its slip
        reading coarse), and not after the slip swung past the target (a sharp peak:
        there the law's gentle reapply is what holds the wheel). A period held for want
        of a tooth edge holds the valves as ever."""
        if st.mode != BRAKE or lam_t >= 0.0:
            return False
        under = lam > self.rebuild * lam_t
        if st.rebuilding:
            st.rebuilding = under and v_mps > REBUILD_MIN_SPEED_MPS
        elif under and st.settled_s >= REBUILD_SETTLED_S and v_mps > REBUILD_MIN_SPEED_MPS and tb_max <= REBUILD_REACH_S * self.ga_hat:
            st.rebuilding = True
        if abs(lam - lam_t) < REBUILD_BAND * -lam_t:
            st.settled_s, st.unsettled_s = st.settled_s + dt, 0.0
        elif lam < REBUILD_SWING * lam_t:  # far past the target: a swing, the settling is gone
            st.settled_s = st.unsettled_s = 0.0
        else:  # a jump's fall takes a few samples: the settling counts for REBUILD_FALL_S after
            st.unsettled_s += dt
            if st.unsettled_s > REBUILD_FALL_S:
                st.settled_s = 0.0
        return st.rebuilding

    def continue_release(self, st: WheelControlState, tb_max: float, dt: float, x: float, d: float, alpha: float | None = None) -> float:
        """A period without a new slip sample in which the last release goes on: the
        torque model advances by it (and w with it, as after a step)."""
        u = st.u
        self._advance(st, u, tb_max, dt, max(x, 1e-3), d, alpha)
        return u

    def _filter_acted(self, st: WheelControlState, d: float, alpha: float | None) -> float:
        """The torque the slip reading's change answers to: the model's torque history
        ``d`` periods back (the reading's delay), low-passed by the slip filter's own factor.
        (Taking the filter for a further delay of its mean lag, (1 - alpha)/alpha periods,
        left the minor loop marginal: below alpha 0.3 the duty swung between its limits.)"""
        hist = st.avg_hist
        m = int(d)
        f = d - m
        if m >= len(hist) - 1:
            acted = hist[-1]
        else:
            acted = (1.0 - f) * hist[m] + f * hist[m + 1]
        # the paper's loop (the integrator model: exactly Eq. 10b) has neither delay nor filter,
        # whatever factor the controller filters the slip by this cycle
        a = 1.0 if self.model == "integrator" else self.alpha if alpha is None else alpha
        st.acted_f = acted if a >= 1.0 else st.acted_f + a * (acted - st.acted_f)
        return st.acted_f

    def _advance(self, st: WheelControlState, u: float, tb_max: float, dt: float, x: float, d: float, alpha: float | None = None) -> None:
        """The torque model over a period at duty ``u``, and w(k) from the torque it says acted."""
        ga = self.ga_hat
        tb0 = st.tbc
        if self.model == "integrator_lag":
            s0 = st.v_prev
            tb1 = tb0 + ga * (u * dt + (s0 - u) * self.lag_end)
            avg = tb0 + ga * (0.5 * u * dt + (s0 - u) * self.lag_avg)
            st.v_prev = u + (s0 - u) * self.p
        else:
            tb1 = tb0 + ga * dt * u
            avg = tb1 if self.model == "integrator" else 0.5 * (tb0 + tb1)
        tb1 = sat(tb1, 0.0, tb_max)
        avg = sat(avg, 0.0, tb_max)
        st.tbc = tb1
        # anti-windup: w(k) as the torque that (by the model) acted between this slip
        # reading and the next, which trail the sampling instants by d periods and the
        # slip filter's low pass
        hist = st.avg_hist
        hist.insert(0, avg)
        del hist[4:]
        st.w = -(self.b3_hat / x) * self._filter_acted(st, d, alpha)
        st.u = u


class RuleBasedAbs:
    """Classical ABS phases from wheel deceleration and slip thresholds (the
    cycle of production systems, e.g. the Bosch ABS 2):

    1 build: apply until the wheel decelerates beyond -a;
    2 hold: until the slip exceeds the release slip (-> 3), or the wheel stops
      decelerating (-> 5);
    3 release: until the wheel stops decelerating (above -a);
    4 hold: while the wheel re-accelerates beyond +a;
    5 pulsed build: reapply duty until -a (-> 2) or the release slip (-> 3).

    The wheel acceleration is the rim speed difference over two periods.
    """

    updates_omega_prev = True
    filtered = True
    always_active = False
    relay = True

    def __init__(self, cfg: AbsConfig) -> None:
        r = cfg.rule_based
        self.a_minus = r.decel_threshold_g * 9.80665
        self.a_plus = r.accel_threshold_g * 9.80665
        self.release_slip = None if r.release_slip == "target" else r.release_slip
        self.reapply = r.reapply_duty

    def enter(self, st: WheelControlState, mode: int, lam: float, x1: float, x2: float, tb_now: float, omega: float) -> None:
        st.active = True
        st.mode = mode
        st.phase = 2
        st.omega_prev = omega
        st.w = omega  # rule-based: w holds the wheel speed two periods back

    def update(self, st: WheelControlState, inp: LawInput) -> float:
        return self.step(st, inp.lam, inp.x2, inp.radius_m, inp.dt_sample or inp.dt, abs(inp.target))

    def step(self, st: WheelControlState, lam: float, omega: float, radius: float, dt: float, target: float = 0.15) -> float:
        """One step on a new sample ``dt`` (s) after the previous one."""
        release = self.release_slip if self.release_slip is not None else target
        span = dt + (st.held_s or dt)  # the two sample intervals the difference covers
        acc = (omega - st.w) * radius / span
        st.held_s = dt
        st.w = st.omega_prev
        st.omega_prev = omega
        slip = -lam
        ph = st.phase
        if ph == 1:
            if acc < -self.a_minus:
                ph = 2
        elif ph == 2:
            if slip > release:
                ph = 3
            elif acc > -self.a_minus:
                ph = 5
        elif ph == 3:
            if acc > -self.a_minus:
                ph = 4
        elif ph == 4:
            if acc < self.a_plus:
                ph = 5
        elif ph == 5:
            if slip > release:
                ph = 3
            elif acc < -self.a_minus:
                ph = 2
        st.phase = ph
        u = {1: 1.0, 2: 0.0, 3: -1.0, 4: 0.0, 5: self.reapply}[ph]
        st.u = u
        return u


class BangBang:
    """The classic slip-threshold law: u = +1 (apply) while the slip is smaller than the
    target by more than the deadband, -1 (release) while it is larger, 0 (hold) between."""

    updates_omega_prev = False
    filtered = False
    always_active = False
    relay = True

    def __init__(self, cfg: AbsConfig) -> None:
        self.band = cfg.bang_bang.deadband

    def enter(self, st: WheelControlState, mode: int, lam: float, x1: float, x2: float, tb_now: float, omega: float) -> None:
        st.active = True
        st.mode = mode

    def update(self, st: WheelControlState, inp: LawInput) -> float:
        e = inp.lam - inp.target  # braking: lam and the target negative; e > 0: too little slip
        u = 1.0 if e > self.band else -1.0 if e < -self.band else 0.0  # (antispin: too much slip, apply)
        st.u = u
        return u


# the commissioning excitation's phases (abs_node.identify reads them back from the log)
EX_RELEASE, EX_STEP, EX_HOLD, EX_RELEASE2, EX_SETTLE, EX_RAMP_UP, EX_RAMP_DOWN, EX_WAIT, EX_SLOW, EX_DONE = range(10)


class Excitation:
    """The valve sequence of a commissioning run (``law: commission``), per wheel, from the
    pedal application on; each phase ends on the measured pressure or a time limit:

    - release to 0 bar for at least COAST_S (the lifted wheel coasts: its viscous
      friction); a step at full apply to STEP_NM of brake torque and a hold while the
      wheel keeps half its speed (its free deceleration under the measured pressure, b3);
    - release; the valves closed for SETTLE_S; a full-apply ramp to the supply pressure
      (from closed valves: the command-to-pressure delay) and a full-release ramp to 0
      (the actuator's torque rate over the pressure range);
    - released until ``slow_after_s`` (the wheel back on the drum and up to speed), then a
      slow apply (a torque rate of SLOW_NM_PER_MS) until the wheel has passed the
      friction peak (slip beyond PAST_PEAK), then released (the tyre's peak slip).
    """

    updates_omega_prev = False
    filtered = True
    always_active = True
    relay = False
    COAST_S = 0.25
    STEP_NM = 40.0
    HOLD_S = 0.4
    SETTLE_S = 0.1
    SLOW_NM_PER_MS = 1.0
    PAST_PEAK = -0.45

    def __init__(self, cfg: AbsConfig, slow_after_s: float = 9.0) -> None:
        self.slow_after_s = slow_after_s

    def enter(self, st: WheelControlState, mode: int, lam: float, x1: float, x2: float, tb_now: float, omega: float) -> None:
        st.active = True
        st.mode = mode
        if st.w > 0.0:  # back after the inputs were missing for a moment (DEGRADED): go on
            return
        st.phase = EX_RELEASE
        st.w = 0.0  # time in the run, s
        st.lam = 0.0  # time the phase began, s
        st.tbc = 0.0  # the apply rate measured on the ramp, bar/s
        st.v_prev = 0.0  # pressure at the start of the ramp, bar

    def update(self, st: WheelControlState, inp: LawInput) -> float:
        t = st.w
        st.w = t + inp.dt  # (called every cycle: its clock is the cycle count)
        since = t - st.lam
        p = inp.pressure_bar
        ph = st.phase

        def to(phase: int) -> None:
            st.phase, st.lam = phase, t

        if ph == EX_RELEASE and ((p < 0.3 and since >= self.COAST_S) or since > 1.0):
            to(EX_STEP)
        elif ph == EX_STEP and (p * inp.brake_gain >= self.STEP_NM or since > 3.0):
            to(EX_HOLD)
            st.avg_hist = [inp.x2]  # the free wheel's speed as the hold begins
        elif ph == EX_HOLD and (since >= self.HOLD_S or inp.x2 < 0.5 * st.avg_hist[0]):
            to(EX_RELEASE2)
        elif ph == EX_RELEASE2 and (p < 0.3 or since > 1.5):
            to(EX_SETTLE)
        elif ph == EX_SETTLE and since >= self.SETTLE_S:
            to(EX_RAMP_UP)
            st.v_prev = p
        elif ph == EX_RAMP_UP and since > 0.05 and (since > 3.0 or p >= 0.9 * inp.supply_bar):
            st.tbc = (p - st.v_prev) / since if since > 0 else 0.0
            to(EX_RAMP_DOWN)
        elif ph == EX_RAMP_DOWN and (p < 0.3 or since > 3.0):
            to(EX_WAIT)
        elif ph == EX_WAIT and t >= self.slow_after_s:
            to(EX_SLOW)
        elif ph == EX_SLOW and (inp.lam < self.PAST_PEAK or since > 10.0):
            to(EX_DONE)
        ph = st.phase
        if ph in (EX_STEP, EX_RAMP_UP):
            u = 1.0
        elif ph in (EX_HOLD, EX_SETTLE):
            u = 0.0
        elif ph == EX_SLOW:
            # about SLOW_NM_PER_MS of torque rate, from the apply rate the ramp showed
            rate_nm_per_ms = max(st.tbc, 1e-3) * inp.brake_gain / 1000.0
            u = min(1.0, self.SLOW_NM_PER_MS / rate_nm_per_ms)
        else:
            u = -1.0
        st.u = u
        return u


def duties(u: float) -> tuple[float, float]:
    """Signed duty -> (apply, release) duties in 0..1."""
    return (u, 0.0) if u >= 0.0 else (0.0, -u)
