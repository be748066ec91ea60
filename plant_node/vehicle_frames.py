"""The car's side of the wire contract (abs_vehicle.dbc): readings to frames, frames to
commands, as ``plantcan`` does for the test cell, with four wheels, the yaw rate in
PLANT_TRUTH and the true slips in their own frame (PLANT_SLIP). The scenario's wire
faults apply the same way. No I/O."""

from __future__ import annotations

import can

from abs_common.dbc import Contract

from . import vehicle_core as vc
from .plantcan import WIRE_FAULTS, PlantFrames, _applies
from .vehicle import VehicleCell
from .vehicle_contract import SCHEDULE
from .vehicle_oracle import VehicleOracleTracker
from .vehicle_sensors import VehicleSensors


class VehicleFrames(PlantFrames):
    """Builds each cycle's frames for one car."""

    def __init__(self, contract: Contract, cell: VehicleCell, sensors: VehicleSensors, oracle: VehicleOracleTracker,
                 encoder, lockstep: bool) -> None:
        self.cell, self.sensors, self.oracle, self.encoder = cell, sensors, oracle, encoder  # type: ignore[assignment]
        self.lockstep = lockstep
        period = cell.scenario.period_ms
        self.every = {n: contract.message(n).every_n_periods(period) for n in SCHEDULE}
        self.sensor_names = contract.sensor_messages()
        self._frozen: dict[str, int] = {}
        self._errors_sent: set[int] = set()

    def signals(self, name: str) -> dict[str, float]:
        if name == "PLANT_SLIP":
            return self.cell.slips()  # type: ignore[attr-defined]
        return super().signals(name)

    def cycle(self) -> list[can.Message]:
        """Frames of the current cycle in send order, with the scenario's faults (as the test cell's)."""
        from abs_common.errframes import error_frame

        cell = self.cell
        self.oracle.update(cell.cycle_time, float(cell.S[vc.V]), float(cell.S[vc.X]), cell.pedal_applied())
        final = cell.finished()
        names = [n for n in SCHEDULE if final or cell.k % self.every[n] == 0]
        if self.lockstep:
            names.append("SIM_TIME")
        out = []
        faults = cell.faults()
        for f in faults:
            if f.kind == "bus_error" and id(f) not in self._errors_sent:
                self._errors_sent.add(id(f))
                out.append(error_frame(f.conditions))
        dropout = cell.plant.sensors.dropout
        for name in names:
            sig = self.signals(name)
            if dropout > 0 and name == "WHEEL_SPEEDS" and cell.rng.random() < dropout:
                continue
            msg = self._encode(name, sig, [f for f in faults if f.kind in WIRE_FAULTS and _applies(f.message, name, self.sensor_names)])
            if msg is not None:
                out.append(msg)
        return out
