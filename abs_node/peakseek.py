"""The target slip found on the road: extremum seeking on the tyre's force.

The paper regulates the slip to a given lambdaT. A tyre's force peak lies anywhere
between slip 0.05 and 0.3 (dry asphalt near 0.1, snow and gravel far beyond), so a
fixed target gives away up to a quarter of the deceleration. While a wheel is
controlled, this seeker moves its target towards the peak:

- the road's torque on the wheel is measured, not modelled: F r = Tb + Jw dw/dt, with Tb
  the brake torque from the wheel's pressure (``brake_gain_nm_per_bar``), Jw = 1/b3_hat
  and dw/dt the central difference around the sample (so the sample's own speed noise,
  which is in its slip, is not in its torque);
- a small sine (``dither``, a share of the target, at ``dither_hz``) on the target keeps the slip moving, so the
  local slope of that torque over the slip is always measurable; its amplitude shrinks
  where it would take more than DITHER_SHARE of the slowest valve's rate (a dither at the
  valve's whole rate leaves none to hold the slip: seen holding the duty at a limit in
  0.148 of the cycles behind a 1 N m/ms valve on the 0.25 peak, 0.090 with it shrunk): the ratio of the
  covariance of torque and slip to the slip's variance, both about their running means
  (``window_ms``) so the stop's slow trend (the speed falling) drops out;
- behind a noisy speed reading (``band_hz``, ``significance``: commissioning sets them where
  the reading's noise as road torque exceeds identify.NOISY_TORQUE_NM), the torque and the
  slip are low-passed alike before the averages and the jump test (the slope lives at the
  dither's frequency; above it the speed's differentiated noise dominates the torque, and
  the same filter on both keeps the two noises uncorrelated: each product of the pair
  cancels against its mirror), and the target moves only by the elasticity beyond
  ``significance`` standard errors (the fit's residual over the window's independent
  samples in that band): unfiltered, the noise fired the jump test every few samples and
  restarted the averages (sensor_noisy's rear on the 0.25 peak, every 0.17 s, its target
  held at 0.1); filtered without the test, the target wandered on a low-mu road's slopes,
  which are noise;
- the slope as an elasticity, d ln F / d ln slip (scale-free: the same on ice and on dry
  asphalt), moves the target at up to ``rate_per_s``, full rate at
  ``elasticity_full_rate`` beyond a deadband: up the rising side of the curve, back down
  beyond the peak, and not at all where the curve is flat (the peak's efficiency is
  there anyway) or the estimate is noise; the entry's transient (``settle_ms``) and a
  jump of the road's torque (``jump_share``: a new surface; confirmed by the next
  JUMP_CONFIRM samples, it starts the target afresh from the configured one,
  ``jump_restart``, except under a relay law, whose phases make such jumps, and except
  where the slip moved with the torque, far from its mean: the wheel's recovery from a
  runaway sweeping the curve's rising side) are not measured, and the
  target stops, without dither, while the valve is often held at its limit (the same
  limit two samples in a row, ``max_saturated`` over ``saturation_window_ms``: a slow
  actuator's slip follows the valve, not the dither, and a dither past the peak is a
  lock it cannot catch; a duty thrown between full apply and full release by a noisy
  speed reading is not one, the valve follows its mean; under a relay law every limit
  counts, its duty is there by design), coming down to the configured
  target if it was above it (never up: a target lowered by the next rule stays); a
  slope past the peak still brings it down there, on a valve that can follow the dither
  and not under a relay law: the stable side, and the limits are then the curve's (a
  target above a sharp peak holds the wheel in a limit cycle of full releases and
  reapplies; seen on the 0.05 peak behind a 10 N m/ms valve, the slope at -0.07 to
  -0.10 and the share at 0.10-0.14: 9 of 10 seeds held above 10 % saturation, none
  with the slope let bring the target down);
- a release (half duty or more, two samples in a row: one sample's is a noisy reading's)
  while the law's filtered slip runs away beyond the target (past RUNAWAY targets: a
  noisy reading's is nearer), with a valve that can
  follow the dither and take the pedal's whole torque away within ``release_reach_s``
  (at the identified ga_hat), says the curve falls there faster than
  the loop can hold (a sharp peak below the target): the target comes down at
  ``rate_per_s`` while it lasts. Only a runaway that begins after the slip has been back
  near the target, settle_ms after control started or a new surface was confirmed,
  counts: the entry's overshoot and a mu drop's deep slip are the start's and the
  surface's, not the curve's. A jump of the road's torque restarts the slope's averages
  but does not pause this rule (every runaway's recovery makes one: paused, a target
  above a 0.05 peak came down a few thousandths a runaway). (A slower valve's release
  is the valve's lag, not
  the curve: seen lowering the target to the range's floor on a 1 N m/ms valve; the
  pedal's torque, not the present one, which is small on ice for any valve. Nor is it
  for a relay law, whose duty is at a limit by design.)
- once the target's centre is below the configured target (the road's peak lies at or
  below it, and beyond such a peak the curve falls away), the law holds it less
  ``low_speed_margin_mps`` over the vehicle's speed (``with_margin``, at most half of it):
  the slip reading's error is about a fixed speed (the estimate's; the wheel reading's lag
  behind the estimate, longer as the tooth edges thin out), a share of the slip that grows
  as the speed falls. (Seen: a light wheel on a 0.05 peak held at its 0.039 target read
  0.008 of slip too little at 2.5 m/s, past the peak into a lock. A margin everywhere cost
  the slow valves' stops 0.004-0.012, their slip on the curve's rising side; one scaled by
  the deceleration did not stop the locks.)

A pure step function of explicit inputs and the step's dt, like the laws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import PeakSeekConfig


@dataclass
class SeekState:
    t: float = 0.0  # s since control started
    lam_c: float = 0.1  # the target's centre, slip magnitude
    lam_0: float = 0.1  # the configured target it started from
    omega_prev: float = 0.0
    m_f: float = 0.0  # running mean of the road torque, N m
    m_l: float = 0.0  # of the slip magnitude
    c_fl: float = 0.0  # covariance of torque and slip
    c_ll: float = 0.0  # variance of the slip
    c_ff: float = 0.0  # variance of the torque
    started: bool = False
    n: float = 0.0  # s the averages have run
    sat: float = 0.0  # running share of saturated duties
    limit_prev: float = 0.0  # the last duty's limit: +1 full apply, -1 full release, 0 neither
    slow: bool = False  # the valve cannot swing the torque the dither needs
    since: float = 0.0  # s since control started, a probe ended or the road's torque jumped
    omega_pp: float = 0.0  # the wheel speed two samples back, rad/s
    tb_prev: float = 0.0  # the last sample's brake torque, N m
    tb_pp: float = 0.0  # the one before
    lam_prev: float = 0.0  # and slip magnitude
    dt_prev: float = 0.0  # and its dt (0: none yet)
    jump_n: int = 0  # samples beyond the road torque's mean since a jump (0: none pending)
    jump_ref: float = 0.0  # that mean, N m
    jump_dir: float = 0.0  # the jump's sign
    surface_s: float = 0.0  # s since control started or a new surface was confirmed
    armed: bool = False  # the slip has been back within RUNAWAY targets since settle_ms after either
    releasing: int = 0  # samples in a row the valve has released at half duty or more
    dither: float = 0.0  # the dither's amplitude now, a share of the target (at most the configured)
    band: bool = False  # the low-pass stages below hold a sample's values
    f1: float = 0.0  # road torque after the first low-pass stage, N m
    f2: float = 0.0  # after the second
    l1: float = 0.0  # slip magnitude after the first stage
    l2: float = 0.0  # after the second


JUMP_CONFIRM = 3  # samples after a jump that must stay beyond it for a new surface
RUNAWAY = 1.5  # a release with the slip beyond this many targets: the slip ran away (a noisy reading's is nearer)
DITHER_SHARE = 0.35  # of the slowest valve's torque rate the dither may take (the rest holds the slip; 0.25 and 0.5 were worse)
SWEEP_SHARE = 0.25  # a slip this share of its mean away, moved with the torque: the curve swept, not a surface


class PeakSeeker:
    def __init__(self, cfg: PeakSeekConfig, b3_hat: float, valve_rate_nm_per_ms: float = math.inf,
                 full_rate_nm_per_ms: float = math.inf, relay: bool = False) -> None:
        """``valve_rate_nm_per_ms``: the slowest torque rate of the valves at full duty (the
        identified ga_hat times the lower end of beta_range); ``full_rate_nm_per_ms``: their
        identified rate at full duty (ga_hat); ``relay``: the law's duty is at a limit by
        design (bang-bang, rule-based, the pure sliding mode), so a full release is no
        evidence of the curve."""
        self.cfg = cfg
        self.relay = relay
        self.jw = 1.0 / b3_hat  # kg m^2
        self.valve_rate = valve_rate_nm_per_ms * 1000.0  # N m/s
        self.full_rate = full_rate_nm_per_ms * 1000.0  # N m/s
        self.w_d = 2.0 * math.pi * cfg.dither_hz

    def fit_dither(self, st: SeekState, road_nm: float, x1: float) -> float:
        """The dither's amplitude the valve can swing within DITHER_SHARE of its slowest
        rate, as a share of the target (at most the configured): per unit share, the
        dither moves the wheel's inertia through its slip, Jw x1 lam w_d, and the tyre's
        force along the curve's rising side (an elasticity of one half), F / 2, at its
        frequency w_d."""
        per_share = self.w_d * (0.5 * road_nm + self.jw * x1 * st.lam_c * self.w_d)
        return min(self.cfg.dither, DITHER_SHARE * self.valve_rate / max(per_share, 1e-9))

    def start(self, st: SeekState, target_mag: float, omega: float) -> None:
        """Control starts: the configured target is the first guess."""
        lo, hi = self.cfg.slip_range
        st.t, st.lam_c, st.omega_prev, st.started, st.dt_prev = 0.0, min(max(target_mag, lo), hi), omega, False, 0.0
        st.lam_0 = st.lam_c
        st.tb_prev = st.tb_pp = st.sat = st.limit_prev = 0.0
        st.slow = False
        st.dither = self.cfg.dither
        st.since = st.surface_s = 0.0
        st.jump_n = st.releasing = 0
        st.armed = st.band = False

    def pause(self, st: SeekState, omega: float) -> None:
        """A cycle out of slip control (a probe of the speed estimator): the target stays,
        the averages start afresh once control resumes."""
        st.omega_prev, st.started, st.since, st.dt_prev, st.band = omega, False, 0.0, 0.0, False
        st.jump_n = 0  # the probe's own release and reapply are no surface

    def with_margin(self, st: SeekState, target_mag: float, v_mps: float) -> float:
        """``target_mag`` as the law should hold it at the estimated vehicle speed ``v_mps``:
        where this seeker has brought the target's centre below the configured target (the
        road's peak lies at or below it), less ``low_speed_margin_mps`` over the speed (at
        most half of it); the slip reading's error in m/s is a growing share of the slip as
        the speed falls, and on the far side of such a peak the curve falls away."""
        m = self.cfg.low_speed_margin_mps
        if m <= 0.0 or st.lam_c >= st.lam_0:
            return target_mag
        return target_mag * max(0.5, 1.0 - m / (max(v_mps, 0.1) * max(target_mag, 1e-3)))

    def target(self, st: SeekState) -> float:
        """This step's target slip magnitude: the centre plus the dither."""
        if st.slow or st.sat > self.cfg.max_saturated:  # the valve cannot follow: no dither either
            return st.lam_c
        return st.lam_c * (1.0 + st.dither * math.sin(2.0 * math.pi * self.cfg.dither_hz * st.t))

    def step(self, st: SeekState, lam_mag: float, tb_nm: float, omega: float, dt: float, duty: float = 0.0,
             tb_max_nm: float = math.inf, lam_law: float | None = None) -> float:
        """A fresh sample: slip magnitude ``lam_mag``, brake torque ``tb_nm``, wheel speed
        ``omega`` (rad/s), ``dt`` s since the last; ``duty``: the last signed valve duty
        (+1 full apply, -1 full release); ``tb_max_nm``: the torque the driver's pedal
        asks for (the master cylinder's); ``lam_law``: the slip magnitude the law regulates
        (filtered; default ``lam_mag``), which a runaway is judged on. Returns the next
        target's magnitude."""
        c = self.cfg
        settle = c.settle_ms / 1000.0
        a_sat = min(dt / (c.saturation_window_ms / 1000.0), 1.0) if dt > 0 else 0.0
        at_limit = 1.0 if duty >= 0.999 else -1.0 if duty <= -0.999 else 0.0
        # the same limit twice in a row (a relay law's every limit: its duty is there by design)
        held = at_limit != 0.0 and (self.relay or at_limit == st.limit_prev)
        st.limit_prev = at_limit
        st.sat += a_sat * ((1.0 if held else 0.0) - st.sat)
        x1 = omega / max(1.0 - lam_mag, 0.05)
        st.dither = self.fit_dither(st, st.m_f if st.started else tb_nm, x1)
        st.slow = st.dither < DITHER_SHARE * c.dither  # the configured dither would take the valve's whole rate
        step = c.rate_per_s * dt
        if (st.slow or st.sat > c.max_saturated) and st.lam_c > st.lam_0:
            # no slope to trust: back down towards the configured target, which needs none
            # (never up: a target the seeker lowered was lowered for a reason)
            st.lam_c -= min(step, st.lam_c - st.lam_0)
        quick = tb_max_nm <= c.release_reach_s * self.full_rate  # the valve takes the pedal's torque away in time
        away = (lam_mag if lam_law is None else lam_law) > RUNAWAY * st.lam_c
        if not away and st.surface_s >= settle:
            st.armed = True
        st.releasing = st.releasing + 1 if duty <= -0.5 else 0
        if st.releasing >= 2 and away and st.armed and quick and not self.relay and not st.slow and not st.jump_n:
            # a held release and the slip run away beyond the target, with a valve that takes the
            # pedal's whole torque away within release_reach_s and swings the dither's: the
            # curve falls there faster than the loop can hold (past a sharp peak, the slip
            # runs away): down towards the stable side
            st.lam_c = max(st.lam_c - step, c.slip_range[0])
        # the road's torque one sample back, from the central difference around it: the
        # speed noise of that sample is in its slip but not in the torque (a shared noise
        # would correlate them, a slope that is not the tyre's)
        # A toothed-wheel reading is its speed's mean over the period before it, so that
        # difference is the deceleration half a period before the sample: the brake
        # torque is taken there too (the mean of the sample's and the one before).
        have = st.dt_prev > 0 and dt > 0
        road = (1.0 - self.cfg.torque_align) * st.tb_prev + self.cfg.torque_align * st.tb_pp + self.jw * (omega - st.omega_pp) / (dt + st.dt_prev) if have else 0.0
        lam_then = st.lam_prev
        st.omega_pp, st.omega_prev, st.tb_pp, st.tb_prev, st.lam_prev, st.dt_prev = st.omega_prev, omega, st.tb_prev, tb_nm, lam_mag, dt
        st.t += dt
        if not have:
            return self.target(st)
        lam_mag = lam_then
        if c.band_hz > 0.0:  # both alike: the same filter keeps the two samples' noises uncorrelated
            if not st.band:
                st.f1 = st.f2 = road
                st.l1 = st.l2 = lam_mag
            b = 1.0 - math.exp(-2.0 * math.pi * c.band_hz * dt)
            st.f1 += b * (road - st.f1)
            st.f2 += b * (st.f1 - st.f2)
            st.l1 += b * (lam_mag - st.l1)
            st.l2 += b * (st.l1 - st.l2)
            road, lam_mag, st.band = st.f2, st.l2, True
        st.since += dt
        st.surface_s += dt
        if st.jump_n:  # a jump seen: a new surface once the next samples stay beyond it too
            if (road - st.jump_ref) * st.jump_dir > c.jump_share * st.jump_ref:
                st.jump_n += 1
                if st.jump_n > JUMP_CONFIRM:  # the target found belonged to the old surface
                    st.lam_c, st.jump_n = st.lam_0, 0  # (up too: a target lowered on the old surface was lowered for it)
                    st.surface_s, st.armed = 0.0, False
            else:  # one sample's noise
                st.jump_n = 0
        if st.since < settle:  # the entry's transient: not the tyre's curve
            return self.target(st)
        if not st.started:  # the first sample after it seeds the averages
            st.m_f, st.m_l, st.started, st.n = road, lam_mag, True, 0.0
            st.c_fl = st.c_ll = st.c_ff = 0.0
            return self.target(st)
        if abs(road - st.m_f) > c.jump_share * st.m_f:
            # the road's torque jumped (a new surface): not the slip's doing, so not the
            # curve's slope; measure afresh once the law has settled on it
            st.started, st.since = False, 0.0
            # a new surface moves the torque and the slip apart (less grip: the torque falls,
            # the wheel slows; more: the torque rises, the wheel spins up); the two moving
            # together far from the slip's mean is the curve's rising side, swept by the
            # wheel's recovery from a runaway (seen: every entry's recovery on a sharp peak
            # taken for a new surface, the target back at the configured one above the peak)
            along = (road - st.m_f) * (lam_mag - st.m_l) > 0.0 and abs(lam_mag - st.m_l) > SWEEP_SHARE * st.m_l
            if c.jump_restart and not self.relay and not along:  # a relay law's road torque jumps with its own cycle
                st.jump_n, st.jump_ref, st.jump_dir = 1, st.m_f, 1.0 if road > st.m_f else -1.0
            return self.target(st)
        window = c.window_ms / 1000.0
        a = min(dt / window, 1.0)
        st.m_f += a * (road - st.m_f)
        st.m_l += a * (lam_mag - st.m_l)
        df, dl = road - st.m_f, lam_mag - st.m_l
        st.c_fl += a * (df * dl - st.c_fl)
        st.c_ll += a * (dl * dl - st.c_ll)
        st.c_ff += a * (df * df - st.c_ff)
        st.n += dt
        if st.n >= window and st.c_ll > (0.1 * st.dither * st.lam_c) ** 2 and st.m_f > 0 and st.m_l > 0:
            e = (st.c_fl / st.c_ll) * st.m_l / st.m_f  # d ln F / d ln slip
            excess = abs(e) - c.elasticity_deadband
            if c.significance > 0.0:  # the slope's standard error from the fit's residual
                dof = 4.0 * window * c.band_hz if c.band_hz > 0.0 else 2.0 * window / dt
                resid = max(st.c_ff - st.c_fl * st.c_fl / st.c_ll, 0.0)
                se = math.sqrt(resid / (st.c_ll * max(dof, 1.0))) * st.m_l / st.m_f
                excess = min(excess, abs(e) - c.significance * se)
            # a valve at its limit does not follow the target: the slip's motion is then the
            # valve's, not the dither's, and the slope not the tyre's; but a slope past the
            # peak on a valve that follows the dither (not slow) is the curve's limit cycle
            # there, and down is the stable side (a relay law's limits are its own)
            past = e < 0.0 and not self.relay
            if excess > 0 and (st.sat <= c.max_saturated or past) and not st.slow:
                move = math.copysign(min(excess / c.elasticity_full_rate, 1.0), e)
                lo, hi = c.slip_range
                st.lam_c = min(max(st.lam_c + c.rate_per_s * dt * move, lo), hi)
        return self.target(st)
