"""abs-node run: the controller on a live bus."""

from __future__ import annotations

import argparse
import sys

from abs_common import realtime
from abs_common.bus import add_bus_arguments, open_bus, spec_from_args
from abs_common.cli import add_realtime_arguments, mark_ready, realtime_overrides, stop_on_signals, subcommand, write_summary
from abs_common.config import ConfigError
from abs_common.sdnotify import Notifier

from .. import loop
from ..config import LAWS, load_abs
from ..node import AbsNode


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "run", help="run the controller on the bus")
    p.add_argument("--config", help="controller YAML (default: the shipped abs_node.yaml)")
    p.add_argument("--clock", choices=("wall", "sim"), help="override the config's clock")
    p.add_argument("--law", choices=LAWS, help="override the control law")
    p.add_argument("--ready-file", help="write this file once the bus is open")
    p.add_argument("--summary", metavar="FILE", help="write the run's counters as JSON at exit (frames sent per message, faults, deadlines)")
    p.add_argument("--quiet", action="store_true", help="no summary line at the end")
    add_realtime_arguments(p, default_priority=50)
    add_bus_arguments(p)
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    over: dict = {}
    if args.clock:
        over["clock"] = args.clock
    if args.law:
        over.setdefault("controller", {})["law"] = args.law
    rt = realtime_overrides(args)
    if rt:
        over["realtime"] = rt
    cfg = load_abs(args.config, over, "command line")
    node = AbsNode(cfg)
    if cfg.clock == "sim" and cfg.trigger != "WHEEL_SPEEDS":
        raise ConfigError("trigger: the sim clock steps on SIM_TIME; keep trigger WHEEL_SPEEDS")
    stop = stop_on_signals()
    bus, why = open_bus(spec_from_args(args).merged(cfg.bus.spec()), default_bitrate=node.contract.bitrate)
    try:
        rt_report = realtime.apply(cfg.realtime)
        mark_ready(args.ready_file, why)
        sd = Notifier()
        sd.ready(f"{cfg.controller.law} law on {why}; real time: {rt_report.line()}")
        st = loop.run(bus, node, stop, tick=sd.tick if sd.ping_ns else None)
        sd.stopping()
    finally:
        bus.shutdown()
    tm = node.timing
    write_summary(args.summary, {
        "node": "abs-node",
        "law": cfg.controller.law,
        "kv_dt": node.kv_dt,  # the gain the law runs with (resolved from kv_dt: optimal)
        "clock": cfg.clock,
        "bus": why,
        "cycles": st.cycles,
        "watchdog_steps": st.watchdog_steps,
        "state": node.sup.state,
        "fault": node.sup.fault if node.sup.state == "FAULT" else None,
        "faults_seen": dict(node.sup.faults_seen),
        "late_cycles": tm.late_cycles,
        "worst_lateness_us": tm.worst_lateness_us,
        "max_cycle_us": tm.max_cycle_us,
        "frames_rejected": node.parser.rejected(),
        "foreign_frames": node.foreign_frames,
        "send_errors": st.send_errors,
        "receive_errors": st.receive_errors,
        "sent": node.contract.by_name(st.sent_by_id),
        "realtime": rt_report.line(),
    })
    if not args.quiet:
        gain = f" (kv*dt {node.kv_dt:.4g})" if node.kv_dt is not None else ""
        print(
            f"abs-node: {cfg.controller.law} law{gain}, {cfg.clock} clock on {why}; {st.cycles} cycles "
            f"on trigger frames and {st.watchdog_steps} watchdog steps, state {node.sup.state}"
            f"{' ' + node.sup.fault if node.sup.state == 'FAULT' else ''}, "
            f"max cycle {tm.max_cycle_us:.0f} us, {tm.late_cycles} late, "
            f"{node.parser.rejected()} frames rejected, {node.foreign_frames} foreign frames with our IDs, {st.send_errors} send errors, {st.receive_errors} receive errors; real time: {rt_report.line()}",
            file=sys.stderr,
        )
    return 0
