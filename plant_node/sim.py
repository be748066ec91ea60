"""The test cell as a simulation object, and the batch API.

``TestCell`` wraps the physics core with the scenario (pedal, surfaces,
drive torques, faults), the valve command handling with its fail-safe, and
the sensors. It has no bus and no clock: a caller sets the command, advances
one control period at a time and reads the sensor and truth signals, which
are ``{signal: value}`` dicts named as in the DBC.

``simulate`` runs a whole stop with an optional in-process controller, with
no bus at all, for fast batch runs; ``ideal_stop`` is the oracle of the
reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from . import core
from .config import FaultConfig, PlantConfig, Scenario, resolve_surface
from .tyre import Surface

G = 9.80665
WHEELS = ("front", "rear")
SUFFIX = ("_F", "_R")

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
                for i in range(2):
                    if new[i] is not None:
                        cur[i] = new[i]
        return cur


def drive_torque(scenario: Scenario, wheel: str, t: float) -> float:
    total = 0.0
    for d in scenario.drive:
        if d.wheel != wheel or t < d.at_s or (d.until_s is not None and t >= d.until_s):
            continue
        ramp = 1.0 if d.ramp_s <= 0 else min(1.0, (t - d.at_s) / d.ramp_s)
        total += d.torque_nm * ramp
    return total


@dataclass
class _WheelSensor:
    pitch_nominal: float
    t_ref: float = 0.0
    omega: float = 0.0
    frozen: float | None = None


class TestCell:
    """The emulated test cell; advance with ``step`` (one control period)."""

    __test__ = False  # not a pytest class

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
        self.surfaces = SurfaceSchedule(plant, scenario)
        for surf in self.surfaces.all():
            _ = surf.peak  # computed (and cached) now, not in a real-time loop
        self.k = 0
        self.S = np.zeros(core.NS)
        self.Q = np.zeros(core.NQ)
        self.C = np.zeros(core.NC)
        self.command = PASSIVE
        self.missed_cycles = 0
        self.lost_commands = 0
        self.failsafe = False
        self.got_command = False
        self._setup()
        self.accel_frozen: float | None = None
        self.stopped_at: float | None = None
        self._faults_k = -1
        self._gbuf: list[float] = []
        self._gi = 0
        self._faults_now: list[FaultConfig] = []

    # -- set-up --------------------------------------------------------
    def _setup(self) -> None:
        p, sc, Q, S = self.plant, self.scenario, self.Q, self.S
        hy = p.hydraulics
        Q[core.Q_M] = p.drum.equivalent_mass_kg
        Q[core.Q_DRAG0] = p.drum.drag_constant_n
        Q[core.Q_DRAG2] = p.drum.drag_quadratic_n_per_mps2
        Q[core.Q_HOLD_UNTIL] = p.drum.spin_up_s
        Q[core.Q_PRES] = hy.reservoir_bar
        Q[core.Q_PED_T0] = sc.pedal.apply_at_s
        Q[core.Q_PED_RAMP] = sc.pedal.ramp_s
        Q[core.Q_PED_P] = sc.pedal.pressure_bar or hy.master_max_bar
        Q[core.Q_PED_T1] = sc.pedal.release_at_s if sc.pedal.release_at_s is not None else math.inf
        Q[core.Q_PED_RRAMP] = sc.pedal.release_ramp_s
        Q[core.Q_PWM_T] = 1.0 / hy.pwm_frequency_hz
        tau = 1.0 / (2.0 * math.pi * hy.valve_bandwidth_hz)
        Q[core.Q_VALVE_ALPHA] = 1.0 - math.exp(-self.h / tau)
        tau_acc = 1.0 / (2.0 * math.pi * p.sensors.accel.bandwidth_hz)
        Q[core.Q_ACC_ALPHA] = 1.0 - math.exp(-self.h / tau_acc)
        Q[core.Q_LAMINAR] = hy.laminar_bar
        Q[core.Q_K_APPLY] = hy.apply_coeff
        Q[core.Q_K_RELEASE] = hy.release_coeff
        Q[core.Q_K_CHECK] = hy.check_valve_coeff
        Q[core.Q_PUMP] = hy.pump_bar
        teeth = p.sensors.wheel_speed.teeth * p.sensors.wheel_speed.edges_per_tooth  # edges per turn
        self.pitch = np.zeros((2, teeth))
        self.sensors = []
        for i, name in enumerate(WHEELS):
            w = getattr(p, name)
            base = core.QW + i * core.QW_N
            Q[base + core.QW_N_LOAD] = w.normal_load_n
            Q[base + core.QW_R] = w.radius_m
            Q[base + core.QW_J] = w.inertia_kgm2
            Q[base + core.QW_C] = w.viscous_nms
            Q[base + core.QW_KB] = w.brake_gain_nm_per_bar
            err = self.rng.normal(0.0, p.sensors.wheel_speed.tooth_error_rms, teeth)
            err -= err.mean()  # the teeth still make one full turn
            self.pitch[i] = (2.0 * math.pi / teeth) * (1.0 + err)
            S[core.W + i] = sc.initial_speed_mps / w.radius_m
            S[core.NEXT_EDGE + i] = self.pitch[i, 0]
            S[core.TOOTH + i] = 1.0
            S[core.SI + i] = 1.0
            self.sensors.append(
                _WheelSensor(pitch_nominal=2.0 * math.pi / teeth, omega=float(S[core.W + i]))
            )
        S[core.V] = sc.initial_speed_mps
        self._apply_surfaces()
        self._apply_command_to_core()

    def _apply_surfaces(self) -> None:
        surf = self.surfaces.at(self.S[core.T], self.S[core.X])
        self.current_surfaces = surf
        for i, s in enumerate(surf):
            base = core.QW + i * core.QW_N
            self.Q[base + core.QW_MODEL] = s.model_id
            self.Q[base + core.QW_P1 : base + core.QW_P1 + 4] = s.p

    def _apply_command_to_core(self) -> None:
        cmd = PASSIVE if self.failsafe else self.command
        for i in range(2):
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
        """Advance one whole control period and close the cycle."""
        if self.scenario.pedal.repeat_s:
            self._repeat()
        self.end_cycle()
        done = self.t - self.cycle_time
        self.advance(self.period - done)
        self.k += 1
        # keep the sub-step grid exact despite float accumulation
        self.S[core.T] = self.k * self.period
        if self.surfaces.changes:
            self._apply_surfaces()

    def advance_to(self, t_target: float) -> None:
        """Advance within the current period up to ``t_target`` (real-time command arrival)."""
        t_target = min(t_target, self.cycle_time + self.period)
        self.advance(t_target - self.t)

    # -- sensors ---------------------------------------------------------
    def _wheel_speed(self, i: int) -> tuple[float, int]:
        cfg = self.plant.sensors.wheel_speed
        sen = self.sensors[i]
        t = self.cycle_time
        n = int(self.S[core.N_EDGES + i])
        self.S[core.N_EDGES + i] = 0.0
        wheel = WHEELS[i]
        dropout = any(f.wheel == wheel for f in self.faults("wheel_dropout"))
        if dropout:
            n = 0
        if n > 0:
            t_last = float(self.S[core.T_EDGE + i])
            if cfg.jitter_us > 0:
                t_last += self.gauss() * cfg.jitter_us * 1e-6
            dt_edges = t_last - sen.t_ref
            if dt_edges > 1e-6:
                sen.omega = n * sen.pitch_nominal / dt_edges
            sen.t_ref = t_last
        else:
            since = t - sen.t_ref
            if since > 0.1:
                sen.omega = 0.0
            elif since > 0:
                sen.omega = min(sen.omega, sen.pitch_nominal / since)
        omega = sen.omega
        stuck = [f for f in self.faults("wheel_stuck") if f.wheel == wheel]
        if stuck:
            if sen.frozen is None:
                sen.frozen = omega
            omega = sen.frozen
        else:
            sen.frozen = None
        for f in self.faults("wheel_spike"):
            if f.wheel == wheel:
                omega += f.value
        qual = 1 if any(f.wheel == wheel for f in self.faults("wheel_quality")) else 0
        return max(0.0, omega), qual

    def wheel_speeds(self) -> dict[str, float]:
        (wf, qf), (wr, qr) = self._wheel_speed(0), self._wheel_speed(1)
        return {"WheelQual_F": qf, "WheelQual_R": qr, "WheelSpeed_F": wf, "WheelSpeed_R": wr}

    def vehicle_motion(self) -> dict[str, float]:
        ac = self.plant.sensors.accel
        # the sensor oversamples and averages over the period (no aliasing of the PWM ripple)
        n = self.S[core.ACC_N]
        a_mean = float(self.S[core.ACC_SUM] / n) if n > 0 else float(self.S[core.ACC_F])
        self.S[core.ACC_SUM] = 0.0
        self.S[core.ACC_N] = 0.0
        a = a_mean / G + ac.bias_g
        for f in self.faults("accel_bias_jump"):
            a += f.value
        if ac.noise_g_rms > 0:
            a += self.gauss() * ac.noise_g_rms
        if ac.resolution_g > 0:
            a = round(a / ac.resolution_g) * ac.resolution_g
        a = max(-ac.range_g, min(ac.range_g, a))
        if self.faults("accel_stuck"):
            if self.accel_frozen is None:
                self.accel_frozen = a
            a = self.accel_frozen
        else:
            self.accel_frozen = None
        drum = float(self.S[core.V])
        if self.plant.sensors.drum_noise_mps_rms > 0:
            drum += self.gauss() * self.plant.sensors.drum_noise_mps_rms
        return {
            "AccelQual": 1 if self.faults("accel_quality") else 0,
            "DrumQual": 0,
            "AccelX": a,
            "DrumSpeed": max(0.0, drum),
        }

    def pedal_applied(self) -> bool:
        ped = self.scenario.pedal
        t = self.cycle_time
        if ped.repeat_s:
            t = t - math.floor(t / ped.repeat_s + 1e-9) * ped.repeat_s
        if t < ped.apply_at_s:
            return False
        return ped.release_at_s is None or t < ped.release_at_s

    def brake_status(self) -> dict[str, float]:
        sd = self.plant.sensors.pressure_noise_bar_rms
        noise = (self.gauss() * sd, self.gauss() * sd, self.gauss() * sd) if sd > 0 else (0.0, 0.0, 0.0)
        return {
            "PedalSwitch": 1 if self.pedal_applied() else 0,
            "MasterCylPressure": max(0.0, float(self.S[core.PMC]) + noise[0]),
            "CaliperPressure_F": max(0.0, float(self.S[core.P]) + noise[1]),
            "CaliperPressure_R": max(0.0, float(self.S[core.P + 1]) + noise[2]),
        }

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
        return {"SimTime": self.cycle_time, "Distance": float(self.S[core.X])}

    def info(self, oracle: "OracleTracker | None") -> dict[str, float]:
        stop = None if oracle is None else oracle.stop_distance
        window = None if oracle is None else oracle.window_distance
        ok = lambda d: d is not None and math.isfinite(d)  # noqa: E731
        return {
            "IdealValid": 1 if ok(stop) else 0,
            "WindowValid": 1 if ok(window) else 0,
            "BrakeStartSpeed": 0.0 if oracle is None or oracle.v0 is None else oracle.v0,
            "IdealStopDist": stop if ok(stop) else 0.0,
            "IdealWindowDist": window if ok(window) else 0.0,
        }

    def finished(self) -> bool:
        sc = self.scenario
        if self.cycle_time >= sc.duration_s - 1e-9:
            return True
        if sc.end == "standstill" and self.stopped_at is not None:
            return True
        return False


# ---------------------------------------------------------------- the oracle


class IdealOracle:
    """Distance with each wheel held at the peak of its own curve at every
    instant, from a given state down to ``v_end`` (standstill by default).
    Integrated incrementally (``run(max_steps)``) so a real-time plant can
    spread the work over several periods."""

    def __init__(
        self,
        plant: PlantConfig,
        scenario: Scenario,
        t0: float,
        v0: float,
        x0: float,
        v_end: float = 0.0,
        h: float = 1e-3,
    ) -> None:
        self.plant, self.h = plant, h
        self.surfaces = SurfaceSchedule(plant, scenario)
        self.m = plant.drum.equivalent_mass_kg
        self.loads = (plant.front.normal_load_n, plant.rear.normal_load_n)
        self.t, self.v, self.x = t0, v0, x0
        self.x0 = x0
        self.v_end = v_end
        self.result: float | None = None if v0 > v_end else 0.0

    def run(self, max_steps: int = 1_000_000) -> float | None:
        d0, d2 = self.plant.drum.drag_constant_n, self.plant.drum.drag_quadratic_n_per_mps2
        h, m = self.h, self.m
        if self.result is None and not self.surfaces.changes and d2 == 0.0:
            # constant deceleration: closed form
            surf = self.surfaces.base
            a = (surf[0].peak[1] * self.loads[0] + surf[1].peak[1] * self.loads[1] + d0) / m
            self.result = (self.v * self.v - self.v_end * self.v_end) / (2.0 * a) if a > 0 else math.inf
            return self.result
        for _ in range(max_steps):
            if self.result is not None:
                break
            surf = self.surfaces.at(self.t, self.x)
            force = surf[0].peak[1] * self.loads[0] + surf[1].peak[1] * self.loads[1]
            force += d0 + d2 * self.v * self.v
            a = force / m
            if a <= 0:
                self.result = math.inf
                break
            if self.v - a * h <= self.v_end:  # reaches the end speed within this step
                self.x += (self.v * self.v - self.v_end * self.v_end) / (2.0 * a)
                self.v = self.v_end
                self.result = self.x - self.x0
                break
            v_new = self.v - a * h
            self.x += 0.5 * (self.v + v_new) * h
            self.v = v_new
            self.t += h
        return self.result


WINDOW = (0.8, 0.1)  # adhesion-utilisation window of UN ECE R13: from 0.8 v0 to 0.1 v0


class OracleTracker:
    """Starts the two oracles of a run at the right moments and holds their results:
    the stop from the pedal application (speed v0) to standstill, and the window
    from 0.8 v0 to 0.1 v0, started when the run passes 0.8 v0."""

    def __init__(self, plant: PlantConfig, scenario: Scenario, steps_per_call: int = 1_000_000) -> None:
        self.plant, self.scenario = plant, scenario
        self.steps = steps_per_call
        self.v0: float | None = None
        self.stop: IdealOracle | None = None
        self.window: IdealOracle | None = None
        self._prev: tuple[float, float, float] | None = None

    def update(self, t: float, v: float, x: float, braking: bool) -> None:
        if self.v0 is None and braking and v > 0:
            self.v0 = v
            self.stop = IdealOracle(self.plant, self.scenario, t, v, x)
        if self.v0 is not None and self.window is None and self._prev is not None:
            va = WINDOW[0] * self.v0
            tp, vp, xp = self._prev
            if vp > va >= v:  # crossed within this period: start exactly at 0.8 v0
                f = (vp - va) / (vp - v) if vp > v else 1.0
                self.window = IdealOracle(
                    self.plant, self.scenario, tp + f * (t - tp), va, xp + f * (x - xp), WINDOW[1] * self.v0
                )
        self._prev = (t, v, x)
        for o in (self.stop, self.window):
            if o is not None and o.result is None:
                o.run(self.steps)

    @property
    def stop_distance(self) -> float | None:
        return None if self.stop is None else self.stop.result

    @property
    def window_distance(self) -> float | None:
        return None if self.window is None else self.window.result


def ideal_stop(plant: PlantConfig, scenario: Scenario, t0: float, v0: float, x0: float = 0.0, v_end: float = 0.0) -> float:
    """The oracle's distance in metres from speed ``v0`` at time ``t0`` down to ``v_end`` (batch)."""
    out = IdealOracle(plant, scenario, t0, v0, x0, v_end).run()
    assert out is not None
    return out


