"""The paper's settings (kv*dt = 1.25, b3_hat 1.4, ga_hat 20 N m/ms, the law of Eq. 10b
on the drum's speed) on a ladder of plants from the paper's idealisation to the
emulator's test cell, one difference added per rung: which of them makes the paper's
gain fail? Fig. 5's stop (dry drum, target slip 0.1), in-process lock-step; prints a
markdown table (efficiency, slip RMS error) for the paper's gain and the default design.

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
                   "hold_stale": False, "wheel_edges_per_rev": 0},
    "estimator": {"source": "drum"},
}
DESIGN = {"estimator": {"source": "drum"}}
IDEAL = {"hydraulics": {"model": "rate", "apply_rate_nm_per_ms": 14.0, "release_rate_nm_per_ms": 14.0, "lag_ms": 0.0},
         "sensors": {"wheel_speed": {"model": "ideal"}, "accel": {"noise_g_rms": 0.0}, "pressure_noise_bar_rms": 0.0, "drum_noise_mps_rms": 0.0}}
LADDER = [
    ("the paper's idealisation: Ga = ga/s, no lag, ideal sensors (paper_ideal)", IDEAL),
    ("+ a 4 ms solenoid lag (40 Hz)", {**IDEAL, "hydraulics": {**IDEAL["hydraulics"], "lag_ms": 4.0}}),
    ("+ toothed-wheel speed sensors (48 teeth, both flanks)", {**IDEAL, "hydraulics": {**IDEAL["hydraulics"], "lag_ms": 4.0},
                                                              "sensors": {**IDEAL["sensors"], "wheel_speed": {"model": "toothed"}}}),
    ("+ PWM solenoid valves with orifice flow (7-23 N m/ms): the test cell (drum)", {}),
]


def run(plant: dict, controller: dict, tmp: Path, name: str) -> dict:
    sc = yaml.safe_load(Path(__file__).resolve().parents[1].joinpath("configs", "scenarios", "fig5_dry_slip010.yaml").read_text())
    sc.pop("controller", None)
    sc["plant"] = plant
    sc["controller"] = {**controller, "front": {"target_slip": -0.1}, "rear": {"target_slip": -0.1}}
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(sc))
    res = run_inproc(str(path), tmp / name)
    return summarise(report.compute(read_log(res.log_path)))


def main() -> None:
    rows = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for k, (label, plant) in enumerate(LADDER):
            a = run(plant, PAPER, tmp, f"paper{k}")
            b = run(plant, DESIGN, tmp, f"design{k}")
            rows.append((label, a, b))
    print("| plant | paper's gain: efficiency | slip RMS | default design: efficiency | slip RMS |")
    print("|---|---:|---:|---:|---:|")
    f = lambda x, s="{:.3f}": "-" if x is None else s.format(x)  # noqa: E731
    for label, a, b in rows:
        print(f"| {label} | {f(a['efficiency'])} | {f(a['slip_rms_error'], '{:.4f}')} | {f(b['efficiency'])} | {f(b['slip_rms_error'], '{:.4f}')} |")


if __name__ == "__main__":
    main()
