"""abs-node monitor: the node's live state from the bus, for a person at the rig."""

from __future__ import annotations

import argparse
import sys
import time

from abs_common.cli import subcommand
from abs_common.bus import add_bus_arguments, open_bus, spec_from_args
from abs_common.cli import stop_on_signals
from abs_common.dbc import load_contract
from abs_common.errors import UserError
from abs_common.wire import OK, Parser

WATCH = ("ABS_STATUS", "ABS_DIAG", "ABS_TIMING", "VALVE_CMD")


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "monitor", help="show the controller's live state from its frames")
    p.add_argument("--interval", type=float, default=0.2, help="refresh period, s")
    p.add_argument("--once", action="store_true", help="print one snapshot once every frame kind was seen, then exit")
    p.add_argument("--duration", type=float, help="stop after this many seconds (with --once: give up after it, default 10)")
    add_bus_arguments(p)
    p.set_defaults(func=_do)


def _fmt(c, p: Parser, rate: dict[str, float]) -> list[str]:  # noqa: ANN001
    st, dg, tm, cmd = (p.values(n) for n in WATCH)
    name = lambda m, s, v: c.choice_name(m, s, int(v))  # noqa: E731
    lines = []
    if st:
        lines.append(
            f"state {name('ABS_STATUS', 'State', st['State']):<8} fault {name('ABS_STATUS', 'FaultCode', st['FaultCode']):<24}"
            f" speed {st['VehSpeedEst']:7.3f} m/s"
        )
    sl = p.values("ABS_SLIP") if "ABS_SLIP" in c.messages else st  # the car's slips have a frame of their own
    for ch in c.channels:
        sfx = ch.suffix
        slip = f"{sl['Slip' + sfx]:+.3f}" if sl else "   -  "
        tgt = f"{dg['TargetSlip' + sfx]:+.3f}" if dg else "   -  "
        act = ("ACTIVE" if st.get("Active" + sfx) else "-") if st else "-"
        u = (cmd["Duty" + sfx] if "Duty" + sfx in cmd else cmd["ApplyDuty" + sfx] - cmd["ReleaseDuty" + sfx]) if cmd else 0.0
        duty = (f"{u:+6.1f} %" if cmd.get("Mode" + sfx) else "passive") if cmd else "-"
        lines.append(f"  {ch.name:<5} {act:<6} slip {slip} target {tgt} valve {duty}")
    if dg:
        lines.append(
            f"  bus {name('ABS_DIAG', 'BusState', dg.get('BusState', 0)):<13} estimate confidence {dg.get('EstConfidence', st.get('EstConfidence', 0)):3.0f} %"
            f"  law {name('ABS_DIAG', 'ControllerType', dg['ControllerType'])}  rejected frames {dg.get('RejectedFrames', st.get('RejectedFrames', 0)):.0f}"
        )
    if tm:
        lines.append(
            f"  deadlines: {tm['LateCycles']:.0f} late cycles, worst {tm['WorstLateness']:.0f} us, longest cycle {tm['MaxCycleTime']:.0f} us"
        )
    lines.append("  frames/s: " + "  ".join(f"{k} {v:.0f}" for k, v in rate.items()))
    return lines


def _do(args: argparse.Namespace) -> int:
    if not 0.01 <= args.interval <= 3600:
        raise UserError(f"--interval {args.interval:g}: expected 0.01 to 3600 s")
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration {args.duration:g}: expected a time > 0 s")
    c = load_contract()
    par = Parser(c, WATCH + (("ABS_SLIP",) if "ABS_SLIP" in c.messages else ()), timeout_cycles=20)
    stop = stop_on_signals()
    bus, why = open_bus(spec_from_args(args), default_bitrate=c.bitrate)
    tty = sys.stdout.isatty() and not args.once
    counts = {n: 0 for n in WATCH}
    t0 = last = time.monotonic()
    duration = 10.0 if (args.once and args.duration is None) else args.duration
    end = None if duration is None else t0 + duration
    print(f"abs-node monitor on {why}", file=sys.stderr)
    try:
        while not stop.is_set() and (end is None or time.monotonic() < end):
            m = bus.recv(timeout=args.interval)
            now = time.monotonic()
            if m is not None:
                r = par.feed(m, time.monotonic_ns())
                if r == OK:
                    name = c.by_id[m.arbitration_id].name
                    counts[name] += 1
            if args.once and all(counts.values()):
                rate = {k: v / max(1e-3, now - t0) for k, v in counts.items()}
                print("\n".join(_fmt(c, par, rate)))
                return 0
            if args.once and end is not None and now >= end - args.interval:
                missing = ", ".join(k for k, v in counts.items() if not v)
                print("\n".join(_fmt(c, par, {k: v / max(1e-3, now - t0) for k, v in counts.items()})))
                print(f"error: not seen within {duration:g} s: {missing} (frames rejected: {par.rejected()})", file=sys.stderr)
                return 1
            if now - last >= args.interval and not args.once:
                rate = {k: v / max(1e-3, now - last) for k, v in counts.items()}
                counts = dict.fromkeys(counts, 0)
                lines = _fmt(c, par, rate)
                if tty:
                    sys.stdout.write("\x1b[H\x1b[2J" + "\n".join(lines) + "\n")
                else:
                    sys.stdout.write(" | ".join(x.strip() for x in lines) + "\n")
                sys.stdout.flush()
                last = now
    finally:
        bus.shutdown()
    return 0 if not args.once else 1
