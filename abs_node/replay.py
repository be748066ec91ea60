"""Offline replay: the controller's own code on the frames of a captured log.

Every frame of the log goes, in log order and with its logged time, through the
same ``AbsNode.feed``/``step`` the live node runs; the recomputed frames are
compared with the logged ones. A log recorded in lock-step (it holds SIM_TIME
frames) replays with the simulation clock and is reproduced bit for bit by the
configuration it was recorded with; a real-time log replays on its receive
timestamps, with the watchdog steps the live loop would have made.

Frames of another vehicle's DBC are translated first (``abs_node.signalmap``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator

import can

from abs_common import config as cfgmod
from abs_common.dbc import Contract
from abs_common.logs import LOCKSTEP_STEP_S
from abs_common.wire import Codec

from .config import AbsConfig
from .loop import Watchdog
from .node import AbsNode

SUFFIX = ("_F", "_R")  # the test cell's wheels (a contract's own: Contract.channels)


# Frames of another vehicle's DBC: abs_node.signalmap (ForeignMap) makes this project's frames
# from them before the replay; ``signal_map`` below takes any object with ``translate(msg)``
# and ``routes`` (frame IDs it reads).


# ------------------------------------------------------------------ replay


@dataclass
class Pair:
    t: float
    logged: bytes
    recomputed: bytes
    logged_u: tuple[float, ...]
    recomputed_u: tuple[float, ...]
    logged_mode: tuple[int, ...]
    recomputed_mode: tuple[int, ...]


@dataclass
class ReplayResult:
    clock: str
    frames: int = 0
    steps: int = 0
    watchdog_steps: int = 0
    time_backwards: int = 0
    gaps: int = 0  # pauses longer than 1 s
    error_frames: int = 0
    remote_frames: int = 0
    unknown_id: int = 0
    untranslated: int = 0
    rejected: int = 0
    read_error: str = ""
    logged_commands: int = 0
    recomputed_commands: int = 0
    goodbyes: int = 0  # passive commands the node sent as it stopped (after an ABS_STATUS SHUTDOWN): not compared
    t0: float | None = None  # time of the log's first frame; reported times are relative to it
    pairs: list[Pair] = field(default_factory=list)
    out_frames: list[tuple[float, int, bytes]] = field(default_factory=list)  # (time, id, data) recomputed

    def comparison(self, tolerance_pct: float) -> dict[str, Any]:
        if not self.pairs:
            return {"compared": 0, "agree": None}
        diffs = []
        first = None
        exact = True
        for p in self.pairs:
            d = max(abs(p.logged_u[i] - p.recomputed_u[i]) for i in range(2))
            if p.logged_mode != p.recomputed_mode:
                d = max(d, 200.0)  # a mode change counts as a full-scale difference
            diffs.append(d)
            exact = exact and p.logged == p.recomputed
            if first is None and d > tolerance_pct:
                first = p.t - (self.t0 or 0.0)
        rms = math.sqrt(sum(d * d for d in diffs) / len(diffs))
        return {
            "compared": len(self.pairs),
            "bit_exact": exact,
            "max_duty_difference_pct": round(max(diffs), 4),
            "rms_duty_difference_pct": round(rms, 4),
            "first_divergence_s": None if first is None else round(first, 6),
            "tolerance_pct": tolerance_pct,
            "agree": first is None,
        }


def _signed(sig: dict[str, float], sfx: str) -> float:
    """A wheel's signed valve duty in % (+ apply, - release) from a decoded VALVE_CMD: the
    test cell's apply and release duties, or the car's one signed duty."""
    if "Duty" + sfx in sig:
        return sig["Duty" + sfx]
    return sig["ApplyDuty" + sfx] - sig["ReleaseDuty" + sfx]


def replay(
    messages: Iterable[can.Message],
    cfg: AbsConfig,
    contract: Contract,
    signal_map: Any = None,
    sim_clock: bool | None = None,
    progress: Callable[[int], None] | None = None,
    status_frames: bool = True,
) -> ReplayResult:
    """Run the controller over ``messages``; ``sim_clock`` None: decide from the first frames.
    ``status_frames`` False recomputes only the valve commands (no report needs the rest)."""
    msgs = iter(messages)
    head: list[can.Message] = []
    if sim_clock is None:  # a lock-step log carries SIM_TIME frames from its first cycle on
        sim_id = contract.message("SIM_TIME").frame_id
        for m in msgs:
            head.append(m)
            if m.arbitration_id == sim_id or len(head) >= 200:
                break
        sim_clock = any(m.arbitration_id == sim_id for m in head)
    clock = "sim" if sim_clock else "wall"
    if cfg.clock != clock:
        cfg = cfgmod.override(cfg, {"clock": clock}, "replay")
    if cfg.security.authenticate_commands:  # a replay recomputes commands; it signs nothing
        cfg = cfgmod.override(cfg, {"security": {"authenticate_commands": False}}, "replay")
    node = AbsNode(cfg, contract)
    node.status_frames = status_frames
    res = ReplayResult(clock=clock)
    cmd = contract.message("VALVE_CMD")
    cmd_codec = Codec(cmd.cantools_message)
    sfxs = tuple(c.suffix for c in contract.channels)
    trig_id = contract.message(cfg.trigger).frame_id
    known = set(contract.by_id)
    rx_ids = {st.spec.frame_id for st in node.parser.states.values()}
    watchdog = Watchdog(int(round(cfg.dt * 1e9)))
    last_ns: int | None = None
    # pairing: each command answers the step before it (lock-step: one per SIM_TIME; real time:
    # one per trigger); logged and recomputed commands are paired in that order
    logged_q: list[tuple[float, bytes]] = []
    recomputed_q: list[can.Message] = []

    def chain() -> Iterator[can.Message]:
        yield from head
        yield from msgs

    # recomputed frames follow their trigger as a lock-step log's do (10 us apart), in real
    # time 1 us apart (the moment they would have been sent is not known)
    gap = LOCKSTEP_STEP_S if sim_clock else 1e-6

    def run_step(now: int, t: float) -> None:
        out = node.step(now)
        res.steps += 1
        for i, f in enumerate(out):
            res.out_frames.append((round(t + (i + 1) * gap, 6), f.arbitration_id, bytes(f.data)))
            if f.arbitration_id == cmd.frame_id:
                recomputed_q.append(f)

    def drain() -> None:
        while logged_q and recomputed_q:
            t, data = logged_q.pop(0)
            rf = recomputed_q.pop(0)
            ls = cmd_codec.decode(data)
            rs = cmd_codec.decode(rf.data)
            res.pairs.append(
                Pair(
                    t=t,
                    logged=data,
                    recomputed=bytes(rf.data),
                    logged_u=tuple(_signed(ls, x) for x in sfxs),
                    recomputed_u=tuple(_signed(rs, x) for x in sfxs),
                    logged_mode=tuple(int(ls["Mode" + x]) for x in sfxs),
                    recomputed_mode=tuple(int(rs["Mode" + x]) for x in sfxs),
                )
            )

    status_id = contract.message("ABS_STATUS").frame_id
    status_codec = Codec(contract.message("ABS_STATUS").cantools_message)
    shutdown = contract.choices("ABS_STATUS", "State").get("SHUTDOWN")
    goodbye_next = False
    for m in chain():
        res.frames += 1
        if res.t0 is None:
            res.t0 = m.timestamp
        if progress is not None and res.frames % 20000 == 0:
            progress(res.frames)
        if m.is_error_frame:
            res.error_frames += 1
            node.feed(m, last_ns or 0)
            continue
        if m.is_remote_frame:
            res.remote_frames += 1
            continue
        t_ns = int(round(m.timestamp * 1e9))
        if last_ns is not None and t_ns < last_ns:
            res.time_backwards += 1
            t_ns = last_ns  # time never runs backwards for the controller
        if last_ns is not None and t_ns - last_ns > 1_000_000_000:
            res.gaps += 1
        last_ns = t_ns
        if not sim_clock:  # the watchdog steps the live loop would have made (it wakes on time)
            while watchdog.due(t_ns):
                at = watchdog.at
                run_step(at, at / 1e9)
                res.watchdog_steps += 1
                watchdog.stepped(at)
        if m.arbitration_id == cmd.frame_id and signal_map is None:
            if len(m.data) == cmd.dlc:
                if goodbye_next:  # the node's last command as it stopped: no cycle's answer
                    res.goodbyes += 1
                    goodbye_next = False
                else:
                    logged_q.append((m.timestamp, bytes(m.data)))
                    res.logged_commands += 1
            drain()
            continue
        if m.arbitration_id == status_id and signal_map is None and len(m.data) == status_codec.length:
            if int(status_codec.decode(m.data)["State"]) == shutdown:
                goodbye_next = True
            continue
        feed = signal_map.translate(m) if signal_map is not None else [m]
        if signal_map is not None and not feed:
            if m.arbitration_id not in signal_map.routes:
                res.untranslated += 1
            continue
        if signal_map is None:
            if m.arbitration_id not in rx_ids:  # the plant's truth, the logged controller frames
                if m.arbitration_id not in known:
                    res.unknown_id += 1
                continue
        for f in feed:
            due = node.feed(f, t_ns)
            if due:
                run_step((node.sim_now_ns or 0) if sim_clock else t_ns, m.timestamp)
                if not sim_clock and f.arbitration_id == trig_id:
                    watchdog.trigger(t_ns)
                drain()
    res.recomputed_commands = sum(1 for f in res.out_frames if f[1] == cmd.frame_id)
    drain()
    res.rejected = node.parser.rejected()
    return res


def merged_log(
    original: Iterable[can.Message], recomputed: list[tuple[float, int, bytes]], abs_ids: set[int]
) -> Iterator[can.Message]:
    """The input frames with the logged controller frames replaced by the recomputed ones,
    in time order (both are in time order): what the replay's report is computed from."""
    k = 0
    n = len(recomputed)
    for m in original:
        while k < n and recomputed[k][0] <= m.timestamp:
            t, fid, data = recomputed[k]
            yield can.Message(timestamp=t, arbitration_id=fid, data=data, is_extended_id=False)
            k += 1
        if m.arbitration_id not in abs_ids:
            yield m
    for t, fid, data in recomputed[k:]:
        yield can.Message(timestamp=t, arbitration_id=fid, data=data, is_extended_id=False)


def load_map(path: str | None, contract: Contract, cfg: AbsConfig | None = None) -> Any:
    """The signal map at ``path`` (``abs_node.signalmap.ForeignMap``), None without one."""
    if not path:
        return None
    from .signalmap import load_foreign_map

    return load_foreign_map(path, contract, cfg)
