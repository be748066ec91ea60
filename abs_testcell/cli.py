"""abs-testcell: closed-loop test-cell experiments, reports and comparisons."""

from __future__ import annotations

from abs_common.cli import build_parser as _build
from abs_common.cli import main_of

from .subcommands import compare, errsim, report, run, scenarios

SUBCOMMANDS = (run, report, compare, scenarios, errsim)


def build_parser():  # noqa: ANN201 - argparse.ArgumentParser
    return _build("abs-testcell", __doc__, SUBCOMMANDS)


def main(argv: list[str] | None = None) -> None:
    main_of("abs-testcell", __doc__, SUBCOMMANDS, argv)


if __name__ == "__main__":
    main()
