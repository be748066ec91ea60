"""The controller's process loop: receive, step, send; nothing else.

Wall clock: a step runs when the trigger frame (WHEEL_SPEEDS) arrives; if
it does not come within 1.5 periods of the last one, a watchdog step runs on
the deadline (every period) so that timeouts are detected and the passive
command goes out. Sim clock: a step runs when the cycle's SIM_TIME frame
arrives, with its time. Both measure the compute time of each cycle and its
lateness against ``deadline_ms`` after the trigger: on SocketCAN from the moment the
kernel received the trigger frame (its receive timestamp), so the time it waited in
the socket's receive queue counts; elsewhere from the moment the loop took it.

The CAN controller's state: SocketCAN (and the buses canerrsim's frames are injected
into) report it in error frames, decoded in SocketCAN's layout; other adapters' error
frames are only counted, and where python-can reports the adapter's state (``bus.state``)
it is polled: ``BusState.ERROR`` is bus-off, leaving it a restart.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from abs_common import errframes
from abs_common.bus import recv_counted, reports_bus_state, rx_timestamps_from_kernel, socketcan_error_frames

from .node import BUS_STATES, AbsNode

log = logging.getLogger(__name__)


@dataclass
class LoopStats:
    cycles: int = 0
    watchdog_steps: int = 0
    frames_in: int = 0
    frames_out: int = 0
    send_errors: int = 0
    receive_errors: int = 0
    compute_us: list[float] | None = None
    sent_by_id: Counter = field(default_factory=Counter)  # frames put on the bus, per arbitration ID
    # trigger frames' time in the receive queue (kernel timestamp to the loop taking them), SocketCAN
    queued_frames: int = 0
    queued_sum_us: float = 0.0
    queued_max_us: float = 0.0
    queued_over_1ms: int = 0
    queued_us: list[float] | None = None

    def queued(self, us: float) -> None:
        self.queued_frames += 1
        self.queued_sum_us += us
        if us > self.queued_max_us:
            self.queued_max_us = us
        if us > 1000.0:
            self.queued_over_1ms += 1
        if self.queued_us is not None:
            self.queued_us.append(us)


class Watchdog:
    """When the controller steps without a trigger frame (wall clock): 1.5 periods after
    the last trigger, then one period after each watchdog step, until a trigger comes.
    The one rule of the live loop and the replay (bit-exact replay depends on it)."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.at: int | None = None  # the next watchdog step, ns; None before the first trigger

    def trigger(self, t_ns: int) -> None:
        self.at = t_ns + self.period_ns + self.period_ns // 2

    def due(self, t_ns: int) -> bool:
        return self.at is not None and t_ns >= self.at

    def stepped(self, t_ns: int) -> None:
        self.at = t_ns + self.period_ns


def send_all(bus: can.BusABC, frames: list[can.Message], stats: LoopStats) -> bool:
    """Send the cycle's frames; False if any failed (counted, never blocks the loop)."""
    ok = True
    for m in frames:
        try:
            bus.send(m, timeout=0.002)
            stats.frames_out += 1
            stats.sent_by_id[m.arbitration_id] += 1
        except can.CanError as exc:  # full queue (ENOBUFS), bus-off, a closed bus
            stats.send_errors += 1
            ok = False
            log.debug("send failed: %s", exc)
    return ok


QUEUE_SANE_NS = 10_000_000_000  # a receive timestamp further back than this: the wall clock was stepped


def queued_ns(msg: can.Message, wall_ns: int) -> int:
    """How long ``msg`` waited between the kernel's receive timestamp (wall clock) and
    ``wall_ns``; 0 when the timestamp is missing or not believable (a clock step)."""
    ts = msg.timestamp
    if not ts:
        return 0
    q = wall_ns - int(ts * 1e9)
    return q if 0 < q < QUEUE_SANE_NS else 0


class BusStatePoll:
    """An adapter that is not SocketCAN, whose python-can bus reports its state
    (``bus.state``): polled every 100 ms; ``BusState.ERROR`` goes to the node as the
    SocketCAN bus-off error frame, leaving it as the restarted one (the node's one rule
    for both: BUS_OFF fault, then counters re-synchronised)."""

    EVERY_NS = 100_000_000

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.next_ns = 0
        self.error = False
        self.failed = False

    def poll(self, node: AbsNode, now_ns: int) -> bool:
        """True when the state changed (and was fed to the node)."""
        if self.failed or now_ns < self.next_ns:
            return False
        self.next_ns = now_ns + self.EVERY_NS
        try:
            state = self.bus.state
        except Exception as exc:  # an adapter that cannot say: stop asking
            self.failed = True
            log.warning("bus state: cannot read it from the adapter (%s); not polled again", exc)
            return False
        error = state is can.BusState.ERROR
        if error == self.error:
            return False
        self.error = error
        node.feed(errframes.error_frame(["BusOff"] if error else ["Restarted"]), now_ns)
        return True


