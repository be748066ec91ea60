"""Is a run's log a complete and honest record? The checks every run makes on itself.

A run's figures are printed only when all of these hold; otherwise the run fails
(exit 1) with one line that says why, and its report is marked invalid:

- the log is complete: every frame a node sent is in it. Exact where the nodes
  report what they sent (``--summary``): the log's count per message against the
  sender's; always from the E2E alive counters, which must count up by one from
  the first frame (counter 0) to the last, per message. A gap is frames missing;
  a repeat, or a counter that runs backwards, is frames from a second sender (two
  test cells on one bus). The scenario's own wire faults (stopped frames, frozen
  or jumping counters) are excused inside their time window;
- the run measured something: the plant's truth frames are there, and the
  controller left INIT;
- the controller latched only the faults the scenario declares
  (``expect_faults``);
- the plant applied the controller's commands: none rejected by its checks, no
  cycle without one (outside a ``command_loss`` fault);
- in real time, no deadline was missed (controller late cycles, plant late
  cycles), unless ``max_late`` allows some.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import can
import numpy as np

from abs_common.dbc import Contract

from abs_common.logs import LogData

WIRE_FAULTS = ("frames_stopped", "counter_frozen", "counter_jump")  # the faults that change counter sequences
MARGIN_S = 0.05  # a fault window is widened by this on each side (a cycle's frames straddle its edge)


@dataclass
class CounterTrack:
    """Alive-counter continuity per message, fed frame by frame while the log is read."""

    contract: Contract
    last: dict[int, tuple[int, float]] = field(default_factory=dict)  # id -> (counter, time)
    first: dict[int, tuple[int, float]] = field(default_factory=dict)
    counts: Counter = field(default_factory=Counter)  # frames per message name
    gaps: list[tuple[str, float, float, int]] = field(default_factory=list)  # (name, t_before, t_after, missing)
    repeats: list[tuple[str, float]] = field(default_factory=list)  # (name, t)
    t_first_plant: float | None = None

    def feed(self, msg: can.Message, period_ms: float) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        spec = self.contract.by_id.get(msg.arbitration_id)
        if spec is None or len(msg.data) < 2:
            return
        self.counts[spec.name] += 1
        if self.t_first_plant is None and "PLANT" in spec.senders:
            self.t_first_plant = msg.timestamp
        c = msg.data[1] & 0x0F
        prev = self.last.get(msg.arbitration_id)
        self.last[msg.arbitration_id] = (c, msg.timestamp)
        if prev is None:
            self.first[msg.arbitration_id] = (c, msg.timestamp)
            return
        delta = (c - prev[0]) & 0x0F
        if delta == 1:
            return
        if delta == 0:
            self.repeats.append((spec.name, msg.timestamp))
            return
        # a gap of delta - 1 frames, or 16 more for each full wrap the elapsed time says
        cycle_s = spec.effective_cycle_ms(period_ms) / 1000.0
        by_time = round((msg.timestamp - prev[1]) / cycle_s) - 1 if cycle_s > 0 else delta - 1
        missing = delta - 1 + 16 * max(0, round((by_time - (delta - 1)) / 16))
        self.gaps.append((spec.name, prev[1], msg.timestamp, missing))


def track(messages: Iterable[can.Message], tracker: CounterTrack, period_ms: float) -> Iterator[can.Message]:
    """Pass ``messages`` through, feeding ``tracker`` on the way (one read of the log)."""
    for m in messages:
        tracker.feed(m, period_ms)
        yield m


@dataclass(frozen=True)
class Expectations:
    """What a run may show without being wrong, from its scenario and the options."""

    faults: tuple[str, ...] = ()  # controller fault codes the scenario declares
    windows: tuple[tuple[str, float, float], ...] = ()  # (message, t0, t1): counter faults injected (s from the start)
    command_loss: tuple[tuple[float, float], ...] = ()  # windows in which the plant ignores commands
    realtime: bool = False
    max_late: int = 0  # real time: late cycles tolerated (controller and plant each)

    @classmethod
    def of(cls, scenario: Any, contract: Contract, realtime: bool, extra_faults: Iterable[str] = (), max_late: int = 0) -> "Expectations":
        windows = []
        loss = []
        end = float(scenario.duration_s) + 1.0
        for f in scenario.faults:
            t0 = float(f.at_s)
            t1 = t0 + float(f.duration_s) if f.duration_s is not None else end
            if f.kind in WIRE_FAULTS:
                if f.message == "sensors":
                    names: Iterable[str] = contract.sensor_messages()
                elif f.message == "all":
                    names = [m.name for m in contract.sent_by("PLANT") if m.name != "SIM_TIME"]
                else:
                    names = [f.message]
                windows += [(n, t0, t1) for n in names]
            elif f.kind == "command_loss":
                loss.append((t0, t1))
        return cls(
            faults=tuple(scenario.expect_faults) + tuple(extra_faults),
            windows=tuple(windows),
            command_loss=tuple(loss),
            realtime=realtime,
            max_late=max_late,
        )

    def excused(self, name: str, t0: float, t1: float) -> bool:
        return any(n == name and t0 <= b + MARGIN_S and t1 >= a - MARGIN_S for n, a, b in self.windows)


def read_summary(path: Path) -> dict[str, Any] | None:
    """A node's ``--summary`` file, or None where it wrote none (it did not end cleanly)."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _missing_text(missing: Counter) -> str:
    total = sum(missing.values())
    parts = ", ".join(f"{n} {k}" for n, k in missing.most_common())
    return f"incomplete log: {total} frame{'s' if total != 1 else ''} missing ({parts})"