# ---------------------------------------------------------------- batch API


@dataclass
class RunRecord:
    """Per-cycle arrays of a batch run (SI units; slip in the paper's sign)."""

    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    omega: list[tuple[float, float]] = field(default_factory=list)
    slip: list[tuple[float, float]] = field(default_factory=list)
    pressure: list[tuple[float, float]] = field(default_factory=list)
    ideal: float | None = None
    ideal_window: float | None = None
    v0: float | None = None
    stopped_at: float | None = None
    t_pedal: float | None = None

    def window_distance(self) -> float | None:
        """Achieved distance from 0.8 v0 to 0.1 v0 (interpolated), if the run covered it."""
        if self.v0 is None:
            return None
        return window_distance(np.asarray(self.t), np.asarray(self.v), np.asarray(self.x), self.v0)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in ("t", "v", "x", "omega", "slip", "pressure")}


def crossing(v: np.ndarray, x: np.ndarray, level: float) -> float | None:
    """x where the falling speed trace first reaches ``level`` (linear interpolation)."""
    below = np.nonzero(v <= level)[0]
    if len(below) == 0:
        return None
    i = int(below[0])
    if i == 0:
        return float(x[0])
    v0, v1 = v[i - 1], v[i]
    f = (v0 - level) / (v0 - v1) if v0 > v1 else 1.0
    return float(x[i - 1] + f * (x[i] - x[i - 1]))


