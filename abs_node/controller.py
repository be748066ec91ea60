"""One wheel's controller: everything between the measurements and the valve duty.

Per cycle, for one wheel: the slip from the estimated vehicle speed and the wheel
speed, low-pass filtered while controlled (``controller.slip_filter``); activation
(braking: the pedal is down and the slip passes ``slip_fraction`` of the target, or
the rim decelerates faster than ``wheel_decel_g``; antispin: the pedal is up and the
slip passes the fraction of the spin target) and deactivation (pedal released, below
``min_speed_mps``, or a spin that has died down); the target and the torque ceiling of
the mode (the master cylinder's pressure braking, the pump's in antispin); then the
law (``control.Law``: the robust law, its sliding-mode steps, the rule-based baseline).
"""

from __future__ import annotations

from .config import AbsConfig, WheelParams
from .control import (
    BRAKE,
    SPIN,
    BangBang,
    Excitation,
    Law,
    LawInput,
    RuleBasedAbs,
    SlipLaw,
    WheelControlState,
    slip_braking,
)
from .design import resolve_kv_dt
from .inputs import Measurements
from .peakseek import PeakSeeker, SeekState

G = 9.80665


def make_law(cfg: AbsConfig) -> tuple[Law | None, float | None]:
    """The configured law and, for the paper's laws, its resolved kv * dt."""
    law = cfg.controller.law
    if law == "none":
        return None, None
    if law == "rule_based":
        return RuleBasedAbs(cfg), None
    if law == "bang_bang":
        return BangBang(cfg), None
    if law == "commission":
        return Excitation(cfg), None
    kv_dt = resolve_kv_dt(cfg)
    return SlipLaw(cfg, kv_dt), kv_dt


