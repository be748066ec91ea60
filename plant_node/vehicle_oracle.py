"""The car's oracle (PLANT_INFO): the same car with each wheel held at the peak of its
own mu-slip curve at every instant, straight ahead, from a state down to an end speed.

With the pitch load transfer the peak forces depend on the deceleration d itself:
per wheel F_i = mu_i Fz_i(d), Fz_front = (W_f + m d h / L)/2, Fz_rear = (W_r - m d h / L)/2,
and m d = sum F_i + drag, linear in d, so each step solves it exactly:

    d = (sum_i mu_i W_i/2 + drag) / (m - (mu_FL + mu_FR - mu_RL - mu_RR) m h / (2 L))

(a rear wheel's load clamped at zero if the transfer would lift it). The wheels'
inertia is left out, as in the test cell's oracle (at the peak slip they decelerate
with the car; their share of the energy is under 1 %)."""

from __future__ import annotations

import math

from .config import PlantConfig, Scenario
from .oracle import WINDOW, OracleTracker
from .vehicle import VehicleSurfaceSchedule


def peak_deceleration(car, mus: list[float], v: float) -> float:
    """Deceleration (m/s^2, positive) of ``car`` at speed ``v`` (m/s) with wheel i at peak mu ``mus[i]``."""
    m, h, L = car.mass_kg, car.cg_height_m, car.wheelbase_m
    wf, wr = car.axle_loads_n(0.0)
    drag = (car.rolling_resistance * car.weight_n if v > 0 else 0.0) + car.drag_quadratic_n_per_mps2 * v * v
    k = m * h / (2.0 * L)  # load per wheel moved to the front per m/s^2 of deceleration
    num = (mus[0] + mus[1]) * wf / 2.0 + (mus[2] + mus[3]) * wr / 2.0 + drag
    den = m - (mus[0] + mus[1] - mus[2] - mus[3]) * k
    d = num / den
    if wr / 2.0 - k * d < 0.0:  # the rear lifts: all the weight on the front wheels
        d = ((mus[0] + mus[1]) * (wf + wr) / 2.0 + drag) / m
    return d


class VehicleIdealOracle:
    """Distance (m) of the ideal stop; ``run(max_steps)`` integrates incrementally
    (the interface of ``oracle.IdealOracle``)."""

    def __init__(self, plant: PlantConfig, scenario: Scenario, t0: float, v0: float, x0: float,
                 v_end: float = 0.0, h: float = 1e-3) -> None:
        self.car = plant.vehicle
        self.h = h
        self.surfaces = VehicleSurfaceSchedule(plant, scenario)
        self.t, self.v, self.x = t0, v0, x0
        self.x0 = x0
        self.v_end = v_end
        self.result: float | None = None if v0 > v_end else 0.0

    def run(self, max_steps: int = 1_000_000) -> float | None:
        car, h = self.car, self.h
        if self.result is None and not self.surfaces.changes and car.drag_quadratic_n_per_mps2 == 0.0:
            a = peak_deceleration(car, [s.peak[1] for s in self.surfaces.base], self.v)
            self.result = (self.v * self.v - self.v_end * self.v_end) / (2.0 * a) if a > 0 else math.inf
            return self.result
        for _ in range(max_steps):
            if self.result is not None:
                break
            surf = self.surfaces.at(self.t, self.x)
            a = peak_deceleration(car, [s.peak[1] for s in surf], self.v)
            if a <= 0:
                self.result = math.inf
                break
            if self.v - a * h <= self.v_end:
                self.x += (self.v * self.v - self.v_end * self.v_end) / (2.0 * a)
                self.v = self.v_end
                self.result = self.x - self.x0
                break
            v_new = self.v - a * h
            self.x += 0.5 * (self.v + v_new) * h
            self.v = v_new
            self.t += h
        return self.result


class VehicleOracleTracker(OracleTracker):
    """``OracleTracker`` with the car's oracle: the stop from the pedal application and the
    window from 0.8 v0 to 0.1 v0."""

    def update(self, t: float, v: float, x: float, braking: bool) -> None:
        if self.v0 is None and braking and v > 0:
            self.v0 = v
            self.stop = VehicleIdealOracle(self.plant, self.scenario, t, v, x)  # type: ignore[assignment]
        if self.v0 is not None and self.window is None and self._prev is not None:
            va = WINDOW[0] * self.v0
            tp, vp, xp = self._prev
            if vp > va >= v:
                f = (vp - va) / (vp - v) if vp > v else 1.0
                self.window = VehicleIdealOracle(  # type: ignore[assignment]
                    self.plant, self.scenario, tp + f * (t - tp), va, xp + f * (x - xp), WINDOW[1] * self.v0
                )
        self._prev = (t, v, x)
        for o in (self.stop, self.window):
            if o is not None and o.result is None:
                o.run(self.steps)


def ideal_stop(plant: PlantConfig, scenario: Scenario, t0: float, v0: float, x0: float = 0.0, v_end: float = 0.0) -> float:
    """The car's oracle distance in metres from ``v0`` at ``t0`` down to ``v_end`` (batch)."""
    out = VehicleIdealOracle(plant, scenario, t0, v0, x0, v_end).run()
    assert out is not None
    return out
