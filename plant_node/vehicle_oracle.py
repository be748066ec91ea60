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

from .config import PlantConfig, Scenario
from .oracle import IdealOracle, OracleTracker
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


class VehicleIdealOracle(IdealOracle):
    """Distance (m) of the ideal stop; ``run(max_steps)`` integrates incrementally
    (``oracle.IdealOracle``'s, with the car's surfaces and ``peak_deceleration``)."""

    surface_schedule = VehicleSurfaceSchedule

    def _parameters(self, plant: PlantConfig) -> None:
        self.car = plant.vehicle

    def _quadratic_drag(self) -> float:
        return self.car.drag_quadratic_n_per_mps2

    def _constant_deceleration(self) -> float:
        return peak_deceleration(self.car, [s.peak[1] for s in self.surfaces.base], self.v)

    def _deceleration(self, surf: list, v: float) -> float:
        return peak_deceleration(self.car, [s.peak[1] for s in surf], v)


class VehicleOracleTracker(OracleTracker):
    """``OracleTracker`` with the car's oracle: the stop from the pedal application and the
    window from 0.8 v0 to 0.1 v0."""

    ideal_oracle = VehicleIdealOracle


def ideal_stop(plant: PlantConfig, scenario: Scenario, t0: float, v0: float, x0: float = 0.0, v_end: float = 0.0) -> float:
    """The car's oracle distance in metres from ``v0`` at ``t0`` down to ``v_end`` (batch)."""
    out = VehicleIdealOracle(plant, scenario, t0, v0, x0, v_end).run()
    assert out is not None
    return out
