"""The plant's side of the wire contract: readings to frames, frames to commands.

Which of the plant's frames a cycle sends comes from the DBC (``GenMsgCycleTime``,
rounded to whole control periods, the trigger WHEEL_SPEEDS last); the signals of each
come from the sensors, the cell's truth and the oracle; the scenario's wire faults
(stopped frames, frozen or jumping counters, corrupted CRCs, short frames) are applied
on the way out. Received VALVE_CMD signals become a ``ValveCommand``. No I/O.
"""

from __future__ import annotations

import math

import can

from abs_common.dbc import Contract
from abs_common.errframes import error_frame
from abs_common.wire import Encoder

from . import core
from .cell import TestCell, ValveCommand
from .config import FaultConfig
from .oracle import OracleTracker
from .sensors import Sensors

# the cyclic frames in send order within a cycle: truth and oracle first, the trigger last
SCHEDULE = ("PLANT_INFO", "PLANT_STATE", "PLANT_TRUTH", "BRAKE_STATUS", "VEHICLE_MOTION", "WHEEL_SPEEDS")
TX = (*SCHEDULE, "SIM_TIME")
WIRE_FAULTS = ("frames_stopped", "crc_corrupt", "counter_frozen", "counter_jump", "wrong_dlc")
# what the plant fills in and reads (checked against a DBC when it loads)
WRITES = {
    "WHEEL_SPEEDS": ("WheelQual_F", "WheelQual_R", "WheelSpeed_F", "WheelSpeed_R"),
    "VEHICLE_MOTION": ("AccelQual", "DrumQual", "AccelX", "DrumSpeed"),
    "BRAKE_STATUS": ("PedalSwitch", "MasterCylPressure", "CaliperPressure_F", "CaliperPressure_R"),
    "PLANT_TRUTH": ("Phase", "VehSpeedTrue", "SlipTrue_F", "SlipTrue_R", "ValveFailsafe_F", "ValveFailsafe_R", "LostCommands"),
    "PLANT_STATE": ("SimTime", "Distance"),
    "PLANT_INFO": ("IdealValid", "WindowValid", "BrakeStartSpeed", "IdealStopDist", "IdealWindowDist"),
    "SIM_TIME": ("SimTimeUs",),
}
READS = {
    "VALVE_CMD": ("Mode_F", "Mode_R", "ApplyDuty_F", "ApplyDuty_R", "ReleaseDuty_F", "ReleaseDuty_R"),
    "VALVE_CMD_AUTH": ("FreshnessLow", "Mac"),
}


def require_contract(contract: Contract, kind: str | None = None) -> None:
    """A one-line error unless ``contract`` (a DBC) holds what the plant sends and reads:
    the test cell's, or with the four-wheel signals the car's (``vehicle_frames``); with
    ``kind`` (a plant config's) also unless the DBC is that plant's."""
    from .cell import PHASES
    from .vehicle_contract import check_pairing, is_four_wheel, require_vehicle_contract

    if kind is not None:
        check_pairing(kind, contract)
    if is_four_wheel(contract):
        require_vehicle_contract(contract)
        return
    contract.require("plant-node", READS, WRITES, {("PLANT_TRUTH", "Phase"): tuple(PHASES)})


def frames_due(k: int, every: dict[str, int], final: bool = False, schedule: tuple[str, ...] = SCHEDULE) -> list[str]:
    """Names of the cyclic frames (of ``schedule``, in send order) due in cycle ``k``
    (``every``: periods between two of a message), in send order; the final cycle of a
    run sends every frame, so the log ends with the final state."""
    return [name for name in schedule if final or k % every[name] == 0]


def command(sig: dict[str, float]) -> ValveCommand:
    """A received VALVE_CMD's signals as the valves' command."""
    return ValveCommand(
        passive=(sig["Mode_F"] < 0.5, sig["Mode_R"] < 0.5),
        apply=(sig["ApplyDuty_F"] / 100.0, sig["ApplyDuty_R"] / 100.0),
        release=(sig["ReleaseDuty_F"] / 100.0, sig["ReleaseDuty_R"] / 100.0),
    )


