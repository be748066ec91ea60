"""plant-node: the brake test cell emulator on the bus."""

from __future__ import annotations

from abs_common.cli import build_parser as _build
from abs_common.cli import main_of

from .subcommands import run, surfaces

SUBCOMMANDS = (run, surfaces)


def build_parser():  # noqa: ANN201 - argparse.ArgumentParser
    return _build("plant-node", __doc__, SUBCOMMANDS)


def main(argv: list[str] | None = None) -> None:
    main_of("plant-node", __doc__, SUBCOMMANDS, argv)


if __name__ == "__main__":
    main()
