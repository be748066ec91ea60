"""The lock-step exchange in one process: the one copy of it.

Plant and controller exchange the frames they would put on the bus, in the order the
lock-step protocol fixes: the plant's frames of cycle k (closed by SIM_TIME) to the
controller, which steps on SIM_TIME; its answer to the plant, the VALVE_CMD applied
``command_latency_ms`` into the cycle; then the plant advances one period. The same
order as two processes on a bus, so the same log (a test checks the bytes).

Hooks let a caller stand between the two: ``to_node`` (each plant frame, as the
frames the controller receives instead, e.g. mutated), ``extra_to_node`` (frames a
third node sends after the cycle's), ``to_plant`` (the answer, as the frames the plant
receives), ``on_frame`` (every frame delivered, e.g. a recorder). An exception in
either node is raised as ``ExchangeError`` naming which.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import can

from abs_node.node import AbsNode
from plant_node.node import PlantNode

Frames = Iterable[can.Message]


class ExchangeError(Exception):
    """An exception inside one of the nodes; ``where`` names it, the cause is chained."""

    def __init__(self, where: str) -> None:
        super().__init__(where)
        self.where = where


class Lockstep:
    def __init__(
        self,
        plant: PlantNode,
        node: AbsNode,
        *,
        to_node: Callable[[can.Message], Frames] | None = None,
        extra_to_node: Callable[[int], Frames] | None = None,
        to_plant: Callable[[list[can.Message]], Frames] | None = None,
        on_frame: Callable[[can.Message], None] | None = None,
    ) -> None:
        self.plant, self.node = plant, node
        self.to_node, self.extra_to_node, self.to_plant, self.on_frame = to_node, extra_to_node, to_plant, on_frame
        self.latency_s = plant.plant.timing.command_latency_ms / 1000.0
        self.cycles = 0
        self.steps = 0
        self.frames = 0  # delivered, both directions

    def cycle(self) -> bool:
        """One cycle; False once the plant has finished (its last frames are delivered)."""
        plant, node, on_frame = self.plant, self.node, self.on_frame
        now = int(round(plant.cell.cycle_time * 1e9))
        final = plant.finished()  # these are the run's last frames (a stop within the latency closes its cycle first)
        answer: list[can.Message] = []
        try:
            for m0 in plant.cycle_frames():
                for m in (self.to_node(m0) if self.to_node else (m0,)):
                    self.frames += 1
                    if on_frame:
                        on_frame(m)
                    if node.feed(m, now):
                        answer += node.step(node.sim_now_ns or 0)
                        self.steps += 1
            if self.extra_to_node:
                for m in self.extra_to_node(self.cycles):
                    node.feed(m, now)
        except Exception as e:
            raise ExchangeError("controller") from e
        try:
            for m in (self.to_plant(answer) if self.to_plant else answer):
                self.frames += 1
                if on_frame:
                    on_frame(m)
                if m.arbitration_id == plant.cmd_id:
                    plant.cell.advance(self.latency_s)
                plant.command_received(m, now)
            if final:
                return False
            plant.close_cycle()
        except Exception as e:
            raise ExchangeError("plant") from e
        self.cycles += 1
        return True

    def run(self, max_frames: int | None = None) -> None:
        """Cycles until the plant has finished (or ``max_frames`` were delivered)."""
        while self.cycle():
            if max_frames is not None and self.frames >= max_frames:
                break

    def stop(self) -> list[can.Message]:
        """What the controller sends as it is stopped (its SHUTDOWN status and passive
        command), delivered as the last frames."""
        out = self.node.passive_frames()
        for m in out:
            if self.on_frame:
                self.on_frame(m)
        return out
