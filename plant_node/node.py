"""The emulator's node, without I/O: frames out, valve commands in.

``PlantNode`` owns a test cell (or, for a plant of ``kind: vehicle``, the four-wheel
car of ``vehicle.py``), its sensors and its oracle, builds each cycle's frames
(``plantcan``: the schedule from the DBC, the scenario's wire faults) and checks and
applies received valve commands (E2E, and with authentication the VALVE_CMD_AUTH that
must follow each command). The two timing modes' loops are in ``loop.py``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import can

from abs_common.dbc import Contract, load_contract
from abs_common.e2e import Profile2
from abs_common.secoc import CommandAuth
from abs_common.wire import OK, Encoder, Parser

from . import core
from .cell import TestCell
from .config import PlantConfig, Scenario, check_plant_scenario
from .oracle import OracleTracker
from .plantcan import TX, PlantFrames, command, require_contract
from .sensors import Sensors


@dataclass
class PlantStats:
    cycles: int = 0
    commands: int = 0
    lost_commands: int = 0
    late_cycles: int = 0
    worst_lateness_us: float = 0.0
    rejected_commands: int = 0
    frames_sent: int = 0
    send_errors: int = 0
    receive_errors: int = 0
    extra: dict[str, int] = field(default_factory=dict)
    sent_by_id: Counter = field(default_factory=Counter)  # data frames put on the bus, per arbitration ID


class PlantNode:
    """Frame building and command handling of the emulator (no I/O)."""

    def __init__(self, plant: PlantConfig, scenario: Scenario, lockstep: bool, contract: Contract | None = None) -> None:
        self.plant = plant
        self.scenario = scenario
        self.lockstep = lockstep
        self.contract = contract or load_contract(plant.dbc)
        require_contract(self.contract, plant.kind)
        self.e2e = Profile2(plant.wire.e2e_backend)
        if plant.kind == "vehicle":  # the four-wheel car (vehicle*.py)
            from . import vehicle_core
            from .vehicle import VehicleCell
            from .vehicle import command as vehicle_command
            from .vehicle_contract import TX as VTX
            from .vehicle_frames import VehicleFrames
            from .vehicle_oracle import VehicleOracleTracker
            from .vehicle_sensors import VehicleSensors

            cell, tracker, tx, frames, sensors = VehicleCell, VehicleOracleTracker, VTX, VehicleFrames, VehicleSensors
            self._command = vehicle_command
            warm_up = vehicle_core.warm_up
        else:  # the drum test cell
            check_plant_scenario(plant, scenario)  # a car's wheel keys on the test cell: one line
            cell, tracker, tx, frames, sensors = TestCell, OracleTracker, TX, PlantFrames, Sensors
            self._command = command
            warm_up = core.warm_up
        self.cell = cell(plant, scenario)
        self.oracle = tracker(plant, scenario, steps_per_call=400)
        self.encoder = Encoder(self.contract, tx, self.e2e)
        self.frames = frames(self.contract, self.cell, sensors(self.cell), self.oracle, self.encoder, lockstep)
        w = plant.wire
        cyc = {"VALVE_CMD": self.contract.message("VALVE_CMD").effective_cycle_ms(scenario.period_ms)}
        self.auth = None
        rx = ["VALVE_CMD"]
        if plant.security.authenticate_commands:
            self.auth = CommandAuth(plant.security, self.contract).verifier()
            rx.append("VALVE_CMD_AUTH")
            cyc["VALVE_CMD_AUTH"] = cyc["VALVE_CMD"]
            self.auth_id = self.contract.message("VALVE_CMD_AUTH").frame_id
        self._pending: tuple[bytes, dict] | None = None  # a command waiting for its authenticator
        self.answered = False  # the controller's answer to this cycle came (applied, or failed authentication)
        self.parser = Parser(
            self.contract,
            rx,
            timeout_cycles=w.timeout_cycles,
            cycle_ms=cyc,
            max_fail=w.max_fail,
            max_delta_counter=w.max_delta_counter,
            e2e=self.e2e,
        )
        self.cmd_id = self.contract.message("VALVE_CMD").frame_id
        self.stats = PlantStats()
        warm_up()

    @property
    def period_s(self) -> float:
        return self.scenario.period_ms / 1000.0

    def cycle_frames(self) -> list[can.Message]:
        """Frames of the current cycle, in send order, with the scenario's wire faults applied."""
        self.answered = False
        return self.frames.cycle()

    def command_received(self, msg: can.Message, now_ns: int) -> bool:
        """Check a received frame; True if it is a valid valve command (now applied).

        With authentication on, a valid VALVE_CMD waits for the VALVE_CMD_AUTH frame
        that follows it and is applied only if that verifies (MAC and freshness)."""
        if self.auth is not None and msg.arbitration_id == self.auth_id:
            return self._authenticate(msg, now_ns)
        if msg.arbitration_id != self.cmd_id:
            self.parser.feed(msg, now_ns)
            return False
        res = self.parser.feed(msg, now_ns)
        if res != OK:
            self.stats.rejected_commands += 1
            self._count(f"commands_rejected_{res}")  # why, by the parser's result (resync after a gap, counter, crc, dlc)
            return False
        if self.auth is not None:
            if self._pending is not None:
                self._count("unauthenticated_commands")  # its authenticator never came
            self._pending = (bytes(msg.data), dict(self.parser.values("VALVE_CMD")))
            return False
        self.stats.commands += 1
        self.answered = True
        self.cell.set_command(self._command(self.parser.values("VALVE_CMD")))
        return True

    def _count(self, key: str) -> None:
        self.stats.extra[key] = self.stats.extra.get(key, 0) + 1

    def _authenticate(self, msg: can.Message, now_ns: int) -> bool:
        res = self.parser.feed(msg, now_ns)
        pending, self._pending = self._pending, None
        if res != OK or pending is None:
            self._count("rejected_authenticators")
            return False
        v = self.parser.values("VALVE_CMD_AUTH")
        tag = int(v["Mac"]).to_bytes(4, "little")
        self.answered = True  # an intact command and authenticator: the controller has answered
        if not self.auth.verify(pending[0], int(v["FreshnessLow"]), tag):
            self.stats.rejected_commands += 1
            self._count("authentication_failures")
            return False
        self.stats.commands += 1
        self.cell.set_command(self._command(pending[1]))
        return True

    def close_cycle(self) -> None:
        had = self.cell.got_command
        self.cell.step()
        self.stats.cycles += 1
        if not had:
            self.stats.lost_commands += 1

    def finished(self) -> bool:
        return self.cell.finished()
