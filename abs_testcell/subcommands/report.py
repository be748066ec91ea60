"""abs-testcell report: metrics and plots of any recorded log of the test cell or the car.

The log is checked first, as every run checks its own: its alive counters must be
continuous (no frame lost), the plant's truth frames must be there. A log that
fails gets one ``error:`` line, exit 1, and a report marked invalid.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from abs_common.cli import output_dir, subcommand
from abs_common.dbc import load_contract
from abs_common.logs import guess_contract
from abs_common.errors import UserError
from plant_node.config import load_scenario


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "report", help="report.json, report.png and a table from a CAN log")
    p.add_argument("log", help="log file in any format python-can reads")
    p.add_argument("--out", help="output directory (default: next to the log)")
    p.add_argument("--period-ms", type=float, default=5.0, help="control period of the run (to count frames lost in long gaps; default 5)")
    p.add_argument("--dbc", help="the DBC the log follows (default: the shipped one whose frames it carries: the test cell's or the car's)")
    p.add_argument("--no-plot", action="store_true")
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    from .. import report, verdict  # the plots and the runner's checks: only when it runs
    from ..runner import check_log

    if not args.period_ms > 0:
        raise UserError(f"--period-ms {args.period_ms}: expected a period > 0")
    if not Path(args.log).is_file():
        raise UserError(f"{args.log}: log file not found", 2)
    out = output_dir(args.out) if args.out else Path(args.log).parent
    contract = load_contract(args.dbc) if args.dbc else guess_contract(args.log)
    # every fault and lost command is accepted here (a log does not say what its scenario
    # expected); the wire faults of a run's scenario.yaml beside the log excuse their gaps
    codes = tuple(contract.message("ABS_STATUS").signals["FaultCode"].choices.values())
    windows: tuple = ()
    scen = Path(args.log).parent / "scenario.yaml"
    if scen.is_file():
        sc, _ = load_scenario(scen)
        windows = verdict.Expectations.of(sc, contract, realtime=False).windows
    expect = verdict.Expectations(faults=codes, windows=windows, command_loss=((0.0, float("inf")),))
    data, problems = check_log(Path(args.log), contract, expect, args.period_ms)
    if problems:
        report.write_invalid(out / "report.json", Path(args.log).name, "; ".join(problems), problems)
        print(f"error: {args.log}: {'; '.join(problems)}", file=sys.stderr)
        return 1
    metrics = report.compute(data)
    metrics["valid"] = True
    metrics["controller"] = report.controller_of(Path(args.log).parent)
    report.write_json(metrics, out / "report.json")
    if not args.no_plot:
        report.plot_or_note(data, out / "report.png", title=Path(args.log).name)
    print(report.table(metrics))
    return 0
