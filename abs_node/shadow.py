"""Shadow mode: the controller on a live foreign bus (a car's), computing what it would
command and recording it, without ever transmitting.

The bus is wrapped so that a send is impossible (``ListenOnlyBus``: refused and counted;
the loop has no send anyway). Every received frame gets its receive time at the microsecond
the record keeps (``input.log``, candump format), made strictly later than the frame before,
so that the offline replay of the record sees exactly what the shadow saw. The frames go
through the signal map's streaming translator (``ForeignMap.live``: the offline rules frame
by frame, no capture gaps bridged) and this project's frames it makes go to the same
``abs_node.replay.replay`` an offline replay runs, on their receive times: the node steps
on each trigger, and the watchdog steps when a later frame shows they were due, or, when
the bus is quiet, when the wall clock (in the frames' time base) has passed them: a
receive timeout yields a clock tick, a frame no map reads, stamped with the time up to
which the bus is known to have been silent.

Cycles the map and the foreign DBC do not give are measured first over a warm-up (default
2 s of the bus's traffic, ``warmup.log``, not fed to the node), by the offline rule. On
stop: ``shadow.log`` (the node's input frames and the computed controller frames, as a
replay's ``replay.log``), ``shadow.json``, ``map.yaml`` (the map resolved: the DBC's
absolute path, every cycle and timeout used: ``abs-node replay DIR/input.log --map
DIR/map.yaml --gaps live`` recomputes the same commands bit for bit) and the foreign
report (``report.json``/``.md``/``.png``).

Listen-only at the CAN controller (no acknowledge bits either) is a link setting on
SocketCAN: ``ip link set can0 type can bitrate 500000 listen-only on`` (link down first).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import yaml

from abs_common import config as cfgmod
from abs_common.bus import recv_counted
from abs_common.candump import CandumpWriter
from abs_common.dbc import Contract
from abs_common.errors import UserError

from .config import AbsConfig
from .foreign_report import (
    ForeignRun,
    account,
    build_report,
    node_config,
    summary_line,
    write_markdown,
    write_png,
)
from .replay import ReplayResult, merged_log, replay
from .signalmap import ForeignMap, Trace

log = logging.getLogger(__name__)

RECV_S = 0.005  # the longest wait for a frame; the watchdog is looked at after each
TICK_MARGIN_S = 0.002  # a tick stays this far behind the moment the bus was seen empty
TICK_ID = 0x1FFFFFFF  # the clock tick's (extended) ID: no map or DBC of the project reads it
WARMUP_MAX = 5.0  # the warm-up waits at most this many times --warmup for every source's cycle


class ListenOnlyBus:
    """A bus that receives and never transmits: ``send`` is refused (and counted)."""

    def __init__(self, bus: can.BusABC) -> None:
        self._bus = bus
        self.refused = 0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self._bus.recv(timeout=timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.refused += 1
        raise can.CanOperationError("shadow mode: this node never transmits")

    def send_periodic(self, *args: Any, **kw: Any) -> None:
        self.send(args[0] if args else None)  # type: ignore[arg-type]

    def shutdown(self) -> None:
        self._bus.shutdown()


@dataclass
class ShadowStats:
    received: int = 0
    warmup_frames: int = 0
    fed: int = 0
    ticks: int = 0
    moved: int = 0  # receive times moved forward (by microseconds) to keep the record in time order
    receive_errors: int = 0
    warmup_span_s: float = 0.0
    stopped_by: str = ""


@dataclass
class ShadowRun:
    fmap: ForeignMap
    cfg: AbsConfig  # the node's, for the foreign bus's timing
    res: ReplayResult
    stats: ShadowStats
    refused: int
    cycles: dict[str, dict] = field(default_factory=dict)
    report: dict[str, Any] | None = None
    last_frame_t: float | None = None
    trace: Trace | None = None


class _Receiver:
    """Frames off the bus, their times at the record's microsecond and strictly increasing;
    None on a receive timeout, with ``tick`` the time (in the frames' time base) up to which
    the bus was silent, or None."""

    END = can.Message(arbitration_id=0)

    def __init__(self, bus: ListenOnlyBus, stop: threading.Event, end: float | None, stats: ShadowStats) -> None:
        self.bus, self.stop, self.end, self.stats = bus, stop, end, stats
        self.floor = float("-inf")
        self.skew: float | None = None  # the least (wall clock - receive time) seen: the frames' clock against ours
        self.tick: float | None = None

    def next(self) -> can.Message | None:
        if self.stop.is_set():
            self.stats.stopped_by = self.stats.stopped_by or "signal"
            return self.END
        if self.end is not None and time.monotonic() >= self.end:
            self.stats.stopped_by = "duration"
            return self.END
        start = time.time()
        m = recv_counted(self.bus, RECV_S, self.stats)
        now = time.time()
        self.tick = None
        if m is None:
            if self.skew is not None and now >= start + RECV_S:
                t = float(f"{start + RECV_S - TICK_MARGIN_S - self.skew:f}")
                if t > self.floor:
                    self.floor = self.tick = t
            return None
        ts = float(f"{m.timestamp or now:f}")
        self.skew = min(self.skew, now - ts) if self.skew is not None else now - ts
        if ts <= self.floor:
            ts = float(f"{self.floor + 1e-6:f}")
            self.stats.moved += 1
        self.floor = ts
        m.timestamp = ts
        self.stats.received += 1
        return m


def _warm_up(rx: _Receiver, fmap: ForeignMap, warmup_s: float, out: Path) -> dict[str, float | None]:
    """The cycles neither the map nor the DBC gives, measured over ``warmup_s`` of traffic
    (longer, up to WARMUP_MAX times, until every such source has one); recorded, not fed."""
    missing = [n for n, s in fmap.sources.items() if s.cycle_ms is None]
    if not missing:
        return {}
    frames: list[can.Message] = []
    writer = CandumpWriter(str(out / "warmup.log"))
    cycles: dict[str, float | None] = {}
    next_check = warmup_s
    try:
        while True:
            m = rx.next()
            if m is rx.END:
                break
            if m is None:
                continue
            writer.on_message_received(m)
            frames.append(m)
            span = m.timestamp - frames[0].timestamp
            if span < next_check:
                continue
            next_check = span + max(0.25, warmup_s / 4)
            cycles = fmap.measured_cycles(frames)
            if all(cycles.get(n) for n in missing) or span >= WARMUP_MAX * max(warmup_s, 1.0):
                break
    finally:
        writer.stop()
    rx.stats.warmup_frames = len(frames)
    rx.stats.warmup_span_s = round(frames[-1].timestamp - frames[0].timestamp, 3) if frames else 0.0
    cycles = fmap.measured_cycles(frames) if frames else {}
    trig = fmap.sources[fmap.trigger]
    if trig.cycle_ms is None and not cycles.get(fmap.trigger):
        n = sum(1 for m in frames if m.arbitration_id == trig.msg.frame_id and not m.is_extended_id)
        raise UserError(f"shadow: no frame of the trigger {fmap.trigger} (id 0x{trig.msg.frame_id:X}) could be timed in the warm-up: "
                        f"{len(frames)} frames received in {rx.stats.warmup_span_s:g} s, {n} of the trigger", 1)
    bad = [n for n in missing if not cycles.get(n)]
    if bad:
        raise UserError(f"shadow: no cycle measured for {', '.join(bad)} in {rx.stats.warmup_span_s:g} s of the bus's traffic "
                        f"({len(frames)} frames): give sources.{bad[0]}.cycle_ms in the map", 1)
    for n in missing:
        if cycles[n] is not None and cycles[n] < 1e-3:
            log.warning("%s: a cycle of %.2f ms measured over the warm-up: the frames came in bursts; give sources.%s.cycle_ms in the map",
                        n, cycles[n] * 1e3, n)
    return cycles


def run_shadow(bus: ListenOnlyBus, fmap: ForeignMap, cfg: AbsConfig, contract: Contract, out: Path,
               stop: threading.Event, duration: float | None = None, warmup_s: float = 2.0) -> ShadowRun:
    """Listen until ``stop`` (or ``duration`` s), compute, record; never transmit."""
    stats = ShadowStats()
    end = time.monotonic() + duration if duration else None
    rx = _Receiver(bus, stop, end, stats)
    fmap.channel = None  # a live bus is the one channel listened to (-c); the map's log channel names none of it
    given_timeout = {n: s.timeout_ms is not None for n, s in fmap.sources.items()}
    cycles = _warm_up(rx, fmap, warmup_s, out)
    live = fmap.live(cycles)
    ncfg = node_config(cfg, fmap)
    writer = CandumpWriter(str(out / "input.log"))
    last: list[float] = []

    def frames() -> Iterator[can.Message]:
        while True:
            m = rx.next()
            if m is rx.END:
                return
            if m is None:
                if rx.tick is not None:  # the wall clock: due watchdog steps run (replay's rule)
                    stats.ticks += 1
                    yield can.Message(timestamp=rx.tick, arbitration_id=TICK_ID, is_extended_id=True, data=b"")
                continue
            writer.on_message_received(m)
            stats.fed += 1
            last[:] = [m.timestamp]
            yield from live.feed(m)

    try:
        res = replay(frames(), ncfg, contract, None, sim_clock=False, status_frames=True)
    finally:
        writer.stop()
    res.unknown_id -= stats.ticks
    account(res, live.trace)
    run = ShadowRun(fmap, ncfg, res, stats, bus.refused, last_frame_t=last[0] if last else None, trace=live.trace)
    for n, s in fmap.sources.items():
        run.cycles[n] = {"cycle_ms": s.cycle_ms,
                         "cycle_from": {"measured": f"measured over the warm-up ({stats.warmup_span_s:g} s)"}.get(s.cycle_from, s.cycle_from),
                         "timeout_ms": s.timeout_ms, "timeout_from": "map" if given_timeout[n] else "5 cycles (at least cycle + 20 ms)"}
    if fmap.sources[fmap.trigger].ok_t and res.steps:
        fmap.find_gaps(live.trace)
        run.report = build_report(ForeignRun(fmap, live.trace, ncfg, res, live.frames, False), contract)
        run.report["log"] = str(out / "input.log")
        run.report["title"] = f"Shadow run on a live bus ({out / 'input.log'})"
    _write(run, live.frames, contract, out)
    return run


def resolved_map(fmap: ForeignMap) -> dict[str, Any]:
    """The map as the shadow used it: the DBC's absolute path, no channel (the record is of
    one bus), gaps live, every source's cycle and timeout written out."""
    raw = dict(cfgmod.read_yaml(fmap.path))
    raw["dbc"] = str((fmap.path.parent / str(raw["dbc"])).resolve())
    raw.pop("channel", None)
    raw["gaps"] = "live"
    srcs = dict(raw.get("sources") or {})
    for n, s in fmap.sources.items():
        d = dict(srcs.get(n) or {})
        if s.cycle_ms is not None:
            d["cycle_ms"] = s.cycle_ms
        if s.timeout_ms is not None:
            d["timeout_ms"] = s.timeout_ms
        srcs[n] = d
    raw["sources"] = srcs
    return raw


