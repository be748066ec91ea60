"""abs-testcell report: metrics and plots of any recorded log."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import report
from ..logdata import read_log


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="report.json, report.png and a table from a CAN log")
    p.add_argument("log", help="log file in any format python-can reads")
    p.add_argument("--out", help="output directory (default: next to the log)")
    p.add_argument("--no-plot", action="store_true")
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    data = read_log(args.log)
    out = Path(args.out) if args.out else Path(args.log).parent
    out.mkdir(parents=True, exist_ok=True)
    metrics = report.compute(data)
    report.write_json(metrics, out / "report.json")
    if not args.no_plot:
        report.plot(data, out / "report.png", title=Path(args.log).name)
    print(report.table(metrics))
    return 0
