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

from . import vehicle_core as vc
from .cell import PHASES, SurfaceSchedule, TestCell
from .cell import drive_torque as cell_drive_torque
from .config import (
    CAR_WHEEL_KEYS,
    VEHICLE_WHEELS,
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


class VehicleSurfaceSchedule(SurfaceSchedule):
    """Which surface each of the four wheels is on, as a function of time and distance."""

    def __init__(self, plant: PlantConfig, scenario: Scenario) -> None:
        given = car_wheel_surfaces(dict(scenario.surfaces), "surfaces: ")
        self.base = [resolve_surface(given.get(w, plant.vehicle.wheel(w).surface)) for w in WHEELS4]
        self.changes: list[tuple[float | None, float | None, list[Surface | None]]] = []
        for ch in scenario.surface_changes:
            named = car_wheel_surfaces(ch.named(), "surface_changes: ")
            self.changes.append((ch.at_s, ch.at_m, [resolve_surface(named[w]) if w in named else None for w in WHEELS4]))


def drive_torque(scenario: Scenario, wheel: str, t: float) -> float:
    """Drive torque (N m) of one of the car's wheels: every drive entry naming it."""
    return cell_drive_torque(scenario, wheel, t, names_wheel)


class VehicleCell(TestCell):
    """The emulated car; advance with ``step`` (one control period).

    Truth for a harness: ``speed`` (m/s), ``distance`` (m), ``yaw_rate`` (rad/s, + left),
    ``yaw_angle`` (rad), ``lateral_velocity`` (m/s), ``lateral_offset`` (m),
    ``accel`` (m/s^2), ``wheel(i)`` (a dict per wheel), ``true_slip(i)``,
    ``axle_loads()``; ``S``/``Q`` are ``vehicle_core``'s arrays."""

    __test__ = False
    K = vc
    surface_schedule = VehicleSurfaceSchedule
    passive_command = PASSIVE4

    def __init__(self, plant: PlantConfig, scenario: Scenario) -> None:
        check_plant_scenario(plant, scenario)
        self.wheel_cfg = [plant.vehicle.wheel(w) for w in WHEELS4]
        super().__init__(plant, scenario)

    # -- set-up --------------------------------------------------------
    def _setup(self) -> None:
        p, sc, Q, S = self.plant, self.scenario, self.Q, self.S
        car = p.vehicle
        Q[vc.Q_M] = car.mass_kg
        Q[vc.Q_DRAG0] = car.rolling_resistance * car.weight_n
        Q[vc.Q_DRAG2] = car.drag_quadratic_n_per_mps2
        Q[vc.Q_HOLD_UNTIL] = sc.pedal.apply_at_s if car.hold_speed_until_pedal else 0.0
        self._setup_hydraulics()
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
        self._setup_wheels(self.wheel_cfg)
        for i, w in enumerate(self.wheel_cfg):
            Q[vc.QW + i * vc.QW_N + vc.QW_CORNER] = w.cornering_stiffness_n_per_rad
            S[vc.FZ + i] = Q[vc.Q_FZ0_F] if i < 2 else Q[vc.Q_FZ0_R]
        S[vc.V] = sc.initial_speed_mps
        self._apply_surfaces()
        self._apply_command_to_core()

    def _apply_surfaces(self) -> None:
        super()._apply_surfaces()
        for i, s in enumerate(self.current_surfaces):
            base = vc.QW + i * vc.QW_N
            self.Q[base + vc.QW_S_PEAK], self.Q[base + vc.QW_MU_PEAK] = s.peak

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

    def kinetic_energy(self) -> float:
        return vc.kinetic_energy(self.S, self.Q)
