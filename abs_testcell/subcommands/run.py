"""abs-testcell run: one scenario, controller against emulator, two processes on one bus."""

from __future__ import annotations

import argparse
import sys

from abs_common.bus import add_bus_arguments, spec_from_args
from abs_common.cli import add_realtime_arguments, output_dir, parse_cpu, realtime_flags_given, subcommand
from abs_common.errors import UserError
from abs_node.config import LAWS


def _cpus(text: str) -> tuple[int, int | None]:
    a, _, b = text.partition(",")
    return parse_cpu(a), (parse_cpu(b) if b else None)


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "run", help="run a scenario and write its log and report")
    p.add_argument("scenario", help="scenario YAML, or its name among the shipped scenarios (abs-testcell scenarios)")
    p.add_argument("--out", required=True, help="output directory (log, report.json, report.png, resolved configs)")
    p.add_argument("--realtime", action="store_true", help="real-time plant and controller (default: lock-step)")
    p.add_argument("--law", choices=LAWS, help="control law (default: the configs')")
    p.add_argument("--plant-config", help="plant YAML (default: the shipped plant.yaml)")
    p.add_argument("--abs-config", help="controller YAML (default: the shipped abs_node.yaml)")
    p.add_argument("--log-format", default="log", help="log file suffix python-can writes: log (candump, default), blf, asc, trc, csv, mf4, log.gz ...")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--expect-fault", action="append", default=[], metavar="CODE", help="a controller fault code the run may latch besides the scenario's expect_faults (repeatable)")
    p.add_argument("--max-late", type=int, default=0, metavar="N", help="real time: late cycles (controller, plant) and plant cycles without a command the run may have (default 0)")
    add_realtime_arguments(
        p, default_priority=50, cpu_type=_cpus, cpu_metavar="N[,M]",
        cpu_help="real time: the controller on CPU N, the plant on CPU M (default: another CPU)",
    )
    add_bus_arguments(p)
    p.set_defaults(func=_do)


def _rt_args(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """The nodes' real-time flags: the controller at PRIO, the plant 10 below it."""
    ctrl: list[str] = []
    plant: list[str] = []
    if args.sched_fifo is not None:
        ctrl += ["--sched-fifo", str(args.sched_fifo)]
        plant += ["--sched-fifo", str(max(1, args.sched_fifo - 10))]
    if args.cpu is not None:
        c, pl = args.cpu
        ctrl += ["--cpu", str(c)]
        plant += ["--cpu", str(pl if pl is not None else (0 if c != 0 else 1))]
    if args.lock_memory:
        ctrl.append("--lock-memory")
    return ctrl, plant


def _do(args: argparse.Namespace) -> int:
    from .. import report  # the runner, the plant and the plots: only when it runs
    from ..recorder import check_format
    from ..runner import resolved_configs, run_scenario

    fmt = check_format(args.log_format)
    flags = realtime_flags_given(args)
    if flags and not args.realtime:
        raise UserError(f"{', '.join(flags)}: real-time options need --realtime (lock-step runs as fast as it can)")
    if args.max_late < 0:
        raise UserError(f"--max-late {args.max_late}: expected 0 or more")
    resolved_configs(args.scenario, args.plant_config, args.abs_config, args.law)  # fail before anything starts
    out = output_dir(args.out)
    print(f"abs-testcell: {args.scenario} ({'real time' if args.realtime else 'lock-step'}) -> {out}", file=sys.stderr)
    res = run_scenario(
        args.scenario,
        out,
        realtime=args.realtime,
        bus=spec_from_args(args),
        log_name=f"run.{fmt}",
        law=args.law,
        plant_config=args.plant_config,
        abs_config=args.abs_config,
        progress=sys.stderr,
        rt_args=_rt_args(args),
        expect_faults=tuple(args.expect_fault),
        max_late=args.max_late,
    )
    print(f"bus: {res.bus}; log: {res.log_path} ({res.wall_s:.1f} s wall)", file=sys.stderr)
    if not res.ok:
        report.write_invalid(out / "report.json", args.scenario, res.failure, res.problems)
        hint = "" if res.problems else f" (see {out}/*.stderr)"
        print(f"error: {res.failure}{hint}", file=sys.stderr)
        return 1
    metrics = report.compute(res.data)
    metrics["scenario"] = args.scenario
    metrics["valid"] = True
    metrics["controller"] = report.controller_of(out)
    report.write_json(metrics, out / "report.json")
    if not args.no_plot:
        report.plot_or_note(res.data, out / "report.png", title=f"{args.scenario}")
    print(report.table(metrics))
    return 0
