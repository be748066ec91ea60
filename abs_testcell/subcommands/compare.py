"""abs-testcell compare: every control law over the scenario set, one table and a plot."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from abs_common.cli import output_dir, subcommand
from abs_common.bus import add_bus_arguments, spec_from_args
from abs_common.errors import UserError
from abs_node.config import CONTROL_LAWS as LAWS


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "compare", help="run every control law over a scenario set")
    p.add_argument("--out", required=True, help="output directory (compare.md, compare.json, compare.png, one run per directory)")
    p.add_argument("--scenarios", nargs="+", help="scenario names or files (default: the comparison set of abs_testcell.compare)")
    p.add_argument("--laws", nargs="+", choices=LAWS, default=list(LAWS))
    p.add_argument("--bus", action="store_true", help="run each as two processes on the bus (default: in-process lock-step, same frames)")
    add_bus_arguments(p)
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    from ..compare import DEFAULT_SCENARIOS, run_compare  # the plant and the plots: only when it runs
    from ..runner import resolved_configs, run_scenario

    spec = spec_from_args(args)
    args.scenarios = args.scenarios or list(DEFAULT_SCENARIOS)
    output_dir(args.out)
    for sc in args.scenarios:
        resolved_configs(sc, None, None, None)  # every scenario valid before the first run

    def on_bus(sc: str, out: Path, law: str) -> Path:
        res = run_scenario(sc, out, bus=spec, law=law)
        if not res.ok:
            raise UserError(f"{sc} with {law}: {res.failure}", 1)
        return res.log_path

    doc = run_compare(
        args.out, tuple(args.scenarios), tuple(args.laws), on_bus if args.bus else None, progress=lambda s: print(s, file=sys.stderr)
    )
    print((Path(args.out) / "compare.md").read_text(encoding="utf-8"))
    _ = doc
    return 0
