"""The test cell as a simulation object: the drum, the wheels and their brakes (the
physics core), the scenario (pedal, surfaces, drive torques, faults), the valve
commands with the plant's fail-safe, and the truth. No bus, no clock: a caller sets
the command, advances one control period at a time and reads the truth; the sensors
(``sensors.py``) read the cell.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import core
from .config import FaultConfig, PlantConfig, Scenario, resolve_surface
from .tyre import Surface

WHEELS = ("front", "rear")

# the DBC's PLANT_TRUTH.Phase value table (checked against the DBC when the plant loads it)
PHASES = {"SPIN_UP": 0, "COAST": 1, "BRAKING": 2, "STOPPED": 3, "DRIVE": 4}


@dataclass
class ValveCommand:
    """Per wheel: passive flag, apply and release duty as fractions 0..1."""

    passive: tuple[bool, bool] = (True, True)
    apply: tuple[float, float] = (0.0, 0.0)
    release: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_signals(cls, sig: dict[str, float]) -> "ValveCommand":
        return cls(
            passive=(sig["Mode_F"] < 0.5, sig["Mode_R"] < 0.5),
            apply=(sig["ApplyDuty_F"] / 100.0, sig["ApplyDuty_R"] / 100.0),
            release=(sig["ReleaseDuty_F"] / 100.0, sig["ReleaseDuty_R"] / 100.0),
        )


PASSIVE = ValveCommand()


class SurfaceSchedule:
    """Which surface each wheel is on, as a function of time and distance."""

    def __init__(self, plant: PlantConfig, scenario: Scenario) -> None:
        base = [resolve_surface(scenario.surfaces.get(w, getattr(plant, w).surface)) for w in WHEELS]
        self.base = base
        self.changes = []
        for ch in scenario.surface_changes:
            new = [resolve_surface(ch.front) if ch.front is not None else None,
                   resolve_surface(ch.rear) if ch.rear is not None else None]
            self.changes.append((ch.at_s, ch.at_m, new))

    def all(self) -> list[Surface]:
        return list(self.base) + [s for _, _, new in self.changes for s in new if s is not None]

    def at(self, t: float, x: float) -> list[Surface]:
        cur = list(self.base)
        for at_s, at_m, new in self.changes:
            if (at_s is not None and t >= at_s) or (at_m is not None and x >= at_m):
                for i in range(len(cur)):
                    if new[i] is not None:
                        cur[i] = new[i]
        return cur


def _same_wheel(key: str, wheel: str) -> bool:
    return key == wheel


def drive_torque(scenario: Scenario, wheel: str, t: float, names: Callable[[str, str], bool] = _same_wheel) -> float:
    """Drive torque (N m) of ``wheel``: every drive entry whose wheel key ``names`` it."""
    total = 0.0
    for d in scenario.drive:
        if not names(d.wheel, wheel) or t < d.at_s or (d.until_s is not None and t >= d.until_s):
            continue
        ramp = 1.0 if d.ramp_s <= 0 else min(1.0, (t - d.at_s) / d.ramp_s)
        total += d.torque_nm * ramp
    return total


class TestCell:
    """The emulated test cell; advance with ``step`` (one control period)."""

    __test__ = False  # not a pytest class
    # what the car (``VehicleCell``) sets apart: its physics core (whose state and
    # parameter indices the shared code uses), its surface schedule, its passive command
    K = core
    surface_schedule: type = SurfaceSchedule
    passive_command = PASSIVE

    def __init__(self, plant: PlantConfig, scenario: Scenario) -> None:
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
        self.surfaces = self.surface_schedule(plant, scenario)
        for surf in self.surfaces.all():
            _ = surf.peak  # computed (and cached) now, not in a real-time loop
        self.k = 0
        self.S = np.zeros(self.K.NS)
        self.Q = np.zeros(self.K.NQ)
        self.C = np.zeros(self.K.NC)
        self.command = self.passive_command
        self.missed_cycles = 0
        self.lost_commands = 0
        self.failsafe = False
        self.got_command = False
        self._setup()
        self.stopped_at: float | None = None
        self._faults_k = -1
        self._gbuf: list[float] = []
        self._gi = 0
        self._faults_now: list[FaultConfig] = []

    # -- set-up --------------------------------------------------------
    def _setup(self) -> None:
        p, sc, Q, S = self.plant, self.scenario, self.Q, self.S
        Q[core.Q_M] = p.mass_kg
        Q[core.Q_DRAG0] = p.drum.drag_constant_n
        Q[core.Q_DRAG2] = p.drum.drag_quadratic_n_per_mps2
        Q[core.Q_HOLD_UNTIL] = p.drum.spin_up_s
        self._setup_hydraulics()
        self._setup_wheels([getattr(p, name) for name in WHEELS])
        for i, name in enumerate(WHEELS):
            Q[core.QW + i * core.QW_N + core.QW_N_LOAD] = getattr(p, name).normal_load_n
        S[core.V] = sc.initial_speed_mps
        self._apply_surfaces()
        if sc.lift:
            self._apply_lift()
        self._apply_command_to_core()

    def _setup_hydraulics(self) -> None:
        """The parameters of the pedal, the valves, the calipers and the accelerometer."""
        p, sc, Q = self.plant, self.scenario, self.Q
        hy = p.hydraulics
        Q[core.Q_PRES] = hy.reservoir_bar
        Q[core.Q_PED_T0] = sc.pedal.apply_at_s
        Q[core.Q_PED_RAMP] = sc.pedal.ramp_s
        Q[core.Q_PED_P] = sc.pedal.pressure_bar or hy.master_max_bar
        Q[core.Q_PED_T1] = sc.pedal.release_at_s if sc.pedal.release_at_s is not None else math.inf
        Q[core.Q_PED_RRAMP] = sc.pedal.release_ramp_s
        Q[core.Q_PWM_T] = 1.0 / hy.pwm_frequency_hz
        tau = hy.lag_ms / 1000.0 if hy.lag_ms is not None else 1.0 / (2.0 * math.pi * hy.valve_bandwidth_hz)
        Q[core.Q_VALVE_ALPHA] = 1.0 - math.exp(-self.h / tau) if tau > 0 else 1.0
        Q[core.Q_ACT_MODEL] = 1.0 if hy.model == "rate" else 0.0
        tau_acc = 1.0 / (2.0 * math.pi * p.sensors.accel.bandwidth_hz)
        Q[core.Q_ACC_ALPHA] = 1.0 - math.exp(-self.h / tau_acc)
        Q[core.Q_LAMINAR] = hy.laminar_bar
        Q[core.Q_K_APPLY] = hy.apply_coeff
        Q[core.Q_K_RELEASE] = hy.release_coeff
        Q[core.Q_K_CHECK] = hy.check_valve_coeff
        Q[core.Q_PUMP] = hy.pump_bar

    def _setup_wheels(self, wheels: list) -> None:
        """Per wheel (configs in the core's order): its radius, inertia, friction, brake
        and actuator rates, its toothed sensor wheel (the teeth's pitch errors drawn from
        the run's generator) and its initial state, rolling at the initial speed."""
        p, sc, Q, S, K = self.plant, self.scenario, self.Q, self.S, self.K
        hy = p.hydraulics
        teeth = p.sensors.wheel_speed.teeth * p.sensors.wheel_speed.edges_per_tooth  # edges per turn
        self.pitch = np.zeros((len(wheels), teeth))
        for i, w in enumerate(wheels):
            base = K.QW + i * K.QW_N
            Q[base + K.QW_R] = w.radius_m
            Q[base + K.QW_J] = w.inertia_kgm2
            Q[base + K.QW_C] = w.viscous_nms
            Q[base + K.QW_KB] = w.brake_gain_nm_per_bar
            Q[base + K.QW_RATE_APPLY] = hy.apply_rate_nm_per_ms * 1000.0 / w.brake_gain_nm_per_bar
            Q[base + K.QW_RATE_RELEASE] = hy.release_rate_nm_per_ms * 1000.0 / w.brake_gain_nm_per_bar
            err = self.rng.normal(0.0, p.sensors.wheel_speed.tooth_error_rms, teeth)
            err -= err.mean()  # the teeth still make one full turn
            self.pitch[i] = (2.0 * math.pi / teeth) * (1.0 + err)
            S[K.W + i] = sc.initial_speed_mps / w.radius_m
            S[K.NEXT_EDGE + i] = self.pitch[i, 0]
            S[K.TOOTH + i] = 1.0
            S[K.SI + i] = 1.0
        self.edges_per_rev = teeth

    def _apply_surfaces(self) -> None:
        K = self.K
        surf = self.surfaces.at(self.S[K.T], self.S[K.X])
        self.current_surfaces = surf
        for i, s in enumerate(surf):
            base = K.QW + i * K.QW_N
            self.Q[base + K.QW_MODEL] = s.model_id
            self.Q[base + K.QW_P1 : base + K.QW_P1 + 4] = s.p

    def _apply_lift(self) -> None:
        """A lifted wheel carries no load (and so no tyre force) until it is lowered."""
        t = self.cycle_time
        for i, name in enumerate(WHEELS):
            lifted = any(lf.lifts(name, t) for lf in self.scenario.lift)
            self.Q[core.QW + i * core.QW_N + core.QW_N_LOAD] = 0.0 if lifted else getattr(self.plant, name).normal_load_n

    def _apply_command_to_core(self) -> None:
        cmd = self.passive_command if self.failsafe else self.command
        for i in range(len(cmd.passive)):
            self.C[3 * i + core.C_PASSIVE] = 1.0 if cmd.passive[i] else 0.0
            self.C[3 * i + core.C_APPLY] = min(1.0, max(0.0, cmd.apply[i]))
            self.C[3 * i + core.C_RELEASE] = min(1.0, max(0.0, cmd.release[i]))

    def gauss(self) -> float:
        """A standard normal sample from a block drawn from the run's seeded generator."""
        if self._gi >= len(self._gbuf):
            self._gbuf = self.rng.standard_normal(4096).tolist()
            self._gi = 0
        self._gi += 1
        return self._gbuf[self._gi - 1]

    # -- time ------------------------------------------------------------
    @property
    def t(self) -> float:
        return float(self.S[core.T])

    @property
    def cycle_time(self) -> float:
        """Simulation time of the current cycle, exact (k * period)."""
        return self.k * self.period

    def faults(self, kind: str | None = None) -> list[FaultConfig]:
        """Faults active in the current cycle (of one ``kind``, or all)."""
        if not self.scenario.faults:
            return []
        if self._faults_k != self.k:
            t = self.cycle_time
            self._faults_now = [f for f in self.scenario.faults if f.active(t)]
            self._faults_k = self.k
        if kind is None:
            return self._faults_now
        return [f for f in self._faults_now if f.kind == kind]

    def set_command(self, cmd: ValveCommand) -> None:
        """A valid valve command arrived for the current cycle."""
        if self.faults("command_loss"):
            return
        if cmd == self.command and not self.failsafe:
            self.got_command = True
            self.missed_cycles = 0
            return
        self.command = cmd
        self.got_command = True
        if self.failsafe:
            self.failsafe = False
        self.missed_cycles = 0
        self._apply_command_to_core()

    def end_cycle(self) -> None:
        """Bookkeeping at the end of a control period: the command-loss fail-safe."""
        if not self.got_command:
            self.missed_cycles += 1
            self.lost_commands += 1
            if self.missed_cycles >= self.plant.hydraulics.failsafe_cycles and not self.failsafe:
                self.failsafe = True
                self._apply_command_to_core()
        self.got_command = False

    def advance(self, seconds: float) -> None:
        """Integrate whole sub-steps covering ``seconds`` (rounded to the sub-step grid)."""
        n = int(round(seconds / self.h))
        if n <= 0:
            return
        respin = getattr(self, "_respin_n", 0.0)
        for i, w in enumerate(WHEELS):
            base = core.QW + i * core.QW_N
            extra = 0.0
            if respin:  # the drive force shared by the wheels by their normal loads
                share = self.Q[base + core.QW_N_LOAD] / (self.Q[core.QW + core.QW_N_LOAD] + self.Q[core.QW + core.QW_N + core.QW_N_LOAD])
                extra = min(1500.0, respin * share * self.Q[base + core.QW_R])
            self.Q[base + core.QW_DRIVE] = drive_torque(self.scenario, w, self.t) + extra
        core.advance(self.S, self.Q, self.C, self.pitch, n, self.h)
        if self.stopped_at is None and self.S[core.V] <= 0.0 and self.t > self.plant.drum.spin_up_s:
            self.stopped_at = self.t

    def _repeat(self) -> None:
        """Repeated stops (pedal.repeat_s): shift the pedal profile to the current stop;
        after the release the wheels drive the drum back up to the initial speed (so the
        accelerometer and the wheel speeds see a real re-acceleration), then the
        dynamometer holds it there until the next stop."""
        ped = self.scenario.pedal
        rep = ped.repeat_s
        t = self.cycle_time
        j = math.floor(t / rep + 1e-9)
        base = j * rep
        tl = t - base
        Q, S = self.Q, self.S
        Q[core.Q_PED_T0] = base + ped.apply_at_s
        Q[core.Q_PED_T1] = base + ped.release_at_s
        v0 = self.scenario.initial_speed_mps
        start = rep - 1.0 - ped.respin_s
        self._respin_n = 0.0
        if tl >= start:
            v = float(S[core.V])
            if Q[core.Q_HOLD_UNTIL] == math.inf or v >= v0 - 0.02:
                if Q[core.Q_HOLD_UNTIL] != math.inf:
                    S[core.V] = v0
                Q[core.Q_HOLD_UNTIL] = math.inf  # up to speed: the dynamometer holds it
            else:
                v_set = v0 * min(1.0, (tl - start) / ped.respin_s)
                a = v0 / ped.respin_s + (v_set - v) / 0.5
                drag = self.plant.drum.drag_constant_n + self.plant.drum.drag_quadratic_n_per_mps2 * v * v
                self._respin_n = max(0.0, Q[core.Q_M] * a + drag)
        else:
            Q[core.Q_HOLD_UNTIL] = base + self.plant.drum.spin_up_s
        if j > 0 and tl < self.period / 2:
            self.stopped_at = None  # a new stop begins

    def step(self) -> None:
        """Advance one whole control period and close the cycle (the car's too: its
        scenarios have no repeated stops and no lift)."""
        if self.scenario.pedal.repeat_s:
            self._repeat()
        self.end_cycle()
        done = self.t - self.cycle_time
        self.advance(self.period - done)
        self.k += 1
        # keep the sub-step grid exact despite float accumulation
        self.S[self.K.T] = self.k * self.period
        if self.surfaces.changes:
            self._apply_surfaces()
        if self.scenario.lift:
            self._apply_lift()

    def advance_to(self, t_target: float) -> None:
        """Advance within the current period up to ``t_target`` (real-time command arrival)."""
        t_target = min(t_target, self.cycle_time + self.period)
        self.advance(t_target - self.t)

    def pedal_applied(self) -> bool:
        ped = self.scenario.pedal
        t = self.cycle_time
        if ped.repeat_s:
            t = t - math.floor(t / ped.repeat_s + 1e-9) * ped.repeat_s
        if t < ped.apply_at_s:
            return False
        return ped.release_at_s is None or t < ped.release_at_s

    # -- truth -----------------------------------------------------------
    def phase(self) -> int:
        t = self.cycle_time
        if t < self.plant.drum.spin_up_s:
            return PHASES["SPIN_UP"]
        if self.S[core.V] <= 0.0:
            return PHASES["STOPPED"]
        if self.pedal_applied():
            return PHASES["BRAKING"]
        if any(drive_torque(self.scenario, w, t) != 0.0 for w in WHEELS):
            return PHASES["DRIVE"]
        return PHASES["COAST"]

    def true_slip(self, i: int) -> float:
        """Slip in the paper's sign convention (negative while braking)."""
        v = float(self.S[core.V])
        wr = float(self.S[core.W + i]) * self.Q[core.QW + i * core.QW_N + core.QW_R]
        den = max(v, wr)
        return 0.0 if den <= 1e-9 else (wr - v) / den

    def truth(self) -> dict[str, float]:
        return {
            "Phase": self.phase(),
            "VehSpeedTrue": float(self.S[core.V]),
            "SlipTrue_F": self.true_slip(0),
            "SlipTrue_R": self.true_slip(1),
            "ValveFailsafe_F": 1 if self.failsafe else 0,
            "ValveFailsafe_R": 1 if self.failsafe else 0,
            "LostCommands": min(63, self.lost_commands),
        }

    def state(self) -> dict[str, float]:
        return {"SimTime": self.cycle_time, "Distance": float(self.S[self.K.X])}

    def finished(self) -> bool:
        sc = self.scenario
        if self.cycle_time >= sc.duration_s - 1e-9:
            return True
        if sc.end == "standstill" and self.stopped_at is not None:
            return True
        return False
