"""Typed configuration of the ABS controller node."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from abs_common import config as cfgmod
from abs_common.config import ConfigError, field
from abs_common.dbc import data_dir
from abs_common.netcfg import BusConfig, RealtimeConfig, SecurityConfig, WireConfig

from .stability import check_kv_dt

LAWS = ("robust", "smc", "smc_minor_loop", "smc_boundary_layer", "rule_based", "bang_bang", "commission", "none")
CONTROL_LAWS = tuple(law for law in LAWS if law != "commission")  # the laws that brake (commission excites)


@dataclass(frozen=True)
class WheelParams:
    radius_m: float = field(0.30, gt=0.05, le=1.0, doc="rolling radius the controller assumes")
    brake_gain_nm_per_bar: float = field(12.0, gt=0, le=200, doc="estimated brake torque per bar (torque ceiling and bumpless entry)")
    target_slip: float = field(-0.10, ge=-0.95, lt=0, doc="braking lambdaT in the paper's sign (negative)")
    spin_target_slip: float = field(0.10, gt=0, le=0.95, doc="antispin lambdaT (positive)")


@dataclass(frozen=True)
class ActuatorModel:
    model: Literal["integrator", "integrator_ramp", "integrator_lag"] = field(
        "integrator_ramp",
        doc="Ga(s) = ga/s with the torque taken to step to Tbc (the paper's Eq. 10b), ga/s with the torque "
        "ramping over the period, or ga/(s (tau s + 1))",
    )
    lag_ms: float = field(4.0, gt=0, le=100, doc="tau of the integrator_lag model (4 ms: a 40 Hz solenoid)")


@dataclass(frozen=True)
class PeakSeekConfig:
    """The target slip found on the road: extremum seeking on the tyre's force (abs_node.peakseek)."""

    enabled: bool = field(False, doc="move each wheel's braking target slip towards the tyre's force peak while the wheel is controlled (the paper's experiments hold a fixed target: off)")
    dither: float = field(0.08, ge=0, le=0.5, doc="the largest amplitude of the sine added to the target, as a share of the target (a tyre's curve scales with its peak slip), so the slope is always measurable; shrunk where it would take more than DITHER_SHARE (0.35) of the slowest valve's torque rate, and where that leaves less than DITHER_SHARE of this amplitude the valve counts as slow: no dither, no seeking (abs_node.peakseek)")
    dither_hz: float = field(5.0, gt=0, le=50, doc="the dither's frequency")
    window_ms: float = field(100.0, gt=0, le=2000, doc="time constant of the averages the force/slip slope is estimated from")
    rate_per_s: float = field(0.5, gt=0, le=10, doc="fastest change of the target slip, per second")
    elasticity_deadband: float = field(0.06, ge=0, doc="the force's elasticity in the slip (d ln F / d ln slip) within which the target stays: a flat top, or the estimate's noise")
    elasticity_full_rate: float = field(0.25, gt=0, doc="the elasticity beyond the deadband at which the target moves at full rate")
    slip_range: tuple[float, float] = field((0.04, 0.35), gt=0, lt=1, doc="the target slip's magnitude stays in this range")
    band_hz: float = field(0.0, ge=0, le=100, doc="the road torque and the slip are low-passed alike (two first-order stages at this corner) before the slope's averages and the jump test: the slope lives at dither_hz, above it a noisy speed reading's differentiated noise dominates (0: none)")
    significance: float = field(0.0, ge=0, le=10, doc="the target moves only on an elasticity this many standard errors from zero (the fit's residual over the window's independent samples: 4 x window_ms/1000 x band_hz with the band limit, else 2 x window_ms/1000 over the step's dt); a flat top's or a noisy reading's slope is then no step (0: none)")
    torque_align: float = field(0.5, ge=0, le=1, doc="where the brake torque is taken between the last two samples to pair with the wheel speed's central difference (0.5: a toothed-wheel reading, its speed's mean over the period before it; 0: an instantaneous one); a misalignment biases the slope by Jw x1 w_d^2 per period of it")
    settle_ms: float = field(150.0, ge=0, doc="after control starts (or a probe, or a jump), the entry's transient passes this long before the slope is measured")
    max_saturated: float = field(0.1, ge=0, le=1, doc="the target holds, and the dither stops, while more than this share of recent duties (saturation_window_ms) were held at a limit, full apply or full release as the one before: a valve too slow to follow (a duty thrown between the two limits by a noisy speed reading is not: the valve follows its mean); a slope past the peak still brings the target down (the stable side: the limits are then a sharp peak's limit cycle), except under a relay law")
    saturation_window_ms: float = field(1000.0, gt=0, doc="time constant of that share")
    release_reach_s: float = field(0.3, gt=0, doc="a held release with the slip run away beyond the target (abs_node.peakseek) lowers the target only where the valve at its identified rate (ga_hat) takes the pedal's whole torque (the master cylinder's) away within this long: a slower valve's full release is its own lag, not the curve")
    jump_share: float = field(0.3, gt=0, doc="a road torque this share away from its running mean is a new surface, not the curve: the slope is measured afresh after settle_ms")
    jump_restart: bool = field(True, doc="on such a jump, confirmed by the next three samples (one sample's is a noisy sensor's), the target starts again from the configured one, up too (kept below it, a target lowered on a wet drum cost the dry one after it: sensor_noisy 0.968 -> 0.960): the target found belonged to the old surface (seen: a wet drum's 0.15-0.19 kept onto a dry one whose peak is at 0.1, the slip past it); not under a relay law (bang-bang, rule-based, pure sliding mode), whose own phases make the road's torque jump (seen: rule-based 0.800 -> 0.788 over the family)")
    low_speed_margin_mps: float = field(0.03, ge=0, le=1, doc="once the seeker has brought a wheel's target below the configured one (the road's peak at or below it, the curve falling beyond), the target's magnitude comes down by this speed over the estimated vehicle speed (at most by half): the slip reading's error in m/s (the estimate's; the wheel reading's lag behind the estimate, which grows as the tooth edges thin out) is a growing share of the slip as the speed falls (seen: a light wheel on a 0.05 peak held at its 0.039 target read 0.008 of slip too little at 2.5 m/s, its true slip past the peak into a lock; with 0.03 m/s, over ten seeds, its 6 locks gone and efficiency 0.943 -> 0.972); 0: none")
    min_speed_mps: float = field(5.0, ge=0, doc="below this estimated vehicle speed the target holds: the wheel's few tooth edges per period make its slope estimate wander (seen at 2-4 m/s on a light wheel, past the peak into a lock)")

    def __post_init__(self) -> None:
        lo, hi = self.slip_range
        if not lo < hi:
            raise ValueError(f"slip_range: lower end {lo} not below upper end {hi}")