def window_distance(t: np.ndarray, v: np.ndarray, x: np.ndarray, v0: float) -> float | None:
    """Distance covered between 0.8 v0 and 0.1 v0 on a (t, v, x) trace after braking began."""
    xa = crossing(v, x, WINDOW[0] * v0)
    xb = crossing(v, x, WINDOW[1] * v0)
    if xa is None or xb is None:
        return None
    return xb - xa


Controller = Callable[[dict[str, dict[str, float]], float], "ValveCommand | None"]


def frames_due(k: int, period_ms: float, cycle_ms: dict[str, int], final: bool = False) -> list[str]:
    """Names of the plant's cyclic frames due in cycle ``k``, in send order (trigger last);
    the final cycle of a run sends every frame, so the log ends with the final state."""
    order = ("PLANT_INFO", "PLANT_STATE", "PLANT_TRUTH", "BRAKE_STATUS", "VEHICLE_MOTION", "WHEEL_SPEEDS")
    out = []
    for name in order:
        every = max(1, round(cycle_ms[name] / period_ms))
        if final or k % every == 0:
            out.append(name)
    return out


def sensor_signals(cell: TestCell, name: str, oracle: OracleTracker | None = None) -> dict[str, float]:
    if name == "WHEEL_SPEEDS":
        return cell.wheel_speeds()
    if name == "VEHICLE_MOTION":
        return cell.vehicle_motion()
    if name == "BRAKE_STATUS":
        return cell.brake_status()
    if name == "PLANT_TRUTH":
        return cell.truth()
    if name == "PLANT_STATE":
        return cell.state()
    if name == "PLANT_INFO":
        return cell.info(oracle)
    raise KeyError(name)


