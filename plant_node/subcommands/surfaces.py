"""plant-node surfaces: the mu-slip presets with their peaks."""

from __future__ import annotations

import argparse

from abs_common.cli import subcommand

from ..tyre import PRESETS


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "surfaces", help="list the mu-slip surface presets")
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    print(f"{'name':<18} {'model':<14} {'peak slip':>9} {'peak mu':>8} {'mu at lock':>10}")
    for s in PRESETS.values():
        slip, mu = s.peak
        print(f"{s.name:<18} {s.model:<14} {slip:9.3f} {mu:8.3f} {s.mu(1.0):10.3f}")
    return 0
