"""The oracle of the reports: the stopping distance with each wheel held at the peak
of its own mu-slip curve at every instant, over the whole stop and over the UN ECE
R13 window (0.8 v0 to 0.1 v0). The plant computes it during a run (PLANT_INFO) and the
report compares the achieved distances, found with ``crossing``, against it."""

from __future__ import annotations

import math

import numpy as np

from .cell import SurfaceSchedule
from .config import PlantConfig, Scenario


class IdealOracle:
    """Distance with each wheel held at the peak of its own curve at every
    instant, from a given state down to ``v_end`` (standstill by default).
    Integrated incrementally (``run(max_steps)``) so a real-time plant can
    spread the work over several periods. The car's (``VehicleIdealOracle``)
    differs in its surfaces and its deceleration at the peaks."""

    surface_schedule: type = SurfaceSchedule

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
        self.surfaces = self.surface_schedule(plant, scenario)
        self._parameters(plant)
        self.t, self.v, self.x = t0, v0, x0
        self.x0 = x0
        self.v_end = v_end
        self.result: float | None = None if v0 > v_end else 0.0

    def _parameters(self, plant: PlantConfig) -> None:
        self.m = plant.mass_kg
        self.loads = (plant.front.normal_load_n, plant.rear.normal_load_n)

    def _quadratic_drag(self) -> float:
        return self.plant.drum.drag_quadratic_n_per_mps2

    def _constant_deceleration(self) -> float:
        """The deceleration, m/s^2, when it is constant (no surface changes, no quadratic drag)."""
        surf = self.surfaces.base
        return (surf[0].peak[1] * self.loads[0] + surf[1].peak[1] * self.loads[1] + self.plant.drum.drag_constant_n) / self.m

    def _deceleration(self, surf: list, v: float) -> float:
        """The deceleration, m/s^2, on the surfaces ``surf`` at the speed ``v``."""
        d0, d2 = self.plant.drum.drag_constant_n, self.plant.drum.drag_quadratic_n_per_mps2
        force = surf[0].peak[1] * self.loads[0] + surf[1].peak[1] * self.loads[1]
        force += d0 + d2 * v * v
        return force / self.m

    def run(self, max_steps: int = 1_000_000) -> float | None:
        h = self.h
        if self.result is None and not self.surfaces.changes and self._quadratic_drag() == 0.0:
            # constant deceleration: closed form
            a = self._constant_deceleration()
            self.result = (self.v * self.v - self.v_end * self.v_end) / (2.0 * a) if a > 0 else math.inf
            return self.result
        for _ in range(max_steps):
            if self.result is not None:
                break
            a = self._deceleration(self.surfaces.at(self.t, self.x), self.v)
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
    from 0.8 v0 to 0.1 v0, started when the run passes 0.8 v0 (``ideal_oracle``'s)."""

    ideal_oracle: type = IdealOracle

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
            self.stop = self.ideal_oracle(self.plant, self.scenario, t, v, x)
        if self.v0 is not None and self.window is None and self._prev is not None:
            va = WINDOW[0] * self.v0
            tp, vp, xp = self._prev
            if vp > va >= v:  # crossed within this period: start exactly at 0.8 v0
                f = (vp - va) / (vp - v) if vp > v else 1.0
                self.window = self.ideal_oracle(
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


def crossing(v: np.ndarray, x: np.ndarray, level: float) -> float | None:
    """x where the falling speed trace ``v`` first reaches ``level`` (linear
    interpolation); None if it never does."""
    below = np.nonzero(v <= level)[0]
    if len(below) == 0:
        return None
    i = int(below[0])
    if i == 0:
        return float(x[0])
    f = (v[i - 1] - level) / (v[i - 1] - v[i]) if v[i - 1] > v[i] else 1.0
    return float(x[i - 1] + f * (x[i] - x[i - 1]))
