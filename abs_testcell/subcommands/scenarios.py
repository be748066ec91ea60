"""abs-testcell scenarios: the scenario files and what each is for."""

from __future__ import annotations

import argparse

from abs_common.cli import subcommand
from abs_common import config as cfgmod
from plant_node.config import Scenario, scenarios_dir


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "scenarios", help="list the scenarios in configs/scenarios/")
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    for path in sorted(scenarios_dir().glob("*.yaml")):
        sc = cfgmod.load(Scenario, path)
        print(f"{path.stem:<28} {sc.description}")
    return 0
