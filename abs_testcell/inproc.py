"""Lock-step without a bus: both nodes' own code in one process, frame for frame.

The plant's ``PlantNode`` and the controller's ``AbsNode`` exchange the same
encoded, E2E-protected frames they would put on the bus (``lockstep.Lockstep``),
and the same ``Recorder`` writes them, so the log equals the one a bus run records
(a test checks this). It runs tens of
times faster than real time and serves the comparison and fast tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from abs_common import config as cfgmod
from abs_common.dbc import load_contract
from abs_node.config import AbsConfig
from abs_node.node import AbsNode
from plant_node.config import PlantConfig
from plant_node.node import PlantNode

from .lockstep import Lockstep
from .recorder import Recorder
from .runner import resolved_configs


@dataclass
class InprocResult:
    log_path: Path
    cycles: int
    plant: PlantNode
    node: AbsNode


def run_inproc(
    scenario_name: str,
    out_dir: str | Path,
    *,
    law: str | None = None,
    plant_config: str | None = None,
    abs_config: str | None = None,
    log_name: str = "run.log",
    abs_overrides: dict | None = None,
    plant_overrides: dict | None = None,
) -> InprocResult:
    scenario, spath, plant_raw, abs_raw = resolved_configs(scenario_name, plant_config, abs_config, law)
    if abs_overrides:
        abs_raw = cfgmod.deep_merge(abs_raw, abs_overrides)
    if plant_overrides:
        plant_raw = cfgmod.deep_merge(plant_raw, plant_overrides)
    abs_raw["clock"] = "sim"
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "plant.yaml").write_text(yaml.safe_dump(plant_raw, sort_keys=False), encoding="utf-8")
    (out / "abs_node.yaml").write_text(yaml.safe_dump(abs_raw, sort_keys=False), encoding="utf-8")
    plant_cfg = cfgmod.build(PlantConfig, plant_raw, f"{spath}: plant")
    abs_cfg = cfgmod.build(AbsConfig, abs_raw, f"{spath}: controller")
    contract = load_contract(plant_cfg.dbc)
    plant = PlantNode(plant_cfg, scenario, lockstep=True, contract=contract)
    node = AbsNode(abs_cfg, contract)
    log_path = out / log_name
    rec = Recorder(log_path, contract, lockstep=True)
    ex = Lockstep(plant, node, on_frame=rec.on_message_received)
    try:
        ex.run()
        ex.stop()  # what abs-node sends when it is stopped
    finally:
        rec.stop()
    return InprocResult(log_path, plant.stats.cycles, plant, node)
