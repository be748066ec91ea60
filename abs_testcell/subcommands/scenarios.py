"""abs-testcell scenarios: the scenario files and what each is for."""

from __future__ import annotations

import argparse

from abs_common.cli import listing_subcommand
from plant_node.config import Scenario, scenarios_dir


def add_subparser(sub: argparse._SubParsersAction) -> None:
    listing_subcommand(sub, "scenarios", "list the scenarios in configs/scenarios/", scenarios_dir, Scenario, 28)
