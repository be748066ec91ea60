"""The emulator's loops on a bus, in its two timing modes; the node they drive is
I/O-free (``node.py``).

- ``run_realtime``: absolute deadlines on the monotonic clock; a command is
  applied at the moment it arrives (the physics is advanced to that instant
  first); deadline misses and the worst lateness are counted;
- ``run_lockstep``: send cycle k, wait (bounded, wall time) for the controller's
  answer, apply it ``command_latency_ms`` into the cycle, advance one period. A
  command that does not come in time is a lost command, exactly as in real time.
  Same config and seed give the same frames in the same order.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable

import can

from abs_common.bus import recv_counted

from .node import PlantNode, PlantStats

log = logging.getLogger(__name__)

SPIN_NS = 700_000  # real time: poll for the last 0.7 ms before each deadline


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
        # the run ends after the cycle whose frames went out finished (their final flag): a
        # stop within the command latency closes its cycle first, so its final frames are sent
        final = node.finished()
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
        if final:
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
                _send(bus, node, node.cycle_frames())  # the run's last frames: every message, the truth at the end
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
