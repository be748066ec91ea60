"""abs-node: the ABS controller node (Tan & Tomizuka robust slip control)."""

from __future__ import annotations

from abs_common.cli import build_parser as _build
from abs_common.cli import main_of

from .subcommands import monitor, replay, run

SUBCOMMANDS = (run, replay, monitor)


def build_parser():  # noqa: ANN201 - argparse.ArgumentParser
    return _build("abs-node", __doc__, SUBCOMMANDS)


def main(argv: list[str] | None = None) -> None:
    main_of("abs-node", __doc__, SUBCOMMANDS, argv)


if __name__ == "__main__":
    main()