class WheelController:
    def __init__(self, cfg: AbsConfig, wheel: WheelParams, index: int, law: Law | None) -> None:
        self.cfg = cfg
        self.wheel = wheel
        self.i = index
        self.law = law
        self.st = WheelControlState()
        self.act = cfg.activation
        self.alpha = cfg.controller.slip_filter
        self.filter_speed = cfg.controller.slip_filter_speed_mps
        self.supply_bar = cfg.controller.supply_bar
        self.radius = wheel.radius_m
        self.dt = cfg.dt
        self.inp = LawInput(0.0, 0.0, 0.0, 0.0, 0.0, self.radius, cfg.dt, True, brake_gain=wheel.brake_gain_nm_per_bar)
        ps = cfg.controller.peak_seeking
        c = cfg.controller
        valve_rate = c.ga_hat_nm_per_ms * c.beta_range[0]  # the slowest torque rate the design holds for
        self.seeker = PeakSeeker(ps, c.b3_hat, valve_rate, c.ga_hat_nm_per_ms, law.relay) if ps.enabled and law is not None and not law.always_active else None
        self.seek = SeekState()
        self.seek_min_speed = ps.min_speed_mps
        self.braking_target = wheel.target_slip  # the seeker's, while it runs

    @property
    def active(self) -> bool:
        return self.st.active

    @property
    def probing(self) -> bool:
        """Released for the speed estimator (a probe), or reapplying after it: not under
        slip control this cycle."""
        return self.st.active and self.st.probing

    def slip_of(self, m: Measurements, v: float, i: int) -> float:
        """The slip of channel ``i``'s reading at the estimated speed ``v`` (unfiltered)."""
        return slip_braking(v / self.radius, m.omega[i])

    def passive(self) -> None:
        """INIT, DEGRADED or FAULT: the valves are not controlled."""
        self.st.active = False
        self.st.probing = False

    def update(self, m: Measurements, v: float, new_edge: bool, probe: bool = False) -> tuple[float, float]:
        """(slip, signed valve duty) of this cycle at the estimated speed ``v`` (m/s).
        ``probe``: the speed estimator asks for this wheel released (it measures the vehicle's
        speed rolling free); the law takes up again, bumpless, when the probe ends."""
        c, i, act, dt = self.st, self.i, self.act, self.dt
        x1 = v / self.radius
        x2 = m.omega[i]
        lam = lam_raw = slip_braking(x1, x2)
        a = 1.0
        if m.fresh and self.alpha < 1.0 and (self.law is None or self.law.filtered):
            a = self.alpha
            if self.filter_speed is not None and v > self.filter_speed:
                a *= self.filter_speed / v  # the speed noise grows with the speed
            lam = c.lam_f = c.lam_f + a * (lam - c.lam_f) if c.active else lam
        if self.law is None or not (m.fresh or self.law.always_active):  # no law, or no new sample: hold
            return lam, 0.0
        wp = self.wheel
        if self.law.always_active:  # the commissioning excitation: from the pedal application on
            if not c.active and m.pedal:
                self.law.enter(c, BRAKE, lam, x1, x2, 0.0, x2)
        elif c.active:
            if c.mode == BRAKE and (not m.pedal or v < act.min_speed_mps) or c.mode == SPIN and (m.pedal or lam < 0.2 * wp.spin_target_slip and c.tbc <= 0.0):
                c.active = False
        if not c.active and not self.law.always_active:
            if m.pedal and v > act.min_speed_mps:
                wheel_acc = (m.rim[i] - c.omega_prev * self.radius) / (m.dt or dt) if c.omega_prev else 0.0
                if lam <= act.slip_fraction * wp.target_slip or wheel_acc < -act.wheel_decel_g * G:
                    self.law.enter(c, BRAKE, lam, x1, x2, wp.brake_gain_nm_per_bar * m.pressure_bar[i], x2)
                    self.braking_target = wp.target_slip
                    if self.seeker is not None:
                        self.seeker.start(self.seek, -wp.target_slip, x2)
            elif not m.pedal and act.antispin and self.supply_bar > 0 and v >= 0.0:
                if lam >= act.slip_fraction * wp.spin_target_slip:
                    self.law.enter(c, SPIN, lam, x1, x2, 0.0, x2)
        u = 0.0
        if c.active and c.mode == BRAKE and not self.law.always_active:
            tb_now = wp.brake_gain_nm_per_bar * m.pressure_bar[i]
            if probe:  # released for the speed estimator; the torque before it is kept
                if not c.probing:
                    c.probing, c.tb_before = True, tb_now
                c.omega_prev = x2
                if self.seeker is not None:  # the seeker's target stays; it measures again after the probe
                    self.seeker.pause(self.seek, x2)
                return lam, -1.0
            if c.probing:
                # the probe is over: back to the torque before it at full apply (the law alone
                # would take it up at its regulation rate), then the law takes up, bumpless
                if tb_now < 0.9 * c.tb_before and lam > act.slip_fraction * wp.target_slip:
                    c.omega_prev = x2
                    if self.seeker is not None:
                        self.seeker.pause(self.seek, x2)
                    return lam, 1.0
                c.probing = False
                self.law.enter(c, BRAKE, lam, x1, x2, tb_now, x2)
        if c.active:
            braking = c.mode == BRAKE
            inp = self.inp  # one LawInput per wheel, filled each cycle
            inp.lam, inp.x1, inp.x2, inp.new_edge, inp.dt_sample, inp.filter_alpha = lam, x1, x2, new_edge, m.dt, a
            if braking and self.seeker is not None and m.fresh:
                if v < self.seek_min_speed:  # too few tooth edges for a slope: the target holds
                    self.seeker.pause(self.seek, x2)
                else:
                    self.braking_target = -self.seeker.step(
                        self.seek, -lam_raw, wp.brake_gain_nm_per_bar * m.pressure_bar[i], x2, m.dt or dt, c.u, wp.brake_gain_nm_per_bar * m.master_bar, -lam
                    )
            inp.target = self.braking_target if braking else wp.spin_target_slip
            inp.target_centre = 0.0
            if braking and self.seeker is not None:  # below a peak the seeker found, a margin at low speed
                inp.target = -self.seeker.with_margin(self.seek, -inp.target, v)
                inp.target_centre = -self.seeker.with_margin(self.seek, self.seek.lam_c, v)
            inp.supply_bar = m.master_bar if braking else self.supply_bar
            inp.tb_max = wp.brake_gain_nm_per_bar * inp.supply_bar
            inp.pressure_bar = m.pressure_bar[i]
            u = self.law.update(c, inp)
        if not (c.active and self.law.updates_omega_prev):
            c.omega_prev = x2
        return lam, u

    def target(self) -> float:
        """The target slip of the wheel's mode (for ABS_DIAG): while braking under control, the
        one the law held last (the seeker's, with its low-speed margin)."""
        return self.wheel.spin_target_slip if self.st.mode == SPIN else self.inp.target if self.st.active else self.braking_target
