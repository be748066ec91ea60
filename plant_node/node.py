"""The emulator on the bus: frames out, valve commands in, in two timing modes.

``PlantNode`` builds each cycle's frames from the ``TestCell`` (sensor, truth
and oracle frames at their DBC cycle times, the trigger WHEEL_SPEEDS last,
and in lock-step the SIM_TIME frame that closes the cycle), applies the wire
faults of the scenario, and applies received valve commands. The loops
around it are short:

- ``run_realtime``: absolute deadlines on the monotonic clock; a command is
  applied at the moment it arrives (the physics is advanced to that instant
  first); deadline misses and the worst lateness are counted;
- ``run_lockstep``: send cycle k, wait (bounded, wall time) for one valid
  VALVE_CMD, apply it ``command_latency_ms`` into the cycle, advance one period.
  A command that does not come in time is a lost command, exactly as in real
  time. Same config and seed give the same frames in the same order.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable

import can

from abs_common.bus import recv_counted
from abs_common.errframes import error_frame
from abs_common.dbc import Contract, load_contract
from abs_common.e2e import Profile2
from abs_common.secoc import CommandAuth
from abs_common.wire import OK, Encoder, Parser

from . import core
from .config import PlantConfig, Scenario
from .sim import OracleTracker, TestCell, ValveCommand, frames_due, sensor_signals

log = logging.getLogger(__name__)

TX = ("PLANT_INFO", "PLANT_STATE", "PLANT_TRUTH", "BRAKE_STATUS", "VEHICLE_MOTION", "WHEEL_SPEEDS", "SIM_TIME")
SENSOR_FRAMES = ("BRAKE_STATUS", "VEHICLE_MOTION", "WHEEL_SPEEDS")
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


def require_contract(contract: Contract) -> None:
    """A one-line error unless ``contract`` (a DBC) holds what the plant sends and reads."""
    contract.require("plant-node", READS, WRITES)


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
        require_contract(self.contract)
        self.e2e = Profile2(plant.wire.e2e_backend)
        self.cell = TestCell(plant, scenario)
        self.oracle = OracleTracker(plant, scenario, steps_per_call=400)
        self.encoder = Encoder(self.contract, TX, self.e2e)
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
        self.cycle_ms = {n: self.contract.message(n).cycle_time_ms for n in TX}
        self.cmd_id = self.contract.message("VALVE_CMD").frame_id
        self.stats = PlantStats()
        self._frozen: dict[str, int] = {}
        self._errors_sent: set[int] = set()
        core.warm_up()

    @property
    def period_s(self) -> float:
        return self.scenario.period_ms / 1000.0

    def cycle_frames(self) -> list[can.Message]:
        """Frames of the current cycle, in send order, with the scenario's wire faults applied."""
        self.answered = False
        cell = self.cell
        t = cell.cycle_time
        self.oracle.update(t, float(cell.S[core.V]), float(cell.S[core.X]), cell.pedal_applied())
        names = frames_due(cell.k, self.scenario.period_ms, self.cycle_ms, final=cell.finished())
        if self.lockstep:
            names.append("SIM_TIME")
        out = []
        faults = cell.faults()
        for f in faults:
            if f.kind == "bus_error" and id(f) not in self._errors_sent:
                # the node's CAN controller reports a state change: one error frame, first in the cycle
                self._errors_sent.add(id(f))
                out.append(error_frame(f.conditions))
        for name in names:
            if name == "SIM_TIME":
                sig = {"SimTimeUs": int(round(t * 1e6))}
            else:
                sig = sensor_signals(cell, name, self.oracle)
            hit = [f for f in faults if f.kind in WIRE_FAULTS and _applies(f.message, name)]
            if any(f.kind == "frames_stopped" for f in hit):
                continue
            counter = None
            jump = any(f.kind == "counter_jump" for f in hit)
            if any(f.kind == "counter_frozen" for f in hit):
                # the counter stops: the first faulty frame repeats the last one sent
                counter = self._frozen.setdefault(name, (self.encoder.counter(name) - 1) & 0x0F)
            else:
                self._frozen.pop(name, None)
            if jump:
                counter = (self.encoder.counter(name) + 3) & 0x0F  # skips three values per frame
            msg = self.encoder.encode(name, sig, counter=counter)
            if jump:
                self.encoder.set_counter(name, counter + 1)
            if any(f.kind == "crc_corrupt" for f in hit):
                msg.data[0] ^= 0x5A
            if any(f.kind == "wrong_dlc" for f in hit):
                msg = can.Message(
                    arbitration_id=msg.arbitration_id, is_extended_id=False, data=msg.data[:-1], dlc=msg.dlc - 1
                )
            out.append(msg)
        return out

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
            return False
        if self.auth is not None:
            if self._pending is not None:
                self._count("unauthenticated_commands")  # its authenticator never came
            self._pending = (bytes(msg.data), dict(self.parser.values("VALVE_CMD")))
            return False
        self.stats.commands += 1
        self.answered = True
        self.cell.set_command(ValveCommand.from_signals(self.parser.values("VALVE_CMD")))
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
        self.cell.set_command(ValveCommand.from_signals(pending[1]))
        return True

    def close_cycle(self) -> None:
        had = self.cell.got_command
        self.cell.step()
        self.stats.cycles += 1
        if not had:
            self.stats.lost_commands += 1

    def finished(self) -> bool:
        return self.cell.finished()


