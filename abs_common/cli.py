"""Helpers every command-line tool of the project shares: one spelling of each
option across ``abs-node``, ``plant-node`` and ``abs-testcell``."""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import threading
from pathlib import Path
from typing import Any

from .errors import UserError


def version() -> str:
    """The installed distribution's version (the source tree's when not installed)."""
    try:
        from importlib.metadata import PackageNotFoundError, version as dist_version

        return dist_version("abs-testcell")
    except PackageNotFoundError:
        from . import __version__

        return __version__


def setup_logging(verbosity: int) -> None:
    level = logging.WARNING - 10 * verbosity
    logging.basicConfig(level=max(logging.DEBUG, level), format="%(name)s: %(levelname)s: %(message)s")


def add_common_arguments(p: argparse.ArgumentParser, top: bool = True) -> None:
    """``-v`` (before or after the subcommand) and, on the top-level parser, ``--version``."""
    # on a subcommand the default is SUPPRESS, so that it does not reset a -v given before it
    p.add_argument(
        "-v", "--verbose", action="count", default=0 if top else argparse.SUPPRESS, help="more log output (-vv: debug)"
    )
    if top:
        p.add_argument("--version", action="version", version=f"%(prog)s {version()}")


def subcommand(sub: argparse._SubParsersAction, name: str, **kw: Any) -> argparse.ArgumentParser:
    """A subcommand parser that also takes ``-v``."""
    p = sub.add_parser(name, **kw)
    add_common_arguments(p, top=False)
    return p


def _int_in(text: str, what: str, lo: int, hi: int | None = None) -> int:
    """An option's whole number within [lo, hi]; ``argparse``'s one-line error otherwise."""
    span = f"{lo}..{hi}" if hi is not None else f">= {lo}"
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what} {span}, got {text!r}") from None
    if v < lo or (hi is not None and v > hi):
        raise argparse.ArgumentTypeError(f"expected {what} {span}, got {v}")
    return v


def nonnegative(what: str) -> Any:
    """An option type: a finite number >= 0 (``what`` names it in the one-line error)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not (0 <= v < float("inf")):
            raise argparse.ArgumentTypeError(f"expected {what} >= 0, got {text}")
        return v

    return parse


def parse_sched_fifo(text: str) -> int:
    return _int_in(text, "a priority", 1, 99)


def parse_cpu(text: str) -> int:
    return _int_in(text, "a CPU number", 0)


def add_realtime_arguments(
    p: argparse.ArgumentParser,
    default_priority: int,
    cpu_help: str = "pin the loop to this CPU",
    cpu_type: Any = parse_cpu,
    cpu_metavar: str = "N",
) -> None:
    """``--sched-fifo [PRIO]``, ``--cpu N``, ``--lock-memory``: the same on every command."""
    g = p.add_argument_group("real time")
    g.add_argument(
        "--sched-fifo", nargs="?", const=default_priority, type=parse_sched_fifo, metavar="PRIO",
        help=f"run the loop with SCHED_FIFO at this priority (default {default_priority}), where permitted",
    )
    g.add_argument("--cpu", type=cpu_type, metavar=cpu_metavar, help=cpu_help)
    g.add_argument("--lock-memory", action="store_true", help="lock the process memory (mlockall)")


def realtime_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The ``realtime:`` config section the real-time flags ask for ({} if none given)."""
    rt: dict[str, Any] = {}
    if args.sched_fifo is not None:
        rt.update(sched_fifo=True, priority=args.sched_fifo)
    if args.cpu is not None:
        rt["cpu"] = args.cpu
    if args.lock_memory:
        rt["lock_memory"] = True
    return rt


def realtime_flags_given(args: argparse.Namespace) -> list[str]:
    return [f for f, v in (("--sched-fifo", args.sched_fifo), ("--cpu", args.cpu), ("--lock-memory", args.lock_memory or None)) if v is not None]


def listing_subcommand(sub: argparse._SubParsersAction, name: str, help: str, folder: Any, cls: Any, width: int) -> None:
    """A subcommand that lists the YAML files of ``folder()`` (presets, scenarios): each
    file's name and the ``description`` of the config ``cls`` it loads as."""

    def _do(args: argparse.Namespace) -> int:
        from . import config as cfgmod

        for path in sorted(folder().glob("*.yaml")):
            print(f"{path.stem:<{width}} {cfgmod.load(cls, path).description}")
        return 0

    subcommand(sub, name, help=help).set_defaults(func=_do)


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM, so loops end cleanly instead of being killed."""
    stop = threading.Event()

    def handler(signum: int, frame: Any) -> None:  # noqa: ARG001
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def mark_ready(path: str | None, text: str = "") -> None:
    """Write the ready file (atomically) that tells an orchestrator the node listens."""
    if not path:
        return
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(text + "\n", encoding="utf-8")
    os.replace(tmp, p)


def write_summary(path: str | None, summary: dict[str, Any]) -> None:
    """A node's end-of-run counters as JSON (``--summary FILE``), for the orchestrator
    that checks the run; written atomically."""
    if not path:
        return
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        os.replace(tmp, p)
    except OSError as exc:
        raise UserError(f"--summary {path}: cannot write: {exc.strerror or exc}", 1) from None


def output_dir(path: str | Path, option: str = "--out") -> Path:
    """``path`` as a writable directory (created if missing), or a one-line error."""
    p = Path(path)
    for parent in [p, *p.parents]:
        if parent.exists():
            if not parent.is_dir():
                what = "is a file" if parent == p else f"{parent} is a file"
                raise UserError(f"{option} {path}: {what}, expected a directory")
            break
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot create: {exc.strerror or exc}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise UserError(f"{option} {path}: not writable")
    return p


def build_parser(prog: str, description: str | None, modules: tuple[Any, ...]) -> argparse.ArgumentParser:
    """The parser of one of the project's commands: ``-v``, ``--version`` and one
    subcommand per module (each module has ``add_subparser(sub)``), as cantools does."""
    p = argparse.ArgumentParser(prog=prog, description=description)
    add_common_arguments(p)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in modules:
        mod.add_subparser(sub)
    return p


def main_of(prog: str, description: str | None, modules: tuple[Any, ...], argv: list[str] | None = None) -> None:
    """Parse, set up logging, run the subcommand; errors are one line (``run_cli``)."""
    from .errors import run_cli

    def _main(av: list[str] | None) -> int:
        args = build_parser(prog, description, modules).parse_args(av)
        setup_logging(args.verbose)
        return int(args.func(args) or 0)

    run_cli(_main, argv)


def command(prog: str, description: str | None, modules: tuple[Any, ...]) -> tuple[Any, Any]:
    """``(main, build_parser)`` of one of the project's commands (its console script)."""

    def main(argv: list[str] | None = None) -> None:
        main_of(prog, description, modules, argv)

    def parser() -> argparse.ArgumentParser:
        return build_parser(prog, description, modules)

    return main, parser
