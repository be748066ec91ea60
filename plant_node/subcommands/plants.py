"""plant-node plants: the members of the plant family (configs/plants/), for
``plant_preset:`` in a scenario or a campaign."""

from __future__ import annotations

import argparse

from abs_common import config as cfgmod
from abs_common.cli import subcommand

from ..config import PlantConfig, plants_dir


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "plants", help="list the plant family (presets for plant_preset:)")
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    for path in sorted(plants_dir().glob("*.yaml")):
        cfg = cfgmod.load(PlantConfig, path)
        print(f"{path.stem:<16} {cfg.description}")
    return 0
