"""The car's side of the wire contract (abs_vehicle.dbc): readings to frames, frames to
commands, as ``plantcan`` does for the test cell, with four wheels, the yaw rate in
PLANT_TRUTH and the true slips in their own frame (PLANT_SLIP). The scenario's wire
faults apply the same way. No I/O."""

from __future__ import annotations

from .plantcan import PlantFrames
from .vehicle_contract import SCHEDULE


class VehicleFrames(PlantFrames):
    """Builds each cycle's frames for one car (``PlantFrames`` with the car's schedule and PLANT_SLIP)."""

    schedule = SCHEDULE

    def signals(self, name: str) -> dict[str, float]:
        if name == "PLANT_SLIP":
            return self.cell.slips()  # type: ignore[attr-defined]
        return super().signals(name)