@dataclass(frozen=True)
class ControllerConfig:
    law: Literal[LAWS] = field("robust", doc="robust: the paper's Eq. 10; smc, smc_minor_loop, smc_boundary_layer: its steps towards it; rule_based: apply/hold/release phases; bang_bang: full apply or release by the sign of the slip error; commission: the excitation of a commissioning run (abs-node identify); none: base braking")
    b3_hat: float = field(1.4, gt=0, doc="estimate of b3 = 1/Jw, 1/(kg m^2)")
    ga_hat_nm_per_ms: float = field(20.0, gt=0, doc="estimated valve torque rate at full duty, N m/ms")
    kv_dt: float | Literal["optimal"] = field("optimal", gt=0, doc="kv times dt; 'optimal': Eq. 15's criterion for the modelled loop at beta_range's upper end (abs_node.design); checked against Eq. 13b when the law is built")
    beta_range: tuple[float, float] = field((0.2, 1.2), gt=0, lt=2, doc="range of beta = b3 ga / (b3_hat ga_hat) the design must hold for")
    smc_gain: float = field(25.0, gt=0, doc="k of the sliding-mode laws, 1/s")
    boundary_layer: float = field(0.05, gt=0, le=1, doc="phi of the boundary-layer law (slip)")
    actuator: ActuatorModel = field(default_factory=ActuatorModel)
    measurement_delay: float = field(0.5, ge=0, le=2, doc="periods the slip measurement trails its sample (0.5: speed averaged over the last period); the minor loop aligns the modelled torque with it (not for the integrator model)")
    slip_filter: float = field(0.5, gt=0, le=1, doc="first-order low-pass factor on the measured slip per period (1: none); the minor loop low-passes its modelled torque by the same factor (not for the integrator model)")
    slip_filter_speed_mps: float | None = field(None, gt=0, le=100, doc="the vehicle speed slip_filter was sized at for the wheel-speed noise (identification: the speed it measured the noise at); above it the factor falls as this speed over the vehicle's, since a toothed wheel's edge-timing jitter makes the speed reading's noise grow with the speed (seen on the family's 30 m/s low-mu stop: the duty at a limit in 0.117 -> 0.070 of the cycles behind a 3 N m/ms valve, 0.106 -> 0.076 behind 0.3 N m/ms); none: a fixed factor")
    rebuild_share: float = field(0.5, ge=0, lt=1, doc="robust law, braking: once the slip has settled near its target, a fall below this share of it (the wheel under-braked: a grippier road) is rebuilt at full apply until the slip is back above it; the law alone raises the torque only by (x/b3_hat) kv e per period there, which a stiff tyre's rising side absorbs (only where the valve takes the pedal's torque within 0.3 s, above 5 m/s; 0: off, the paper's law)")
    hold_stale: bool = field(True, doc="hold the valves for a period whose wheel speed is a repeat (no new tooth edge), and step on the next fresh sample over the elapsed time")
    wheel_edges_per_rev: int = field(96, ge=0, le=4000, doc="edges per turn the speed sensors time (48 teeth, both flanks); adds half an edge interval to measurement_delay (0: do not)")
    supply_bar: float = field(0.0, ge=0, le=400, doc="pump pressure available to the inlet valves in antispin (0: none)")
    peak_seeking: PeakSeekConfig = field(default_factory=PeakSeekConfig)
    rear_select_low: bool = field(False, doc="four channels (a car): one controller for the rear axle on the rear wheel that slips more, its command to both rear valves (production ABS's select-low: equal rear brake forces, the rear's side force kept on split mu); off: every wheel on its own, as the paper")

    def __post_init__(self) -> None:
        lo, hi = self.beta_range
        if not lo <= hi:
            raise ValueError(f"beta_range: lower end {lo} above upper end {hi}")


