"""Batch runs of the test cell with no bus: a whole stop with passive valves (base
braking), for tests of the physics and the real-time-factor benchmark."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import core
from .cell import PASSIVE, TestCell
from .config import PlantConfig, Scenario
from .oracle import OracleTracker
from .sensors import Sensors


@dataclass
class RunRecord:
    """Per-cycle arrays of a batch run (SI units; slip in the paper's sign)."""

    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    omega: list[tuple[float, float]] = field(default_factory=list)
    slip: list[tuple[float, float]] = field(default_factory=list)
    pressure: list[tuple[float, float]] = field(default_factory=list)
    ideal: float | None = None  # the oracle's stopping distance from the pedal application
    stopped_at: float | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in ("t", "v", "x", "omega", "slip", "pressure")}


def simulate(plant: PlantConfig, scenario: Scenario, sensors: bool = False) -> RunRecord:
    """Run a scenario with passive valves and no bus; ``sensors`` also reads every sensor
    and the truth each cycle, as the frames would (what the plant costs on a bus)."""
    cell = TestCell(plant, scenario)
    sens = Sensors(cell) if sensors else None
    oracle = OracleTracker(plant, scenario)
    rec = RunRecord()
    while True:
        oracle.update(cell.cycle_time, float(cell.S[core.V]), float(cell.S[core.X]), cell.pedal_applied())
        rec.t.append(cell.cycle_time)
        rec.v.append(float(cell.S[core.V]))
        rec.x.append(float(cell.S[core.X]))
        rec.omega.append((float(cell.S[core.W]), float(cell.S[core.W + 1])))
        rec.slip.append((cell.true_slip(0), cell.true_slip(1)))
        rec.pressure.append((float(cell.S[core.P]), float(cell.S[core.P + 1])))
        if cell.finished():
            break
        if sens is not None:
            sens.brake_status()
            sens.vehicle_motion()
            sens.wheel_speeds()
            cell.truth()
        cell.set_command(PASSIVE)
        cell.step()
    rec.stopped_at = cell.stopped_at
    rec.ideal = oracle.stop_distance
    return rec