def check(
    data: LogData,
    tracker: CounterTrack,
    contract: Contract,
    expect: Expectations,
    sent: dict[str, dict[str, int]] | None = None,
    plant: dict[str, Any] | None = None,
) -> list[str]:
    """The problems of a run, each a short sentence; empty when the run is valid.

    ``sent``: frames each node reports it sent, per message (sender -> name -> count);
    ``plant``: the plant's summary (commands rejected, cycles without one, late cycles)."""
    problems: list[str] = []
    t0 = tracker.t_first_plant if tracker.t_first_plant is not None else 0.0
    # ---- completeness: the senders' own counts where they reported them (exact), else the
    # alive counters; a counter that repeats says a second sender, whose frames make the
    # counter gaps of that message meaningless
    foreign = Counter(name for name, t in tracker.repeats if not expect.excused(name, t - t0, t - t0))
    missing: Counter = Counter()
    for name, ta, tb, k in tracker.gaps:
        if name not in foreign and not expect.excused(name, ta - t0, tb - t0):
            missing[name] += k
    for fid, (c, t) in tracker.first.items():
        name = contract.by_id[fid].name
        if c != 0 and name not in foreign and not expect.excused(name, 0.0, t - t0):
            missing[name] += c  # the sender starts at 0: frames before the first in the log are missing
    for per_msg in (sent or {}).values():
        for name, n in per_msg.items():
            logged = tracker.counts.get(name, 0)
            if logged > n:
                foreign[name] = max(foreign.get(name, 0), logged - n)
            missing.pop(name, None)
            if logged < n:
                missing[name] = n - logged  # exact: what the sender put on the bus and the log lacks
    if missing:
        problems.append(_missing_text(missing))
    if foreign:
        parts = ", ".join(f"{n} {k}" for n, k in foreign.most_common())
        problems.append(f"the log holds frames of a second sender ({parts}): another test cell or node on this bus?")
    # ---- something was measured
    if not data.has("PLANT_TRUTH"):
        problems.append("no PLANT_TRUTH frames in the log: the plant measured nothing")
        return problems
    status = data.series.get("ABS_STATUS")
    if status is None or not len(status):
        problems.append("no ABS_STATUS frames in the log: the controller did not run")
        return problems
    states = status.get("State")
    st = contract.choices("ABS_STATUS", "State")
    if not np.any(np.isin(states, [st["READY"], st["ACTIVE"], st["FAULT"]])):
        problems.append(f"the controller never left INIT ({_rejected_text(data)})")
    # ---- faults
    names = contract.message("ABS_STATUS").signals["FaultCode"].choices
    codes = status.get("FaultCode").astype(int)
    ws = data.series.get("WHEEL_SPEEDS")
    if ws is not None and len(ws):  # after the plant's last frame a timeout is the end of the run, not a finding
        codes = codes[status.t <= ws.t[-1]]
    seen = []
    for code in dict.fromkeys(int(c) for c in codes[codes > 0]):
        name = names.get(code, str(code))
        if name not in expect.faults:
            k = int(np.nonzero(codes == code)[0][0])  # (codes is a prefix of the status rows)
            seen.append(f"{name} at {status.t[k]:.3f} s")
    if seen:
        declared = ", ".join(expect.faults) or "none"
        problems.append(f"the controller latched a fault the scenario does not expect: {', '.join(seen)} (expect_faults: {declared})")
    # ---- the plant applied the commands
    if plant is not None:
        rej = int(plant.get("rejected_commands", 0))
        if rej:
            extra = plant.get("extra") or {}
            why = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in sorted(extra.items()) if v)
            problems.append(
                f"the plant rejected {rej} of {rej + int(plant.get('commands', 0))} valve commands"
                + (f" ({why})" if why else " (E2E checks)")
            )
    truth = data["PLANT_TRUTH"]
    lost = int(truth.get("LostCommands")[-1])
    if plant is not None:
        lost = max(lost, int(plant.get("lost_commands", 0)))
    if lost and not expect.command_loss:
        allowed = expect.max_late if expect.realtime else 0
        if lost > allowed:
            problems.append(
                f"{lost} plant cycle{'s' if lost != 1 else ''} without a valid valve command"
                + (" (allowed: %d, --max-late)" % allowed if allowed else "")
            )
    # ---- deadlines (real time)
    if expect.realtime:
        tm = data.series.get("ABS_TIMING")
        if tm is not None and len(tm):
            late = int(tm.get("LateCycles")[-1])
            if late > expect.max_late:
                problems.append(
                    f"{late} late controller cycles (worst {tm.get('WorstLateness')[-1]:.0f} us; allowed {expect.max_late}: --max-late)"
                )
        if plant is not None and int(plant.get("late_cycles", 0)) > expect.max_late:
            problems.append(
                f"{plant['late_cycles']} late plant cycles (worst {plant.get('worst_lateness_us', 0):.0f} us; "
                f"allowed {expect.max_late}: --max-late; --sched-fifo helps)"
            )
    return problems


def _rejected_text(data: LogData) -> str:
    st = data.stats
    bad = {"wrong DLC": st.bad_dlc, "bad CRC": st.bad_crc, "unknown ID": st.unknown_id}
    parts = ", ".join(f"{v} with {k}" for k, v in bad.items() if v)
    return f"frames in the log: {parts}" if parts else "did its inputs reach it?"
