"""The car's side of the wire contract (abs_vehicle.dbc): readings to frames, frames to
commands, as ``plantcan`` does for the test cell, with four wheels, the yaw rate in
PLANT_TRUTH and the true slips in their own frame (PLANT_SLIP). The scenario's wire
faults apply the same way. No I/O."""

from __future__ import annotations

import can

from abs_common.dbc import Contract
from abs_common.errors import UserError

from . import vehicle_core as vc
from .plantcan import WIRE_FAULTS, PlantFrames, _applies
from .vehicle import SUFFIX, VehicleCell
from .vehicle_oracle import VehicleOracleTracker
from .vehicle_sensors import VehicleSensors

# the cyclic frames in send order within a cycle: truth and oracle first, the trigger last
SCHEDULE = ("PLANT_INFO", "PLANT_STATE", "PLANT_TRUTH", "PLANT_SLIP", "BRAKE_STATUS", "VEHICLE_MOTION", "WHEEL_SPEEDS")
TX = (*SCHEDULE, "SIM_TIME")


def _per_wheel(*names: str) -> tuple[str, ...]:
    return tuple(f"{n}_{s}" for n in names for s in SUFFIX)


WRITES = {
    "WHEEL_SPEEDS": _per_wheel("WheelQual", "WheelSpeed"),
    "VEHICLE_MOTION": ("AccelQual", "DrumQual", "AccelX", "DrumSpeed"),
    "BRAKE_STATUS": ("PedalSwitch", "MasterCylPressure", *_per_wheel("CaliperPressure")),
    "PLANT_TRUTH": ("Phase", "VehSpeedTrue", *_per_wheel("ValveFailsafe"), "LostCommands", "YawRateTrue"),
    "PLANT_SLIP": _per_wheel("SlipTrue"),
    "PLANT_STATE": ("SimTime", "Distance"),
    "PLANT_INFO": ("IdealValid", "WindowValid", "BrakeStartSpeed", "IdealStopDist", "IdealWindowDist"),
    "SIM_TIME": ("SimTimeUs",),
}
READS = {
    "VALVE_CMD": _per_wheel("Mode", "Duty"),
    "VALVE_CMD_AUTH": ("FreshnessLow", "Mac"),
}


def is_four_wheel(contract: Contract) -> bool:
    """Whether a DBC is the car's (VALVE_CMD with a Duty_FL), not the test cell's."""
    m = contract.messages.get("VALVE_CMD")
    return m is not None and "Duty_FL" in m.signals


def require_vehicle_contract(contract: Contract) -> None:
    """A one-line error unless ``contract`` holds what the car sends and reads."""
    from .cell import PHASES

    contract.require("plant-node (vehicle)", READS, WRITES, {("PLANT_TRUTH", "Phase"): tuple(PHASES)})


def check_pairing(kind: str, contract: Contract) -> None:
    """A vehicle plant needs the four-wheel DBC, a test cell the two-wheel one (UserError, one line)."""
    four = is_four_wheel(contract)
    if kind == "vehicle" and not four:
        raise UserError(
            f"{contract.path}: a vehicle plant (kind: vehicle) needs the four-wheel DBC (VALVE_CMD.Duty_FL ..., "
            "dbc/abs_vehicle.dbc); this one has the test cell's two-wheel signals", 2)
    if kind != "vehicle" and four:
        raise UserError(
            f"{contract.path}: a test-cell plant needs the two-wheel DBC (VALVE_CMD.ApplyDuty_F ..., "
            "dbc/abs_testcell.dbc); this one has the car's four-wheel signals (set kind: vehicle)", 2)


class VehicleFrames(PlantFrames):
    """Builds each cycle's frames for one car."""

    def __init__(self, contract: Contract, cell: VehicleCell, sensors: VehicleSensors, oracle: VehicleOracleTracker,
                 encoder, lockstep: bool) -> None:  # noqa: ANN001 - an abs_common.wire.Encoder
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
