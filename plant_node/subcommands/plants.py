"""plant-node plants: the members of the plant family (configs/plants/), for
``plant_preset:`` in a scenario or a campaign."""

from __future__ import annotations

import argparse

from abs_common.cli import listing_subcommand

from ..config import PlantConfig, plants_dir


def add_subparser(sub: argparse._SubParsersAction) -> None:
    listing_subcommand(sub, "plants", "list the plant family (presets for plant_preset:)", plants_dir, PlantConfig, 16)
