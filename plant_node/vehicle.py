"""The four-wheel car (kind: vehicle) as a simulation object, beside the test cell
(``cell.py``): the body, the four wheels and their brakes (``vehicle_core``), the
scenario (pedal, surfaces per wheel, drive torques, faults), the valve commands with
the plant's fail-safe, and the truth. The same interface as ``TestCell`` (which it
extends for the command fail-safe, the faults and the clock), so the node, the frames
and the loops drive either; no bus, no clock.

Wheels in order front_left, front_right, rear_left, rear_right (index 0..3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import vehicle_core as vc
from .cell import PHASES, TestCell
from .config import (
    CAR_WHEEL_KEYS,
    VEHICLE_WHEELS,
    FaultConfig,
    PlantConfig,
    Scenario,
    car_wheel_surfaces,
    check_plant_scenario,
    resolve_surface,
)
from .tyre import Surface
from .vehicle_contract import SUFFIX

WHEELS4 = VEHICLE_WHEELS
G = 9.80665


def names_wheel(key: str, wheel: str) -> bool:
    """Whether a scenario's wheel key (front_left ..., front, rear, left, right) names ``wheel``."""
    return wheel in CAR_WHEEL_KEYS.get(key, ())


@dataclass
class VehicleValveCommand:
    """Per wheel (FL, FR, RL, RR): passive flag, apply and release duty as fractions 0..1."""

    passive: tuple[bool, bool, bool, bool] = (True, True, True, True)
    apply: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    release: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @classmethod
    def from_signals(cls, sig: dict[str, float]) -> VehicleValveCommand:
        """A VALVE_CMD of abs_vehicle.dbc: Mode_* (0 PASSIVE, 1 ACTIVE) and the signed
        Duty_* in % (+ inlet/apply, - outlet/release, 0 hold)."""
        duty = [sig[f"Duty_{s}"] / 100.0 for s in SUFFIX]
        return cls(
            passive=tuple(sig[f"Mode_{s}"] < 0.5 for s in SUFFIX),  # type: ignore[arg-type]
            apply=tuple(d if d > 0.0 else 0.0 for d in duty),  # type: ignore[arg-type]
            release=tuple(-d if d < 0.0 else 0.0 for d in duty),  # type: ignore[arg-type]
        )


PASSIVE4 = VehicleValveCommand()


def command(sig: dict[str, float]) -> VehicleValveCommand:
    """A received VALVE_CMD's signals (abs_vehicle.dbc) as the valves' command."""
    return VehicleValveCommand.from_signals(sig)


class VehicleSurfaceSchedule:
    """Which surface each of the four wheels is on, as a function of time and distance."""

    def __init__(self, plant: PlantConfig, scenario: Scenario) -> None:
        given = car_wheel_surfaces(dict(scenario.surfaces), "surfaces: ")
        self.base = [resolve_surface(given.get(w, plant.vehicle.wheel(w).surface)) for w in WHEELS4]
        self.changes: list[tuple[float | None, float | None, list[Surface | None]]] = []
        for ch in scenario.surface_changes:
            named = car_wheel_surfaces(ch.named(), "surface_changes: ")
            self.changes.append((ch.at_s, ch.at_m, [resolve_surface(named[w]) if w in named else None for w in WHEELS4]))

    def all(self) -> list[Surface]:
        return list(self.base) + [s for _, _, new in self.changes for s in new if s is not None]

    def at(self, t: float, x: float) -> list[Surface]:
        cur = list(self.base)
        for at_s, at_m, new in self.changes:
            if (at_s is not None and t >= at_s) or (at_m is not None and x >= at_m):
                for i in range(4):
                    if new[i] is not None:
                        cur[i] = new[i]  # type: ignore[assignment]
        return cur


def drive_torque(scenario: Scenario, wheel: str, t: float) -> float:
    """Drive torque (N m) of one of the car's wheels: every drive entry naming it."""
    total = 0.0
    for d in scenario.drive:
        if not names_wheel(d.wheel, wheel) or t < d.at_s or (d.until_s is not None and t >= d.until_s):
            continue
        ramp = 1.0 if d.ramp_s <= 0 else min(1.0, (t - d.at_s) / d.ramp_s)
        total += d.torque_nm * ramp
    return total


