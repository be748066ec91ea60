"""The paper's settings (kv*dt = 1.25, b3_hat 1.4, ga_hat 20 N m/ms, the law of Eq. 10b
on the drum's speed) on a ladder of plants from the paper's idealisation to the
emulator's test cell, one difference added per rung: which of them makes the paper's
gain fail? Fig. 5's stop (dry drum, target slip 0.1) on every rung, then the paper's three
drum experiments (Figs. 5-7) on its idealisation and on the test cell; in-process
lock-step; prints markdown tables (efficiency, slip RMS error) for the paper's gain and the
default design.

    .venv/bin/python scripts/paper_settings.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import yaml

from abs_common.logs import read_log
from abs_testcell import report
from abs_testcell.compare import summarise
from abs_testcell.inproc import run_inproc

PAPER = {  # the paper's controller: Eq. 10b as written, no prefilter ramp, no delay or filter
    "controller": {"kv_dt": 1.25, "b3_hat": 1.4, "ga_hat_nm_per_ms": 20.0, "beta_range": [0.2, 1.2],
                   "actuator": {"model": "integrator"}, "measurement_delay": 0.0, "slip_filter": 1.0,
                   "hold_stale": False, "wheel_edges_per_rev": 0, "rebuild_share": 0.0},
    "estimator": {"source": "drum"},
}
DESIGN = {"estimator": {"source": "drum"}}
IDEAL = "paper_ideal"  # the family member: Ga = ga/s (14 N m/ms), no lag, ideal sensors, no latency
LAG = {"hydraulics": {"lag_ms": 4.0}}
LADDER = [  # (label, plant preset, overrides on it)
    ("the paper's idealisation: Ga = ga/s, no lag, ideal sensors (paper_ideal)", IDEAL, {}),
    ("+ 2 ms from the sensor frame to the command taking effect (as latency_2ms)", IDEAL, {"timing": {"command_latency_ms": 2.0}}),
    ("+ a 4 ms solenoid lag (40 Hz), no latency", IDEAL, LAG),
    ("+ toothed-wheel speed sensors (48 teeth, both flanks)", IDEAL, {**LAG, "sensors": {"wheel_speed": {"model": "toothed"}}}),
    ("+ PWM solenoid valves with orifice flow (7-23 N m/ms): the test cell (drum)", "drum", {}),
]
FIGURES = [  # the paper's three drum experiments (their scenarios), on its idealisation and on the test cell
    ("Fig. 5: dry, target slip 0.1", "fig5_dry_slip010"),
    ("Fig. 6: wet, target slip 0.5", "fig6_wet_slip050"),
    ("Fig. 7: dry, target slip 0.1, 15 ms period", "fig7_dry_slip010_15ms"),
]


def run(scenario: str, preset: str, plant: dict, controller: dict, tmp: Path, name: str) -> dict:
    sc = yaml.safe_load(Path(__file__).resolve().parents[1].joinpath("configs", "scenarios", f"{scenario}.yaml").read_text())
    target = sc.pop("controller", {}).get("front", {}).get("target_slip", -0.1)
    sc["plant_preset"] = preset
    sc["plant"] = plant
    sc["controller"] = {**controller, "front": {"target_slip": target}, "rear": {"target_slip": target}}
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(sc))
    res = run_inproc(str(path), tmp / name)
    return summarise(report.compute(read_log(res.log_path)))


def _table(head: str, rows: list) -> None:
    f = lambda x, s="{:.3f}": "-" if x is None else s.format(x)  # noqa: E731
    print(f"| {head} | paper's gain: efficiency | slip RMS | default design: efficiency | slip RMS |")
    print("|---|---:|---:|---:|---:|")
    for label, a, b in rows:
        print(f"| {label} | {f(a['efficiency'])} | {f(a['slip_rms_error'], '{:.4f}')} | {f(b['efficiency'])} | {f(b['slip_rms_error'], '{:.4f}')} |")


def main() -> None:
    ladder, figures = [], []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for k, (label, preset, plant) in enumerate(LADDER):
            ladder.append((label, run("fig5_dry_slip010", preset, plant, PAPER, tmp, f"paper{k}"),
                           run("fig5_dry_slip010", preset, plant, DESIGN, tmp, f"design{k}")))
        for label, scen in FIGURES:
            for preset in (IDEAL, "drum"):
                figures.append((f"{label}, {preset}", run(scen, preset, {}, PAPER, tmp, f"p_{scen}_{preset}"),
                                run(scen, preset, {}, DESIGN, tmp, f"d_{scen}_{preset}")))
    _table("plant (Fig. 5's stop)", ladder)
    print()
    _table("experiment, plant", figures)


if __name__ == "__main__":
    main()