SPIN_NS = 700_000  # real time: poll for the last 0.7 ms before each deadline
WIRE_FAULTS = ("frames_stopped", "crc_corrupt", "counter_frozen", "counter_jump", "wrong_dlc")


def _applies(target: str, name: str) -> bool:
    if target == "sensors":
        return name in SENSOR_FRAMES
    if target == "all":
        return name != "SIM_TIME"
    return target == name


def _send(bus: can.BusABC, node: PlantNode, frames: list[can.Message]) -> None:
    for m in frames:
        try:
            bus.send(m, timeout=0.05)
            node.stats.frames_sent += 1
            if not m.is_error_frame:
                node.stats.sent_by_id[m.arbitration_id] += 1
        except can.CanError as exc:  # a full queue or a bus error: counted, the loop goes on
            node.stats.send_errors += 1
            log.debug("send failed: %s", exc)


class NoController(RuntimeError):
    """Lock-step: no controller answered the first cycles."""


NO_CONTROLLER_CYCLES = 3  # lock-step: cycles without any answer, before the first one, that end the run


def run_lockstep(
    bus: can.BusABC,
    node: PlantNode,
    stop: threading.Event,
    progress: Callable[[PlantNode], None] | None = None,
) -> PlantStats:
    """Send a cycle, wait (at most ``lockstep_wait_ms``) for the controller's answer: its
    VALVE_CMD (and with authentication its VALVE_CMD_AUTH), applied ``command_latency_ms``
    into the cycle; then advance one period. An answer that fails its checks is a lost
    command; a bad frame from anyone else does not end the wait. Raises ``NoController``
    when not one answer came in the first ``NO_CONTROLLER_CYCLES`` cycles."""
    wait_s = node.plant.timing.lockstep_wait_ms / 1000.0
    latency = node.plant.timing.command_latency_ms / 1000.0
    unanswered = 0
    while not stop.is_set():
        frames = node.cycle_frames()
        _send(bus, node, frames)
        deadline = time.monotonic() + wait_s
        while not node.answered and not stop.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            msg = recv_counted(bus, min(remaining, 0.1), node.stats)
            if msg is None:
                continue
            if msg.arbitration_id == node.cmd_id:
                node.cell.advance(latency)
            node.command_received(msg, int(round(node.cell.cycle_time * 1e9)))
        if not node.answered and not stop.is_set() and node.stats.commands == 0 and not node.stats.rejected_commands:
            unanswered += 1
            if unanswered == 1:
                log.warning("lock-step: no VALVE_CMD within %.1f s; waiting for a controller (abs-node run --clock sim) on this bus", wait_s)
            if unanswered >= NO_CONTROLLER_CYCLES:
                raise NoController(
                    f"no controller on the bus: not one VALVE_CMD in {unanswered} lock-step cycles "
                    f"({unanswered * wait_s:.0f} s); start abs-node with --clock sim on the same bus first, "
                    "or run the plant with --realtime"
                )
        if progress:
            progress(node)
        if node.finished():
            break
        node.close_cycle()
    return node.stats


def run_realtime(
    bus: can.BusABC,
    node: PlantNode,
    stop: threading.Event,
    progress: Callable[[PlantNode], None] | None = None,
) -> PlantStats:
    period_ns = int(round(node.period_s * 1e9))
    t0 = time.monotonic_ns()
    next_deadline = t0
    first = True
    while not stop.is_set():
        now = time.monotonic_ns()
        if now >= next_deadline:
            late_us = (now - next_deadline) / 1000.0
            if late_us > 0.2 * period_ns / 1000.0:
                node.stats.late_cycles += 1
                node.stats.worst_lateness_us = max(node.stats.worst_lateness_us, late_us)
            if not first:
                node.close_cycle()
            first = False
            if node.finished():
                break
            _send(bus, node, node.cycle_frames())
            if progress:
                progress(node)
            next_deadline += period_ns
            continue
        remaining = next_deadline - now
        # sleep in recv until shortly before the deadline, then poll: a timed wake-up is
        # late by up to a millisecond on a loaded machine, a poll is not
        msg = recv_counted(bus, (remaining - SPIN_NS) / 1e9 if remaining > SPIN_NS else 0.0, node.stats)
        if msg is None:
            continue
        now = time.monotonic_ns()
        if msg.arbitration_id == node.cmd_id:
            node.cell.advance_to((now - t0) / 1e9)
        node.command_received(msg, now)
    return node.stats
