"""abs-node: the ABS controller node (Tan & Tomizuka robust slip control)."""

from __future__ import annotations

import argparse

from abs_common.cli import add_common_arguments, setup_logging
from abs_common.errors import run_cli

from .subcommands import monitor, replay, run


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="abs-node", description=__doc__)
    add_common_arguments(p)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in (run, replay, monitor):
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