@dataclass(frozen=True)
class ActivationConfig:
    slip_fraction: float = field(0.5, gt=0, le=1.5, doc="control starts once |slip| exceeds this fraction of |target|")
    wheel_decel_g: float = field(4.0, gt=0, le=50, doc="or once the wheel (rim) decelerates faster than this (braking)")
    min_speed_mps: float = field(2.0, ge=0, le=20, doc="control ends below this vehicle speed")
    antispin: bool = field(True, doc="allow antispin control when the pedal is off")


@dataclass(frozen=True)
class EstimatorConfig:
    source: Literal["estimator", "drum"] = field("estimator", doc="vehicle speed from wheels + accelerometer, or the test cell's drum reference")
    accel_lag_ms: float = field(5.3, ge=0, le=100, doc="accelerometer first-order lag to compensate")
    wheel_noise_mps: float = field(0.03, gt=0, doc="standard error of a free-rolling wheel's rim speed as a measure of the vehicle's (the filter's R)")
    accel_noise_mps2: float = field(0.003, ge=0, doc="white error of the acceleration the speed integrates, m/s^2 per root hertz (the filter's Q for v: sensor noise, lag)")
    bias_drift_mps2: float = field(0.001, ge=0, doc="random walk of the accelerometer's bias, m/s^2 per root second (the filter's Q for b: temperature, pitch, grade)")
    initial_bias_g: float = field(0.05, gt=0, doc="the bias's standard uncertainty at start, g")
    probe: bool = field(True, doc="on long stops release the rear wheel for a moment when the speed's uncertainty needs a measurement")
    probe_tolerance: float = field(0.02, gt=0, lt=1, doc="the speed error the estimate must stay within, as a share of the speed (probe_floor_mps at least); a probe comes at three quarters of it (2 sigma)")
    probe_floor_mps: float = field(0.3, gt=0, doc="the least speed error that needs no probe, m/s")
    probe_min_speed_mps: float = field(5.0, ge=0, doc="no probe below this speed (the stop is nearly over)")
    probe_max_s: float = field(1.0, gt=0, doc="a probe ends after this long even if the wheel did not roll free")
    free_rolling_bar: float = field(2.0, ge=0, doc="a wheel with less brake pressure is judged free rolling")
    probe_free_share: float = field(0.05, gt=0, le=1, doc="a probed wheel measures the speed only once its pressure is also below this share of the pressure it was braked with as the probe began (where that was above free_rolling_bar): on a low-mu road a bar or two still hold a wheel at about 1 % slip (seen: the 0.1 N m/ms valve's probe at mu 0.08 measured at 1.7 bar, the wheel 0.19 m/s slow, the estimate 0.25 m/s low for the rest of the stop and the true slip past the peak into a lock at 2.7 m/s)")
    pressure_source: Literal["caliper", "master"] = field("caliper", doc="brake pressure per wheel from the caliper sensors, or the master cylinder's (cars without caliper sensors)")