def _applies(target: str, name: str, sensors: tuple[str, ...]) -> bool:
    if target == "sensors":
        return name in sensors
    if target == "all":
        return name != "SIM_TIME"
    return target == name


class PlantFrames:
    """Builds each cycle's frames for one test cell (and, with the car's ``schedule``,
    for the car: ``VehicleFrames``)."""

    schedule: tuple[str, ...] = SCHEDULE

    def __init__(self, contract: Contract, cell: TestCell, sensors: Sensors, oracle: OracleTracker, encoder: Encoder, lockstep: bool) -> None:
        self.cell, self.sensors, self.oracle, self.encoder = cell, sensors, oracle, encoder
        self.lockstep = lockstep
        period = cell.scenario.period_ms
        self.every = {n: contract.message(n).every_n_periods(period) for n in self.schedule}
        self.sensor_names = contract.sensor_messages()
        self._frozen: dict[str, int] = {}
        self._errors_sent: set[int] = set()

    def signals(self, name: str) -> dict[str, float]:
        cell = self.cell
        if name == "WHEEL_SPEEDS":
            return self.sensors.wheel_speeds()
        if name == "VEHICLE_MOTION":
            return self.sensors.vehicle_motion()
        if name == "BRAKE_STATUS":
            return self.sensors.brake_status()
        if name == "PLANT_TRUTH":
            return cell.truth()
        if name == "PLANT_STATE":
            return cell.state()
        if name == "PLANT_INFO":
            return self.info()
        if name == "SIM_TIME":
            return {"SimTimeUs": int(round(cell.cycle_time * 1e6))}
        raise KeyError(name)

    def info(self) -> dict[str, float]:
        o = self.oracle
        stop, window = o.stop_distance, o.window_distance
        ok = lambda d: d is not None and math.isfinite(d)  # noqa: E731
        return {
            "IdealValid": 1 if ok(stop) else 0,
            "WindowValid": 1 if ok(window) else 0,
            "BrakeStartSpeed": 0.0 if o.v0 is None else o.v0,
            "IdealStopDist": stop if ok(stop) else 0.0,
            "IdealWindowDist": window if ok(window) else 0.0,
        }

    def cycle(self) -> list[can.Message]:
        """Frames of the current cycle, in send order, with the scenario's faults applied:
        a bus error first (the node's CAN controller reports a change), then the cyclic
        frames, then in lock-step the SIM_TIME frame that closes the cycle."""
        cell = self.cell
        self.oracle.update(cell.cycle_time, float(cell.S[core.V]), float(cell.S[core.X]), cell.pedal_applied())
        names = frames_due(cell.k, self.every, final=cell.finished(), schedule=self.schedule)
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
                continue  # this cycle's wheel speeds are lost
            msg = self._encode(name, sig, [f for f in faults if f.kind in WIRE_FAULTS and _applies(f.message, name, self.sensor_names)])
            if msg is not None:
                out.append(msg)
        return out

    def _encode(self, name: str, sig: dict[str, float], hit: list[FaultConfig]) -> can.Message | None:
        kinds = {f.kind for f in hit}
        if "frames_stopped" in kinds:
            return None
        enc = self.encoder
        counter = None
        if "counter_frozen" in kinds:
            # the counter stops: the first faulty frame repeats the last one sent
            counter = self._frozen.setdefault(name, (enc.counter(name) - 1) & 0x0F)
        else:
            self._frozen.pop(name, None)
        jump = "counter_jump" in kinds
        if jump:
            counter = (enc.counter(name) + 3) & 0x0F  # skips three values per frame
        msg = enc.encode(name, sig, counter=counter)
        if jump:
            enc.set_counter(name, counter + 1)
        if "crc_corrupt" in kinds:
            msg.data[0] ^= 0x5A
        if "wrong_dlc" in kinds:
            msg = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, data=msg.data[:-1], dlc=msg.dlc - 1)
        return msg