def _write(run: ShadowRun, made: list[can.Message], contract: Contract, out: Path) -> None:
    abs_ids = {m.frame_id for m in contract.sent_by("ABS")}
    w = CandumpWriter(str(out / "shadow.log"))
    try:
        for m in merged_log(iter(made), run.res.out_frames, abs_ids):
            w.on_message_received(m)
    finally:
        w.stop()
    (out / "map.yaml").write_text("# written by abs-node shadow: the map as it ran (replay DIR/input.log with it, --gaps live)\n"
                                  + yaml.safe_dump(resolved_map(run.fmap), sort_keys=False), encoding="utf-8")
    if run.report is not None:
        slim = {k: v for k, v in run.report.items() if k != "series"}
        (out / "report.json").write_text(json.dumps(slim, indent=1) + "\n", encoding="utf-8")
        write_markdown(run.report, out / "report.md")
        write_png(run.report, ForeignRun(run.fmap, run.trace, run.cfg, run.res, made, False), out / "report.png")
    (out / "shadow.json").write_text(json.dumps(summary(run), indent=1) + "\n", encoding="utf-8")


def summary(run: ShadowRun) -> dict[str, Any]:
    res, st = run.res, run.stats
    return {
        "frames": {"received": st.received, "warmup": st.warmup_frames, "fed": st.fed,
                   "times_moved_forward": st.moved, "receive_errors": st.receive_errors},
        "steps": res.steps,
        "watchdog_steps": res.watchdog_steps,
        "clock_ticks": st.ticks,
        "commands_computed": res.recomputed_commands,
        "sent": 0,
        "send_attempts_refused": run.refused,
        "stopped_by": st.stopped_by,
        "last_frame_t": run.last_frame_t,
        "period_ms": run.cfg.period_ms,
        "node_timeout_ms": round(run.cfg.wire.timeout_cycles * run.cfg.period_ms, 1),
        "warmup_s": st.warmup_span_s,
        "sources": run.cycles,
        "resolved_map": "map.yaml",
        "report": summary_line(run.report) if run.report is not None else None,
    }
