"""abs-testcell run: one scenario, controller against emulator, two processes on one bus."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from abs_common.bus import add_bus_arguments, spec_from_args
from abs_node.config import LAWS

from .. import report
from ..logdata import read_log
from ..runner import resolved_configs, run_scenario


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a scenario and write its log and report")
    p.add_argument("scenario", help="scenario YAML, or its name in configs/scenarios/")
    p.add_argument("--out", required=True, help="output directory (log, report.json, report.png, resolved configs)")
    p.add_argument("--realtime", action="store_true", help="real-time plant and controller (default: lock-step)")
    p.add_argument("--law", choices=LAWS, help="control law (default: the configs')")
    p.add_argument("--plant-config", help="plant YAML (default: configs/plant.yaml)")
    p.add_argument("--abs-config", help="controller YAML (default: configs/abs_node.yaml)")
    p.add_argument("--log-format", default="log", help="log file suffix python-can writes: log (candump, default), blf, asc, trc, csv, mf4, log.gz ...")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--sched-fifo", action="store_true", help="real time: both nodes with SCHED_FIFO (controller 50, plant 40), where permitted")
    p.add_argument("--pin", action="store_true", help="real time: controller on CPU 1, plant on CPU 0")
    add_bus_arguments(p)
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    out = Path(args.out)
    fmt = args.log_format.lstrip(".")
    resolved_configs(args.scenario, args.plant_config, args.abs_config, args.law)  # fail before anything starts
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
        rt_args=(
            (["--sched-fifo", "50"] if args.sched_fifo else []) + (["--cpu", "1"] if args.pin else []),
            (["--sched-fifo", "40"] if args.sched_fifo else []) + (["--cpu", "0"] if args.pin else []),
        ),
    )
    print(f"bus: {res.bus}; log: {res.log_path} ({res.wall_s:.1f} s wall)", file=sys.stderr)
    if not res.ok:
        print(f"error: {res.failure} (see {out}/*.stderr)", file=sys.stderr)
        return 1
    data = read_log(res.log_path)
    metrics = report.compute(data)
    metrics["scenario"] = args.scenario
    report.write_json(metrics, out / "report.json")
    if not args.no_plot:
        report.plot(data, out / "report.png", title=f"{args.scenario}")
    print(report.table(metrics))
    return 0