@dataclass(frozen=True)
class RuleBasedConfig:
    """Classical apply/hold/release ABS (in the style of the Bosch phases)."""

    decel_threshold_g: float = field(1.0, gt=0, doc="-a: wheel deceleration that ends the apply phase")
    accel_threshold_g: float = field(0.5, gt=0, doc="+a: wheel acceleration that ends the release phase hold")
    release_slip: float | Literal["target"] = field("target", gt=0, lt=1, doc="slip magnitude that starts the release; target: the wheel's target slip (the same constant every law gets)")
    reapply_duty: float = field(0.05, gt=0, le=1, doc="pulsed reapply duty")


@dataclass(frozen=True)
class BangBangConfig:
    """The textbook slip-threshold law: the pressure rises at full rate while the slip is
    below its target, falls at full rate beyond it, and holds inside the deadband."""

    deadband: float = field(0.02, ge=0, le=0.5, doc="slip band around the target in which the valves hold")


@dataclass(frozen=True)
class SupervisorConfig:
    max_wheel_accel_mps2: float = field(800.0, gt=0, doc="a wheel-speed step implying more than this at the rim is implausible (the emulator's wheels reach 420 m/s^2 when they lock on the wet drum under full pedal; a toothed-wheel sensor that stops seeing edges at 9 m/s falls by 1200 m/s^2 in its first period)")
    max_wheel_spread: float = field(0.15, gt=0, le=1, doc="relative spread between the wheels allowed when not braking")
    accel_range_g: float = field(2.0, gt=0, doc="|AccelX| above this is out of range")
    stuck_min_repeats: int = field(3, ge=2, doc="a sensor reading repeated bit for bit this many times in a row may be stuck; it is when the physics says it must have changed (stuck_speed_change_mps, stuck_pressure_change_bar) or, at a steady speed, when the sensor's own noise makes such a run improbable (stuck_false_alarm)")
    stuck_speed_change_mps: float = field(0.03, gt=0, doc="a wheel reading frozen while the vehicle's speed (the accelerometer's integral, its learned bias removed, at a mean of at least 0.05 g) changed by more than this is stuck")
    stuck_pressure_change_bar: float = field(3.0, gt=0, doc="a wheel reading frozen while that wheel's brake pressure changed by more than this, and the speed change that torque change implies over the frozen time (kb dp t b3_hat) passes the sensor's resolution, is stuck (the brake torque changed, so must the wheel's speed)")
    stuck_false_alarm: float = field(1e-8, gt=0, lt=0.01, doc="the per-cycle false-alarm probability the repetition rule is sized for, from each sensor's repeat rate learned at steady speeds (a noise-free sensor repeats often: the rule stays off and a steady reading is healthy); the test cell's accelerometer repeats 14-18 % of its readings: 10-11 in a row")
    timeout_latch_ms: float = field(100.0, ge=0, doc="a message timeout makes the valves passive at once (state DEGRADED, the code shown); lasting longer than this it latches FAULT; 0: latch at once")
    overrun_cycles: int = field(3, ge=1, doc="consecutive late cycles that are a loop overrun fault")
    recovery: Literal["latched", "auto"] = field("latched", doc="FAULT clears only on restart / pedal release at standstill (latched) or after recovery_s of good input (auto)")
    recovery_s: float = field(1.0, gt=0)
    foreign_sender: Literal["fault", "count"] = field("fault", doc="a frame with one of this node's own IDs that it did not send: FOREIGN_SENDER fault, or only counted")
    accel_stuck_on: Literal["cycles", "frames"] = field("cycles", doc="the accelerometer's repeats are counted per control cycle (the test cell: a VEHICLE_MOTION frame every cycle) or per new VEHICLE_MOTION frame (a car's accelerometer at 10-50 Hz, its value held between frames)")