DEFAULT_CYCLES = {
    "WHEEL_SPEEDS": 5,
    "VEHICLE_MOTION": 5,
    "BRAKE_STATUS": 5,
    "PLANT_TRUTH": 10,
    "PLANT_STATE": 100,
    "PLANT_INFO": 100,
}


def simulate(
    plant: PlantConfig,
    scenario: Scenario,
    controller: Controller | None = None,
    cycle_ms: dict[str, int] | None = None,
    sensors: bool | None = None,
) -> RunRecord:
    """Run a scenario with no bus. ``controller(frames, t)`` gets the sensor
    signals due this cycle (``{message: {signal: value}}``) and returns the
    valve command for the cycle, or ``None`` for a lost command. ``sensors``
    (default: when there is a controller) computes the sensor frames."""
    if sensors is None:
        sensors = controller is not None
    cell = TestCell(plant, scenario)
    cycles = cycle_ms or DEFAULT_CYCLES
    rec = RunRecord()
    oracle = OracleTracker(plant, scenario)
    while True:
        t = cell.cycle_time
        oracle.update(t, float(cell.S[core.V]), float(cell.S[core.X]), cell.pedal_applied())
        if rec.t_pedal is None and oracle.v0 is not None:
            rec.t_pedal = t
        frames = (
            {n: sensor_signals(cell, n, oracle) for n in frames_due(cell.k, scenario.period_ms, cycles, cell.finished())}
            if sensors
            else {}
        )
        rec.t.append(t)
        rec.v.append(float(cell.S[core.V]))
        rec.x.append(float(cell.S[core.X]))
        rec.omega.append((float(cell.S[core.W]), float(cell.S[core.W + 1])))
        rec.slip.append((cell.true_slip(0), cell.true_slip(1)))
        rec.pressure.append((float(cell.S[core.P]), float(cell.S[core.P + 1])))
        if cell.finished():
            break
        if controller is not None:
            cmd = controller(frames, t)
            if cmd is not None:
                cell.set_command(cmd)
        else:
            cell.set_command(PASSIVE)
        cell.step()
    rec.stopped_at = cell.stopped_at
    rec.ideal = oracle.stop_distance
    rec.ideal_window = oracle.window_distance
    rec.v0 = oracle.v0
    return rec


def iter_cycles(cell: TestCell) -> Iterator[int]:
    while not cell.finished():
        yield cell.k
        cell.step()