def _uncoded(msg: can.Message) -> can.Message:
    """An error frame in another adapter's layout: counted, not decoded as SocketCAN's."""
    return can.Message(timestamp=msg.timestamp, arbitration_id=0, data=b"", is_error_frame=True,
                       is_extended_id=False, channel=msg.channel)


def run(
    bus: can.BusABC,
    node: AbsNode,
    stop: threading.Event,
    keep_times: bool = False,
    tick: Callable[[int], None] | None = None,
) -> LoopStats:
    """The process loop: receive, feed, step on the trigger (or the watchdog), send.
    ``tick(now_ns)``, if given, runs every iteration (the systemd watchdog ping)."""
    cfg = node.cfg
    deadline_ns = int(round(cfg.deadline_ms * 1e6))
    stats = LoopStats(compute_us=[] if keep_times else None)
    wall = cfg.clock == "wall"
    watchdog = Watchdog(int(round(cfg.dt * 1e9)))
    events = _Events(node)
    kernel_ts = wall and rx_timestamps_from_kernel(bus)
    if kernel_ts:
        stats.queued_us = [] if keep_times else None
    decode_errors = socketcan_error_frames(bus)
    state_poll = BusStatePoll(bus) if wall and reports_bus_state(bus) else None
    if state_poll is not None:
        log.info("bus state: polled from the adapter (python-can bus.state); its error frames are counted, not decoded")
    elif not decode_errors:
        log.warning("bus state: this interface reports no CAN controller state; error frames are counted, not decoded (no BUS_OFF)")
    while not stop.is_set():
        timeout = 0.1
        if wall and watchdog.at is not None:
            timeout = max(0.0, (watchdog.at - time.monotonic_ns()) / 1e9)
        msg = recv_counted(bus, timeout, stats)
        now = time.monotonic_ns()
        wall_now = time.time_ns() if kernel_ts and msg is not None else 0
        if tick is not None:
            tick(now)
        if state_poll is not None and state_poll.poll(node, now):
            events.check()
        if msg is not None:
            stats.frames_in += 1
            t0 = time.perf_counter_ns()
            if msg.is_error_frame and not decode_errors:
                msg = _uncoded(msg)
            if node.feed(msg, now):
                step_now = now if wall else (node.sim_now_ns or 0)
                frames = node.step(step_now)
                node.sent(send_all(bus, frames, stats))
                t1 = time.perf_counter_ns()
                compute_us = (t1 - t0) / 1000.0
                sent = time.monotonic_ns()
                # lateness against the wall clock means nothing in lock-step: only the wall clock has deadlines;
                # on SocketCAN it counts from the frame's arrival in the kernel (its time in the queue included)
                arrived = now
                if kernel_ts:
                    q = queued_ns(msg, wall_now)
                    stats.queued(q / 1000.0)
                    arrived = now - q
                lateness_us = (sent - arrived - deadline_ns) / 1000.0 if wall else -1.0
                node.timing.record(compute_us, lateness_us)
                stats.cycles += 1
                if stats.compute_us is not None:
                    stats.compute_us.append(compute_us)
                watchdog.trigger(now)
                events.check()
                continue
        # no trigger frame (silence, or only other frames such as error frames): the watchdog steps
        if wall and watchdog.due(now):
            frames = node.step(now)
            node.sent(send_all(bus, frames, stats))
            stats.watchdog_steps += 1
            watchdog.stepped(now)
            events.check()
    # leave the valves de-energised: base braking
    send_all(bus, node.passive_frames(), stats)
    if stats.queued_frames:
        log.info(
            "receive queue (kernel timestamps): %d trigger frames, mean %.0f us, max %.0f us, %d over 1 ms",
            stats.queued_frames, stats.queued_sum_us / stats.queued_frames, stats.queued_max_us, stats.queued_over_1ms,
        )
    return stats


class _Events:
    """Logs the node's state changes (supervisor state, fault code, CAN controller
    state) once each, for the journal of a service."""

    def __init__(self, node: AbsNode) -> None:
        self.node = node
        self.last = self._now()

    def _now(self) -> tuple[str, str, int]:
        n = self.node
        return n.sup.state, n.sup.fault, n.bus_state

    def check(self) -> None:
        cur = self._now()
        if cur == self.last:
            return
        (s0, f0, b0), (s1, f1, b1) = self.last, cur
        self.last = cur
        if b1 != b0:
            log.warning("CAN controller %s -> %s", BUS_STATES[b0], BUS_STATES[b1])
        if s1 == "FAULT" and (s0 != "FAULT" or f1 != f0):
            log.warning("FAULT %s: valves passive (base braking)", f1)
        elif s1 == "DEGRADED" and s0 != "DEGRADED":
            log.warning("DEGRADED %s: valves passive until the frames are back", f1)
        elif s0 != s1:
            (log.warning if s0 == "FAULT" else log.info)("state %s -> %s", s0, s1)