# ``profile: vehicle``: the defaults for a car's sensors (docs/replay-maps.md, "The vehicle
# profile"); every key can still be set. The test cell's profile is the dataclasses' defaults.
VEHICLE_PROFILE: dict[str, Any] = {
    "dbc": "dbc/abs_vehicle.dbc",  # four channels, FL FR RL RR
    "period_ms": 10.0,  # a car's wheel-speed frames come every 10-20 ms
    "deadline_ms": 5.0,
    "front": {"radius_m": 0.35},
    "rear": {"radius_m": 0.35, "brake_gain_nm_per_bar": 7.0},
    "activation": {"antispin": False},  # traction control is the car's (its TCS brake torque is no pedal)
    # no caliper sensors; a car's accelerometer (10-50 Hz, filtered, pitch and grade in it) is
    # trusted less against the wheels than the test cell's
    "estimator": {"pressure_source": "master", "accel_noise_mps2": 0.03},
    "supervisor": {
        "accel_stuck_on": "frames",  # a 10-50 Hz accelerometer repeats its value between frames
        "max_wheel_spread": 0.35,  # launches: driven wheels spin ahead of the others
    },
    "wire": {"timeout_cycles": 10.0},  # 100 ms at 10 ms: the jitter of a car's bus (5-42 ms)
}
PROFILES = ("testcell", "vehicle")


@dataclass(frozen=True)
class AbsConfig:
    profile: Literal[PROFILES] = field("testcell", doc="testcell: the defaults below (the test cell's sensors); vehicle: the defaults of VEHICLE_PROFILE for a car's sensors (docs/replay-maps.md)")
    period_ms: float = field(5.0, ge=1, le=100, doc="control period dt")
    clock: Literal["wall", "sim"] = field("wall", doc="wall: monotonic clock, step on WHEEL_SPEEDS; sim: time from SIM_TIME, step at its arrival")
    trigger: str = field("WHEEL_SPEEDS", doc="the cycle's sensor frame")
    deadline_ms: float = field(2.0, gt=0, le=100, doc="a command that leaves later than this after its trigger frame is a late cycle")
    front: WheelParams = field(default_factory=WheelParams)
    rear: WheelParams = field(default_factory=lambda: WheelParams(brake_gain_nm_per_bar=7.0))
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    activation: ActivationConfig = field(default_factory=ActivationConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    rule_based: RuleBasedConfig = field(default_factory=RuleBasedConfig)
    bang_bang: BangBangConfig = field(default_factory=BangBangConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    bus: BusConfig = field(default_factory=BusConfig)
    wire: WireConfig = field(default_factory=WireConfig)
    security: SecurityConfig = field(default_factory=SecurityConfig)
    dbc: str | None = None

    def __post_init__(self) -> None:
        c = self.controller
        if c.kv_dt != "optimal":  # 'optimal' is resolved (inside the bound) when the law is built
            check_kv_dt(float(c.kv_dt), c.beta_range[1], self.period_ms)
        if self.deadline_ms > self.period_ms:
            raise ValueError(
                f"deadline_ms: {self.deadline_ms:g} ms is longer than the period ({self.period_ms:g} ms): "
                "a command must leave before the next cycle's trigger"
            )

    @property
    def dt(self) -> float:
        return self.period_ms / 1000.0

    def axle(self, name: str) -> WheelParams:
        """The wheel parameters of an axle (``front``/``rear``): both wheels of a car's axle share them."""
        return self.front if name == "front" else self.rear

    def check_channels(self, channels: tuple) -> None:
        """One line unless the configuration suits the contract's channels."""
        if self.controller.rear_select_low and len(channels) != 4:
            raise ConfigError(f"controller.rear_select_low needs a car's four channels; the DBC ({self.dbc or 'abs_testcell.dbc'}) has {len(channels)}")


def default_abs_path() -> Path:
    return data_dir("configs") / "abs_node.yaml"


def load_abs(path: str | Path | None = None, overrides: dict[str, Any] | None = None, overrides_src: str = "") -> AbsConfig:
    """Controller config from ``path`` (default configs/abs_node.yaml) with optional overrides."""
    p = Path(path) if path is not None else default_abs_path()
    raw = cfgmod.read_yaml(p) or {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{p}: (top level): expected a mapping")
    if raw.get("profile") == "vehicle":
        raw = cfgmod.deep_merge(VEHICLE_PROFILE, raw)
    base = cfgmod.build(AbsConfig, raw, str(p))
    if not overrides:
        return base
    return cfgmod.override(base, overrides, f"{overrides_src or 'overrides'}: controller")


__all__ = ["AbsConfig", "CONTROL_LAWS", "LAWS", "load_abs", "replace"]
