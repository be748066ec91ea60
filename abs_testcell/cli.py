"""abs-testcell: closed-loop test-cell experiments, reports and comparisons."""

from __future__ import annotations

import argparse

from abs_common.cli import add_common_arguments, setup_logging
from abs_common.errors import run_cli

from .subcommands import compare, errsim, report, run, scenarios


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="abs-testcell", description=__doc__)
    add_common_arguments(p)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in (run, report, compare, scenarios, errsim):
        mod.add_subparser(sub)
    return p


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    return int(args.func(args) or 0)


def main(argv: list[str] | None = None) -> None:
    run_cli(_main, argv)


if __name__ == "__main__":
    main()
