"""Typed configuration of the test cell emulator and of test scenarios."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from abs_common import config as cfgmod
from abs_common.config import ConfigError, deep_merge, field
from abs_common.dbc import data_dir
from abs_common.errframes import check_condition
from abs_common.netcfg import BusConfig, RealtimeConfig, SecurityConfig, WireConfig

from .tyre import PRESETS, Surface, peak_surface

MPH = 0.44704  # m/s
VEHICLE_DBC = "dbc/abs_vehicle.dbc"  # the four-wheel contract (a shipped_path)


@dataclass(frozen=True)
class SurfaceSpec:
    """An inline mu-slip curve."""

    model: Literal["burckhardt", "magic_formula", "peak"]
    params: tuple[float, ...] = field(doc="burckhardt: [c1, c2, c3]; magic_formula: [B, C, D, E]; peak: [slip, mu] of the curve's maximum (a magic formula through it)")
    name: str = "custom"

    def __post_init__(self) -> None:
        n = {"burckhardt": 3, "magic_formula": 4, "peak": 2}[self.model]
        if len(self.params) != n:
            raise ValueError(f"params: {self.model} takes {n} numbers, got {len(self.params)}")
        if self.model == "peak" and not (0.02 <= self.params[0] <= 0.5 and 0.02 <= self.params[1] <= 2.0):
            raise ValueError(f"params: a peak at slip 0.02..0.5 with mu 0.02..2, got {list(self.params)}")


SurfaceRef = str | SurfaceSpec


def resolve_surface(ref: SurfaceRef) -> Surface:
    if isinstance(ref, SurfaceSpec):
        if ref.model == "peak":
            return peak_surface(ref.params[0], ref.params[1], ref.name)
        p = tuple(ref.params) + (0.0,) * (4 - len(ref.params))
        return Surface(ref.name, ref.model, p)  # type: ignore[arg-type]
    try:
        return PRESETS[ref]
    except KeyError:
        raise ValueError(f"unknown surface {ref!r} (presets: {', '.join(PRESETS)})") from None


def check_surface(ref: SurfaceRef) -> None:
    """A ValueError (``surface: ...``) unless ``ref`` names a surface (a wheel's ``surface`` key)."""
    try:
        resolve_surface(ref)
    except ValueError as exc:
        raise ValueError(f"surface: {exc}") from None


def car_wheel_surfaces(named: dict[str, SurfaceRef | None], where: str) -> dict[str, SurfaceRef]:
    """A car's wheels named by ``named`` (keys of ``CAR_WHEEL_KEYS``) and their surfaces: a
    single wheel's key wins over its axle's and its side's; an axle and a side that name the
    same wheel must agree (else a ValueError)."""
    out: dict[str, SurfaceRef] = {}
    by: dict[str, str] = {}
    for key in ("front", "rear", "left", "right"):
        ref = named.get(key)
        if ref is None:
            continue
        for w in CAR_WHEEL_KEYS[key]:
            if w in out and out[w] != ref and named.get(w) is None:
                raise ValueError(f"{where}{w} is named twice with two surfaces ({by[w]} and {key}); name it on its own")
            out[w], by[w] = ref, key
    for w in VEHICLE_WHEELS:
        if named.get(w) is not None:
            out[w] = named[w]  # type: ignore[assignment]
    return out


def check_plant_scenario(plant: PlantConfig, scenario: Scenario, where: str = "scenario") -> None:
    """What a scenario names must fit the plant it runs on (ConfigError, one line): a test
    cell's wheels are front and rear; a car has four, and no drum, lift or repeated stops."""
    if plant.kind == "testcell":
        for k in scenario.surfaces:
            if k not in ("front", "rear"):
                raise ConfigError(f"{where}: surfaces.{k}: the test cell has a front and a rear wheel (front, rear); {k} names a car's wheel")
        for i, ch in enumerate(scenario.surface_changes):
            for k, v in ch.named().items():
                if v is not None and k not in ("front", "rear"):
                    raise ConfigError(f"{where}: surface_changes[{i}].{k}: the test cell has a front and a rear wheel (front, rear)")
        for kind, items in (("drive", scenario.drive), ("faults", scenario.faults)):
            for i, d in enumerate(items):
                if d.wheel not in ("front", "rear"):
                    raise ConfigError(f"{where}: {kind}[{i}].wheel: the test cell has a front and a rear wheel (front, rear), got {d.wheel!r}")
        return
    if scenario.lift:
        raise ConfigError(f"{where}: lift: the car's wheels stay on the road (lift is for the test cell)")
    if scenario.pedal.repeat_s is not None:
        raise ConfigError(f"{where}: pedal.repeat_s: repeated stops need the test cell's dynamometer (not on the car)")


@dataclass(frozen=True)
class DrumConfig:
    kind: Literal["drum", "quarter_car"] = field("drum", doc="drum: the paper's test cell (the drum's inertia); quarter_car: no drum, the body's mass on the wheels (M g = their normal loads)")
    inertia_kgm2: float = field(270.0, gt=0, doc="drum-set inertia; 270 kg m^2 at 0.6 m is 750 kg, half a 1500 kg car")
    radius_m: float = field(0.6, gt=0, le=5)
    drag_constant_n: float = field(0.0, ge=0, doc="bearing drag at the drum surface")
    drag_quadratic_n_per_mps2: float = field(0.0, ge=0, doc="windage drag coefficient, N per (m/s)^2")
    spin_up_s: float = field(0.1, ge=0, doc="time the dynamometer holds the initial speed before it lets the drum coast")

    @property
    def equivalent_mass_kg(self) -> float:
        return self.inertia_kgm2 / self.radius_m**2


@dataclass(frozen=True)
class WheelBody:
    """What a wheel of the test cell and of the car have alike: its size, inertia, losses and
    brake; its surface checked by name."""

    radius_m: float = field(0.30, gt=0.05, le=1.0, doc="rolling radius Rw")
    inertia_kgm2: float = field(0.714, gt=0, le=20, doc="wheel inertia Jw (b3 = 1/Jw = 1.4 as the paper's b3_hat)")
    viscous_nms: float = field(0.05, ge=0, doc="viscous friction (bearings, pad drag), N m per rad/s")
    brake_gain_nm_per_bar: float = field(12.0, gt=0, le=200, doc="brake torque per caliper pressure")

    def __post_init__(self) -> None:
        check_surface(getattr(self, "surface"))


@dataclass(frozen=True)
class WheelConfig(WheelBody):
    normal_load_n: float = field(4400.0, gt=0, le=50000, doc="force pressing the wheel on the drum")
    surface: SurfaceRef = field("dry_drum", doc="preset name or {model, params}")


@dataclass(frozen=True)
class HydraulicsConfig:
    reservoir_bar: float = field(0.0, ge=0, le=10)
    master_max_bar: float = field(120.0, gt=0, le=400, doc="master-cylinder pressure with the pedal fully applied")
    apply_coeff: float = field(180.0, gt=0, doc="inlet orifice, bar/s per sqrt(bar) of pressure difference")
    release_coeff: float = field(190.0, gt=0, doc="outlet orifice, bar/s per sqrt(bar)")
    check_valve_coeff: float = field(300.0, ge=0, doc="inlet check valve back to the master cylinder, bar/s per sqrt(bar)")
    laminar_bar: float = field(0.5, gt=0, le=10, doc="pressure difference below which orifice flow turns laminar (linear)")
    model: Literal["valves", "rate"] = field("valves", doc="valves: PWM solenoid valves with orifice flow (the paper's rig); rate: pressure-rate hydraulics, the duty a rate command (with lag_ms 0, the paper's Ga = ga/s)")
    apply_rate_nm_per_ms: float = field(10.0, gt=0, le=1000, doc="rate model: brake-torque rate at full apply duty (per wheel through its brake gain)")
    release_rate_nm_per_ms: float = field(10.0, gt=0, le=1000, doc="rate model: at full release duty")
    lag_ms: float | None = field(None, ge=0, le=100, doc="solenoid first-order lag time constant; 0: none; default from valve_bandwidth_hz")
    valve_bandwidth_hz: float = field(40.0, gt=1, lt=50, doc="solenoid first-order lag bandwidth (the paper: under 50 Hz)")
    pwm_frequency_hz: float = field(200.0, gt=1, le=20000)
    pump_bar: float = field(0.0, ge=0, le=400, doc="pump pressure the inlet valves see while commanded active (traction control); 0: no pump")
    failsafe_cycles: int = field(3, ge=1, le=1000, doc="control periods without a valid command before the valves de-energise")


@dataclass(frozen=True)
class WheelSpeedSensorConfig:
    model: Literal["toothed", "ideal", "noisy"] = field("toothed", doc="toothed: speed from the time between tooth edges; ideal: the true wheel speed at each reading (quantised by the DBC only); noisy: the true speed plus noise_rad_s_rms")
    noise_rad_s_rms: float = field(0.0, ge=0, le=100, doc="noisy model: white noise per reading, rad/s")
    teeth: int = field(48, ge=4, le=1000)
    edges_per_tooth: int = field(2, ge=1, le=2, doc="edges timed per tooth: 2 = both flanks (zero crossings of a passive sensor, both poles of an active one)")
    tooth_error_rms: float = field(0.002, ge=0, le=0.1, doc="relative RMS error of the tooth pitch")
    jitter_us: float = field(2.0, ge=0, le=1000, doc="RMS timing jitter of an edge")


@dataclass(frozen=True)
class AccelSensorConfig:
    noise_g_rms: float = field(0.002, ge=0, le=1, doc="white noise per sample (automotive MEMS: about 1-2 mg at 100 Hz)")
    bias_g: float = field(0.0, ge=-1, le=1)
    resolution_g: float = field(0.001, ge=0, le=0.1)
    bandwidth_hz: float = field(30.0, gt=0, le=1000)
    range_g: float = field(3.0, gt=0, le=3.2767)


@dataclass(frozen=True)
class SensorsConfig:
    wheel_speed: WheelSpeedSensorConfig = field(default_factory=WheelSpeedSensorConfig)
    accel: AccelSensorConfig = field(default_factory=AccelSensorConfig)
    drum_noise_mps_rms: float = field(0.002, ge=0, le=1)
    pressure_noise_bar_rms: float = field(0.05, ge=0, le=10)
    dropout: float = field(0.0, ge=0, le=0.5, doc="probability that a cycle's WHEEL_SPEEDS frame is lost (a sensor or bus dropout)")


@dataclass(frozen=True)
class TimingConfig:
    lockstep_wait_ms: float = field(2000.0, gt=0, le=600000, doc="lock-step: how long to wait for the controller's command of a cycle (wall time)")
    command_latency_ms: float = field(0.0, ge=0, le=100, doc="lock-step: simulated delay from the cycle's sensor frame to the command taking effect")


@dataclass(frozen=True)
class PlantRealtimeConfig(RealtimeConfig):
    """Real-time options of the paced loop (``plant-node run --realtime``); below the
    controller's default priority."""

    priority: int = field(40, ge=1, le=99, doc="SCHED_FIFO priority")


VEHICLE_WHEELS = ("front_left", "front_right", "rear_left", "rear_right")
# scenario keys that name wheels of the car: each wheel, both wheels of an axle, of a side
CAR_WHEEL_KEYS = {
    "front_left": ("front_left",),
    "front_right": ("front_right",),
    "rear_left": ("rear_left",),
    "rear_right": ("rear_right",),
    "front": ("front_left", "front_right"),
    "rear": ("rear_left", "rear_right"),
    "left": ("front_left", "rear_left"),
    "right": ("front_right", "rear_right"),
}
WheelName = Literal["front", "rear", "front_left", "front_right", "rear_left", "rear_right", "left", "right"]


@dataclass(frozen=True)
class VehicleWheelConfig(WheelBody):
    """One of the car's wheels (its normal load comes from the body: static share and pitch)."""

    cornering_stiffness_n_per_rad: float = field(60000.0, gt=0, le=1e6, doc="lateral force per slip angle of this tyre, free rolling")
    surface: SurfaceRef = field("wet_concrete", doc="preset name or {model, params}")


@dataclass(frozen=True)
class VehicleWheelOverride:
    """Per-wheel changes to the axle's wheel (any key of the axle's wheel; unset: the axle's)."""

    radius_m: float | None = field(None, gt=0.05, le=1.0)
    inertia_kgm2: float | None = field(None, gt=0, le=20)
    viscous_nms: float | None = field(None, ge=0)
    brake_gain_nm_per_bar: float | None = field(None, gt=0, le=200)
    cornering_stiffness_n_per_rad: float | None = field(None, gt=0, le=1e6)
    surface: SurfaceRef | None = None

    def __post_init__(self) -> None:
        if self.surface is not None:
            check_surface(self.surface)


@dataclass(frozen=True)
class ProportioningConfig:
    """The rear proportioning valve: rear supply = master pressure up to the knee, then
    knee + slope * (master - knee)."""

    knee_bar: float = field(40.0, ge=0, le=400, doc="master pressure above which the rear pressure rises at the reduced slope")
    slope: float = field(0.4, ge=0, le=1, doc="rear pressure rise per master pressure rise above the knee")

    def rear_bar(self, master_bar: float) -> float:
        return master_bar if master_bar <= self.knee_bar else self.knee_bar + self.slope * (master_bar - self.knee_bar)


@dataclass(frozen=True)
class VehicleConfig:
    """The four-wheel car (kind: vehicle), after the paper's Fig. 8 Buick C-car: body,
    pitch load transfer, yaw, proportioning and four wheels with the test cell's brakes."""

    mass_kg: float = field(1500.0, gt=100, le=10000, doc="vehicle mass (with the wheels)")
    wheelbase_m: float = field(2.8, gt=0.5, le=10)
    cg_height_m: float = field(0.55, ge=0, le=3, doc="centre of gravity above the road (pitch load transfer)")
    front_static_share: float = field(0.6, gt=0.05, lt=0.95, doc="share of the static weight on the front axle")
    track_m: float = field(1.5, gt=0.3, le=3, doc="distance between the left and the right wheels")
    yaw_inertia_kgm2: float = field(2500.0, gt=10, le=1e5)
    yaw_model: bool = field(True, doc="lateral velocity and yaw rate (linear single-track, steering straight); false: straight-line only")
    yaw_min_speed_mps: float = field(3.0, ge=0.5, le=20, doc="below this speed the lateral states are frozen (scaled down with the speed to the stop)")
    rolling_resistance: float = field(0.0, ge=0, le=0.1, doc="rolling-resistance coefficient (force = coefficient * m g while moving)")
    drag_quadratic_n_per_mps2: float = field(0.4, ge=0, le=10, doc="aerodynamic drag, N per (m/s)^2 (0.5 rho Cd A)")
    hold_speed_until_pedal: bool = field(True, doc="the engine holds the initial speed until the pedal is applied")
    proportioning: ProportioningConfig = field(default_factory=ProportioningConfig)
    front: VehicleWheelConfig = field(default_factory=VehicleWheelConfig)
    rear: VehicleWheelConfig = field(
        default_factory=lambda: VehicleWheelConfig(brake_gain_nm_per_bar=8.0, cornering_stiffness_n_per_rad=55000.0)
    )
    front_left: VehicleWheelOverride = field(default_factory=VehicleWheelOverride)
    front_right: VehicleWheelOverride = field(default_factory=VehicleWheelOverride)
    rear_left: VehicleWheelOverride = field(default_factory=VehicleWheelOverride)
    rear_right: VehicleWheelOverride = field(default_factory=VehicleWheelOverride)

    def wheel(self, name: str) -> VehicleWheelConfig:
        """The wheel ``name`` (front_left ...): its axle's wheel with its own overrides."""
        base = self.front if name.startswith("front") else self.rear
        over = getattr(self, name)
        changes = {f: getattr(over, f) for f in ("radius_m", "inertia_kgm2", "viscous_nms", "brake_gain_nm_per_bar",
                                                  "cornering_stiffness_n_per_rad", "surface") if getattr(over, f) is not None}
        return dataclasses.replace(base, **changes) if changes else base

    @property
    def weight_n(self) -> float:
        return self.mass_kg * 9.80665

    @property
    def cg_to_front_m(self) -> float:
        """Distance from the centre of gravity to the front axle (lf)."""
        return (1.0 - self.front_static_share) * self.wheelbase_m

    @property
    def cg_to_rear_m(self) -> float:
        return self.front_static_share * self.wheelbase_m

    def axle_loads_n(self, accel_mps2: float = 0.0) -> tuple[float, float]:
        """(front, rear) axle normal loads at a longitudinal acceleration (negative
        braking): static shares plus the pitch transfer m a h / L (quasi-static)."""
        w, t = self.weight_n, self.mass_kg * accel_mps2 * self.cg_height_m / self.wheelbase_m
        return self.front_static_share * w - t, (1.0 - self.front_static_share) * w + t


@dataclass(frozen=True)
class PlantConfig:
    drum: DrumConfig = field(default_factory=DrumConfig)
    front: WheelConfig = field(default_factory=WheelConfig)
    rear: WheelConfig = field(
        default_factory=lambda: WheelConfig(normal_load_n=2900.0, brake_gain_nm_per_bar=7.0)
    )
    hydraulics: HydraulicsConfig = field(default_factory=HydraulicsConfig)
    sensors: SensorsConfig = field(default_factory=SensorsConfig)
    substep_ms: float = field(0.1, gt=0, le=0.1, doc="fixed integration sub-step (0.1 ms or finer)")
    bus: BusConfig = field(default_factory=BusConfig)
    wire: WireConfig = field(default_factory=WireConfig)
    security: SecurityConfig = field(default_factory=SecurityConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    realtime: PlantRealtimeConfig = field(default_factory=PlantRealtimeConfig)
    dbc: str | None = field(None, doc="DBC path; default: the project's dbc/abs_testcell.dbc (a vehicle: dbc/abs_vehicle.dbc)")
    description: str = field("", doc="what this plant is (a member of the family)")
    kind: Literal["testcell", "vehicle"] = field("testcell", doc="testcell: the drum test cell with a front and a rear wheel (drum:, front:, rear:); vehicle: the four-wheel car on the road (vehicle:)")
    vehicle: VehicleConfig = field(default_factory=VehicleConfig, doc="the car, for kind: vehicle")

    def __post_init__(self) -> None:
        if self.kind == "vehicle" and self.dbc is None:
            object.__setattr__(self, "dbc", VEHICLE_DBC)

    @property
    def mass_kg(self) -> float:
        """The mass the tyre forces decelerate: the drum's equivalent mass, or for a
        quarter car the body's mass on the wheels."""
        if self.drum.kind == "quarter_car":
            return (self.front.normal_load_n + self.rear.normal_load_n) / 9.80665
        return self.drum.equivalent_mass_kg


# ---------------------------------------------------------------- scenarios


@dataclass(frozen=True)
class PedalConfig:
    apply_at_s: float = field(0.3, ge=0, doc="time the operator starts to press the pedal")
    ramp_s: float = field(0.05, ge=0, le=10, doc="time from the first touch to the full pedal")
    pressure_bar: float | None = field(None, gt=0, le=400, doc="full-pedal master pressure; default hydraulics.master_max_bar")
    release_at_s: float | None = field(None, ge=0)
    release_ramp_s: float = field(0.1, ge=0, le=10)
    repeat_s: float | None = field(None, gt=0, doc="repeat the stop every this many seconds (soak runs): after the release the dynamometer brings the drum back to the initial speed over respin_s, and the pedal profile starts again")
    respin_s: float = field(5.0, gt=0, le=60, doc="time the dynamometer takes to bring the drum back up to speed")

    def __post_init__(self) -> None:
        if self.release_at_s is not None and self.release_at_s < self.apply_at_s + self.ramp_s:
            raise ValueError(
                f"release_at_s: {self.release_at_s:g} s comes before the pedal is fully applied "
                f"(apply_at_s + ramp_s = {self.apply_at_s + self.ramp_s:g} s)"
            )
        if self.repeat_s is not None:
            if self.release_at_s is None:
                raise ValueError("repeat_s needs release_at_s (each stop ends with a release)")
            if self.repeat_s < self.release_at_s + self.release_ramp_s + self.respin_s + 1.0:
                raise ValueError("repeat_s must leave room after the release for the re-spin (release_at_s + release_ramp_s + respin_s + 1 s)")


@dataclass(frozen=True)
class SurfaceChange:
    at_s: float | None = field(None, ge=0, doc="time of the change")
    at_m: float | None = field(None, ge=0, doc="or: drum distance of the change")
    front: SurfaceRef | None = None
    rear: SurfaceRef | None = None
    front_left: SurfaceRef | None = field(None, doc="a car's wheels: each, both of a side (left, right), both of an axle (front, rear)")
    front_right: SurfaceRef | None = None
    rear_left: SurfaceRef | None = None
    rear_right: SurfaceRef | None = None
    left: SurfaceRef | None = None
    right: SurfaceRef | None = None

    def __post_init__(self) -> None:
        if (self.at_s is None) == (self.at_m is None):
            raise ValueError("give exactly one of at_s and at_m")
        if all(v is None for v in self.named().values()):
            raise ValueError("name a new surface for front, rear or both")
        for ref in self.named().values():
            if ref is not None:
                resolve_surface(ref)
        car_wheel_surfaces(self.named(), "")  # a wheel named twice with two surfaces

    def named(self) -> dict[str, SurfaceRef | None]:
        return {k: getattr(self, k) for k in CAR_WHEEL_KEYS}


@dataclass(frozen=True)
class Lift:
    """A wheel lifted off the drum (or the road): no normal load between the times."""

    wheel: Literal["front", "rear", "both"] = "both"
    at_s: float = field(0.0, ge=0)
    until_s: float = field(1.0, gt=0)

    def __post_init__(self) -> None:
        if self.until_s <= self.at_s:
            raise ValueError(f"until_s: {self.until_s:g} s is not after at_s ({self.at_s:g} s)")

    def lifts(self, wheel: str, t: float) -> bool:
        return self.wheel in (wheel, "both") and self.at_s <= t < self.until_s


@dataclass(frozen=True)
class DriveTorque:
    wheel: WheelName = field(doc="front, rear; a car: also front_left ... rear_right, left, right (each wheel named gets the torque)")
    torque_nm: float = field(ge=-5000, le=5000)
    at_s: float = field(0.0, ge=0)
    ramp_s: float = field(0.05, ge=0)
    until_s: float | None = field(None, ge=0)


FAULT_KINDS = (
    "wheel_dropout",
    "wheel_stuck",
    "wheel_spike",
    "wheel_quality",
    "accel_stuck",
    "accel_bias_jump",
    "accel_quality",
    "frames_stopped",
    "crc_corrupt",
    "counter_frozen",
    "counter_jump",
    "wrong_dlc",
    "command_loss",
    "bus_error",
)


@dataclass(frozen=True)
class FaultConfig:
    kind: Literal[FAULT_KINDS]  # one of FAULT_KINDS
    at_s: float = field(ge=0)
    duration_s: float | None = field(None, gt=0, doc="default: until the end of the run")
    wheel: WheelName = field("front", doc="front, rear; a car: also front_left ... rear_right, left, right; front and rear are both wheels of the axle")
    message: str = field("WHEEL_SPEEDS", doc="frame the wire faults apply to ('sensors' = all sensor frames)")
    value: float = field(0.0, doc="spike size in rad/s, bias jump in g")
    conditions: tuple[str, ...] = field((), doc="bus_error: the error frame's conditions, canerrsim's names (BusOff, Restarted, TxPassive...)")

    def __post_init__(self) -> None:
        for c in self.conditions:
            check_condition(c)
        if self.kind == "bus_error" and not self.conditions:
            raise ValueError("a bus_error fault needs conditions, e.g. [BusOff]")

    def active(self, t: float) -> bool:
        return t >= self.at_s and (self.duration_s is None or t < self.at_s + self.duration_s)


@dataclass(frozen=True)
class Scenario:
    description: str = ""
    period_ms: float = field(5.0, ge=1, le=100, doc="control period, the cycle of the 5 ms frames")
    duration_s: float = field(8.0, gt=0, le=3600, doc="longest run")
    end: Literal["standstill", "duration"] = "standstill"
    initial_speed_mps: float = field(40 * MPH, ge=0, le=60)
    seed: int = field(1, ge=0)
    pedal: PedalConfig = field(default_factory=PedalConfig)
    surfaces: dict[str, SurfaceRef] = field(default_factory=dict, doc="front/rear surfaces (override the plant config)")
    surface_changes: tuple[SurfaceChange, ...] = ()
    drive: tuple[DriveTorque, ...] = ()
    lift: tuple[Lift, ...] = field((), doc="wheels lifted off the drum (commissioning: the free wheel shows its inertia)")
    faults: tuple[FaultConfig, ...] = ()
    plant_preset: str | None = field(None, doc="a member of the plant family (configs/plants/NAME.yaml, plant-node plants) under this scenario's plant: overrides")
    expect_faults: tuple[str, ...] = field((), doc="controller fault codes (ABS_STATUS.FaultCode) this scenario provokes; a run that latches any other fails")
    plant: dict[str, Any] = field(default_factory=dict, doc="overrides of the plant config")
    controller: dict[str, Any] = field(default_factory=dict, doc="overrides of the controller config")

    def __post_init__(self) -> None:
        for k, v in self.surfaces.items():
            if k not in CAR_WHEEL_KEYS:
                raise ValueError(f"surfaces: unknown wheel {k!r} (front, rear; a car also: front_left, front_right, rear_left, rear_right, left, right)")
            resolve_surface(v)
        car_wheel_surfaces(dict(self.surfaces), "surfaces: ")


def default_plant_path() -> Path:
    return data_dir("configs") / "plant.yaml"


def scenarios_dir() -> Path:
    return data_dir("configs") / "scenarios"


def find_scenario(name_or_path: str) -> Path:
    """A scenario by path, or by name in configs/scenarios/ (with or without .yaml)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    for cand in (scenarios_dir() / name_or_path, scenarios_dir() / f"{name_or_path}.yaml"):
        if cand.exists():
            return cand
    names = ", ".join(sorted(x.stem for x in scenarios_dir().glob("*.yaml")))
    raise ConfigError(f"{name_or_path}: no such scenario file (known: {names})")


def plants_dir() -> Path:
    return data_dir("configs") / "plants"


def plant_preset(name: str) -> dict[str, Any]:
    """A member of the plant family as a config fragment (``configs/plants/NAME.yaml``)."""
    path = plants_dir() / f"{name}.yaml"
    if not path.is_file():
        names = ", ".join(sorted(x.stem for x in plants_dir().glob("*.yaml")))
        raise ConfigError(f"plant_preset: no plant {name!r} in the family (known: {names})")
    raw = cfgmod.read_yaml(path) or {}
    cfgmod.build(PlantConfig, raw, str(path))
    return raw


def plant_layers(base: dict[str, Any], scenario: Scenario) -> dict[str, Any]:
    """The plant a scenario runs: the plant config file, then the scenario's family member
    (``plant_preset``), then its own ``plant:`` overrides."""
    raw = dict(base)
    if scenario.plant_preset:
        raw = deep_merge(raw, plant_preset(scenario.plant_preset))
    return deep_merge(raw, scenario.plant)


def load_plant(path: str | Path | None = None, scenario: Scenario | None = None, scenario_src: str = "") -> PlantConfig:
    """Plant config from ``path`` (default configs/plant.yaml), with a scenario's family
    member and overrides."""
    p = Path(path) if path is not None else default_plant_path()
    raw = cfgmod.read_yaml(p) or {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{p}: (top level): expected a mapping")
    base = cfgmod.build(PlantConfig, raw, str(p))
    if scenario is None or not (scenario.plant or scenario.plant_preset):
        return base
    return cfgmod.build(PlantConfig, plant_layers(raw, scenario), f"{scenario_src or 'scenario'}: plant")


def load_scenario(name_or_path: str | Path) -> tuple[Scenario, Path]:
    path = find_scenario(str(name_or_path))
    return cfgmod.load(Scenario, path), path