class VehicleCell(TestCell):
    """The emulated car; advance with ``step`` (one control period).

    Truth for a harness: ``speed`` (m/s), ``distance`` (m), ``yaw_rate`` (rad/s, + left),
    ``yaw_angle`` (rad), ``lateral_velocity`` (m/s), ``lateral_offset`` (m),
    ``accel`` (m/s^2), ``wheel(i)`` (a dict per wheel), ``true_slip(i)``,
    ``axle_loads()``; ``S``/``Q`` are ``vehicle_core``'s arrays."""

    __test__ = False

    def __init__(self, plant: PlantConfig, scenario: Scenario) -> None:
        check_plant_scenario(plant, scenario)
        self.plant = plant
        self.scenario = scenario
        self.period = scenario.period_ms / 1000.0
        self.h = plant.substep_ms / 1000.0
        self.n_sub = int(round(self.period / self.h))
        if abs(self.n_sub * self.h - self.period) > 1e-9:
            raise ValueError(
                f"period_ms {scenario.period_ms} is not a whole number of sub-steps of {plant.substep_ms} ms"
            )
        self.rng = np.random.Generator(np.random.PCG64(scenario.seed))
        self.surfaces = VehicleSurfaceSchedule(plant, scenario)
        for surf in self.surfaces.all():
            _ = surf.peak
        self.k = 0
        self.S = np.zeros(vc.NS)
        self.Q = np.zeros(vc.NQ)
        self.C = np.zeros(vc.NC)
        self.command = PASSIVE4
        self.missed_cycles = 0
        self.lost_commands = 0
        self.failsafe = False
        self.got_command = False
        self.wheel_cfg = [plant.vehicle.wheel(w) for w in WHEELS4]
        self._setup()
        self.stopped_at: float | None = None
        self._faults_k = -1
        self._gbuf: list[float] = []
        self._gi = 0
        self._faults_now: list[FaultConfig] = []

    # -- set-up --------------------------------------------------------
    def _setup(self) -> None:
        p, sc, Q, S = self.plant, self.scenario, self.Q, self.S
        hy, car = p.hydraulics, p.vehicle
        Q[vc.Q_M] = car.mass_kg
        Q[vc.Q_DRAG0] = car.rolling_resistance * car.weight_n
        Q[vc.Q_DRAG2] = car.drag_quadratic_n_per_mps2
        Q[vc.Q_HOLD_UNTIL] = sc.pedal.apply_at_s if car.hold_speed_until_pedal else 0.0
        Q[vc.Q_PRES] = hy.reservoir_bar
        from . import core

        Q[core.Q_PED_T0] = sc.pedal.apply_at_s
        Q[core.Q_PED_RAMP] = sc.pedal.ramp_s
        Q[core.Q_PED_P] = sc.pedal.pressure_bar or hy.master_max_bar
        Q[core.Q_PED_T1] = sc.pedal.release_at_s if sc.pedal.release_at_s is not None else math.inf
        Q[core.Q_PED_RRAMP] = sc.pedal.release_ramp_s
        Q[vc.Q_PWM_T] = 1.0 / hy.pwm_frequency_hz
        tau = hy.lag_ms / 1000.0 if hy.lag_ms is not None else 1.0 / (2.0 * math.pi * hy.valve_bandwidth_hz)
        Q[vc.Q_VALVE_ALPHA] = 1.0 - math.exp(-self.h / tau) if tau > 0 else 1.0
        Q[vc.Q_ACT_MODEL] = 1.0 if hy.model == "rate" else 0.0
        tau_acc = 1.0 / (2.0 * math.pi * p.sensors.accel.bandwidth_hz)
        Q[vc.Q_ACC_ALPHA] = 1.0 - math.exp(-self.h / tau_acc)
        Q[vc.Q_LAMINAR] = hy.laminar_bar
        Q[vc.Q_K_APPLY] = hy.apply_coeff
        Q[vc.Q_K_RELEASE] = hy.release_coeff
        Q[vc.Q_K_CHECK] = hy.check_valve_coeff
        Q[vc.Q_PUMP] = hy.pump_bar
        front, rear = car.axle_loads_n(0.0)
        Q[vc.Q_LF] = car.cg_to_front_m
        Q[vc.Q_LR] = car.cg_to_rear_m
        Q[vc.Q_H] = car.cg_height_m
        Q[vc.Q_TRACK] = car.track_m
        Q[vc.Q_IZ] = car.yaw_inertia_kgm2
        Q[vc.Q_FZ0_F] = front / 2.0
        Q[vc.Q_FZ0_R] = rear / 2.0
        Q[vc.Q_KNEE] = car.proportioning.knee_bar
        Q[vc.Q_SLOPE] = car.proportioning.slope
        Q[vc.Q_YAW] = 1.0 if car.yaw_model else 0.0
        Q[vc.Q_VMIN] = car.yaw_min_speed_mps
        teeth = p.sensors.wheel_speed.teeth * p.sensors.wheel_speed.edges_per_tooth
        self.pitch = np.zeros((4, teeth))
        for i, w in enumerate(self.wheel_cfg):
            base = vc.QW + i * vc.QW_N
            Q[base + vc.QW_R] = w.radius_m
            Q[base + vc.QW_J] = w.inertia_kgm2
            Q[base + vc.QW_C] = w.viscous_nms
            Q[base + vc.QW_KB] = w.brake_gain_nm_per_bar
            Q[base + vc.QW_RATE_APPLY] = hy.apply_rate_nm_per_ms * 1000.0 / w.brake_gain_nm_per_bar
            Q[base + vc.QW_RATE_RELEASE] = hy.release_rate_nm_per_ms * 1000.0 / w.brake_gain_nm_per_bar
            Q[base + vc.QW_CORNER] = w.cornering_stiffness_n_per_rad
            err = self.rng.normal(0.0, p.sensors.wheel_speed.tooth_error_rms, teeth)
            err -= err.mean()
            self.pitch[i] = (2.0 * math.pi / teeth) * (1.0 + err)
            S[vc.W + i] = sc.initial_speed_mps / w.radius_m
            S[vc.NEXT_EDGE + i] = self.pitch[i, 0]
            S[vc.TOOTH + i] = 1.0
            S[vc.SI + i] = 1.0
            S[vc.FZ + i] = Q[vc.Q_FZ0_F] if i < 2 else Q[vc.Q_FZ0_R]
        self.edges_per_rev = teeth
        S[vc.V] = sc.initial_speed_mps
        self._apply_surfaces()
        self._apply_command_to_core()

    def _apply_surfaces(self) -> None:
        surf = self.surfaces.at(self.S[vc.T], self.S[vc.X])
        self.current_surfaces = surf
        for i, s in enumerate(surf):
            base = vc.QW + i * vc.QW_N
            self.Q[base + vc.QW_MODEL] = s.model_id
            self.Q[base + vc.QW_P1 : base + vc.QW_P1 + 4] = s.p
            self.Q[base + vc.QW_S_PEAK], self.Q[base + vc.QW_MU_PEAK] = s.peak

    def _apply_command_to_core(self) -> None:
        cmd = PASSIVE4 if self.failsafe else self.command
        for i in range(4):
            self.C[3 * i + vc.C_PASSIVE] = 1.0 if cmd.passive[i] else 0.0
            self.C[3 * i + vc.C_APPLY] = min(1.0, max(0.0, cmd.apply[i]))
            self.C[3 * i + vc.C_RELEASE] = min(1.0, max(0.0, cmd.release[i]))

    # -- time ------------------------------------------------------------
    def advance(self, seconds: float) -> None:
        """Integrate whole sub-steps covering ``seconds`` (rounded to the sub-step grid)."""
        n = int(round(seconds / self.h))
        if n <= 0:
            return
        if self.scenario.drive:
            for i, w in enumerate(WHEELS4):
                self.Q[vc.QW + i * vc.QW_N + vc.QW_DRIVE] = drive_torque(self.scenario, w, self.t)
        vc.advance(self.S, self.Q, self.C, self.pitch, n, self.h)
        if self.stopped_at is None and self.S[vc.V] <= 0.0 and self.t > 0.0:
            self.stopped_at = self.t

    def step(self) -> None:
        """Advance one whole control period and close the cycle."""
        self.end_cycle()
        done = self.t - self.cycle_time
        self.advance(self.period - done)
        self.k += 1
        self.S[vc.T] = self.k * self.period
        if self.surfaces.changes:
            self._apply_surfaces()

    # -- truth -----------------------------------------------------------
    @property
    def speed(self) -> float:
        """Longitudinal speed of the body, m/s."""
        return float(self.S[vc.V])

    @property
    def distance(self) -> float:
        """Distance travelled since the start, m."""
        return float(self.S[vc.X])

    @property
    def yaw_rate(self) -> float:
        """Yaw rate, rad/s, positive to the left."""
        return float(self.S[vc.R])

    @property
    def yaw_angle(self) -> float:
        """Heading change since the start, rad, positive to the left."""
        return float(self.S[vc.PSI])

    @property
    def lateral_velocity(self) -> float:
        """Lateral velocity of the body, m/s, positive to the left."""
        return float(self.S[vc.VY])

    @property
    def lateral_offset(self) -> float:
        """Lateral displacement from the initial line, m, positive to the left."""
        return float(self.S[vc.YPOS])

    @property
    def accel(self) -> float:
        """Longitudinal acceleration (specific force) of the last sub-step, m/s^2 (braking negative)."""
        return float(self.S[vc.ACC])

    def axle_loads(self) -> tuple[float, float]:
        """(front, rear) axle normal loads now, N."""
        return float(self.S[vc.FZ] + self.S[vc.FZ + 1]), float(self.S[vc.FZ + 2] + self.S[vc.FZ + 3])

    def wheel(self, i: int) -> dict[str, float]:
        """Truth of wheel ``i`` (0 FL, 1 FR, 2 RL, 3 RR)."""
        S = self.S
        return {
            "omega_rad_s": float(S[vc.W + i]),
            "slip": self.true_slip(i),
            "mu": float(S[vc.MU + i]),
            "normal_load_n": float(S[vc.FZ + i]),
            "force_x_n": float(S[vc.FX + i]),
            "pressure_bar": float(S[vc.P + i]),
            "brake_torque_nm": float(S[vc.TB + i]),
            "locked": float(S[vc.LOCKED + i]),
        }

    def phase(self) -> int:
        if self.S[vc.V] <= 0.0:
            return PHASES["STOPPED"]
        if self.pedal_applied():
            return PHASES["BRAKING"]
        if any(drive_torque(self.scenario, w, self.cycle_time) != 0.0 for w in WHEELS4):
            return PHASES["DRIVE"]
        return PHASES["COAST"]

    def wheel_ground_speed(self, i: int) -> float:
        """Longitudinal speed over the road of wheel ``i``'s centre, m/s (u - y r)."""
        u = float(self.S[vc.V])
        car = self.plant.vehicle
        if not car.yaw_model or u <= car.yaw_min_speed_mps:
            return u  # as the core: no yaw term while the lateral model is frozen
        y = (1.0 if i % 2 == 0 else -1.0) * 0.5 * car.track_m
        return max(0.0, u - y * float(self.S[vc.R]))

    def true_slip(self, i: int) -> float:
        """Slip in the paper's sign convention (negative while braking), on the wheel's own ground speed."""
        v = self.wheel_ground_speed(i)
        wr = float(self.S[vc.W + i]) * float(self.Q[vc.QW + i * vc.QW_N + vc.QW_R])
        den = max(v, wr)
        return 0.0 if den <= 1e-9 else (wr - v) / den

    def truth(self) -> dict[str, float]:
        fs = 1 if self.failsafe else 0
        out: dict[str, float] = {"Phase": self.phase(), "VehSpeedTrue": float(self.S[vc.V])}
        for s in SUFFIX:
            out[f"ValveFailsafe_{s}"] = fs
        out["LostCommands"] = min(63, self.lost_commands)
        out["YawRateTrue"] = max(-327.68, min(327.67, math.degrees(float(self.S[vc.R]))))
        return out

    def slips(self) -> dict[str, float]:
        """PLANT_SLIP's signals."""
        return {f"SlipTrue_{s}": max(-1.024, min(1.0235, self.true_slip(i))) for i, s in enumerate(SUFFIX)}

    def state(self) -> dict[str, float]:
        return {"SimTime": self.cycle_time, "Distance": float(self.S[vc.X])}

    def kinetic_energy(self) -> float:
        return vc.kinetic_energy(self.S, self.Q)
