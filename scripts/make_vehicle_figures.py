"""The car's (Fig. 8) figures and table for the README, from fresh lock-step runs.

    .venv/bin/python scripts/make_vehicle_figures.py [--out docs]

Runs the vehicle scenarios (in-process lock-step: the same frames and logs as two
processes on a bus) with the paper's fixed target slip and with the peak seeker, and
split mu with four independent channels, with rear select-low and without ABS; plots
Fig. 8 and the split-mu comparison from the runs' own logs; writes docs/img/fig8_*.png,
docs/img/vehicle_split_mu.png, docs/vehicle.md and docs/vehicle.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from abs_common.logs import read_log
from abs_testcell import report
from abs_testcell.inproc import run_inproc

SEEK = {"controller": {"peak_seeking": {"enabled": True}}}
SELECT_LOW = {"controller": {"rear_select_low": True}}
RUNS = [  # (scenario, label, controller overrides)
    ("fig8_wet_concrete_35mph", "fixed target 0.1 (the paper)", None),
    ("fig8_wet_concrete_35mph", "peak seeker", SEEK),
    ("vehicle_dry_asphalt", "fixed target 0.1", None),
    ("vehicle_dry_asphalt", "peak seeker", SEEK),
    ("vehicle_mu_jump_high_low", "fixed target 0.1", None),
    ("vehicle_mu_jump_high_low", "peak seeker", SEEK),
    ("vehicle_mu_jump_low_high", "fixed target 0.1", None),
    ("vehicle_mu_jump_low_high", "peak seeker", SEEK),
    ("vehicle_split_mu", "four channels", None),
    ("vehicle_split_mu", "rear select-low", SELECT_LOW),
    ("vehicle_split_mu", "no ABS", {"controller": {"law": "none"}}),
    ("vehicle_no_abs_wet", "no ABS", None),
]


def _f(x, fmt="{:.3f}"):  # noqa: ANN001, ANN202
    return "-" if x is None else fmt.format(x)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs")
    a = ap.parse_args()
    out = Path(a.out)
    (out / "img").mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp())
    rows, split = [], {}
    for k, (scen, label, ov) in enumerate(RUNS):
        res = run_inproc(scen, work / f"{k}_{scen}", abs_overrides=ov)
        data = read_log(res.log_path, res.node.contract)
        m = report.compute(data)
        r, w, veh = m["run"], m["wheels"], m.get("vehicle", {})
        rows.append({
            "scenario": scen, "controller": label, "efficiency": r.get("efficiency"), "efficiency_full": r.get("efficiency_full"),
            "stopping_distance_m": r.get("stopping_distance_m"), "locks": [x["lock_events"] for x in w.values()],
            "slip_rms_error": [x.get("slip_rms_error") for x in w.values()], "peak_yaw_rate_deg_s": veh.get("peak_yaw_rate_deg_s"),
            "heading_change_deg": veh.get("heading_change_deg"),
            "estimate_max_error_mps": (m.get("speed_estimate") or {}).get("max_abs_error_mps"),
        })
        print(scen, label, r.get("efficiency"), file=sys.stderr)
        if scen == "fig8_wet_concrete_35mph" and ov is None:
            report.plot(data, out / "img" / "fig8_wet_concrete_35mph.png", "Fig. 8: the car on wet concrete from 35 mph, four channels")
        if scen == "vehicle_split_mu":
            split[label] = (data, r)
        if scen == "vehicle_no_abs_wet":
            report.plot(data, out / "img" / "fig8_no_abs.png", "the car on wet concrete, no ABS")
    _plot_split(split, out / "img" / "vehicle_split_mu.png")
    (out / "vehicle.json").write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    lines = ["| scenario | controller | efficiency (window) | full stop | stopping distance | locks FL FR RL RR | slip RMS error FL FR RL RR | peak yaw rate | heading change |",
             "|---|---|---:|---:|---:|---|---|---:|---:|"]
    for x in rows:
        rms = " ".join(_f(e, "{:.3f}") for e in x["slip_rms_error"])
        lines.append(f"| `{x['scenario']}` | {x['controller']} | {_f(x['efficiency'])} | {_f(x['efficiency_full'])} | "
                     f"{_f(x['stopping_distance_m'], '{:.2f} m')} | {' '.join(str(n) for n in x['locks'])} | {rms} | "
                     f"{_f(x['peak_yaw_rate_deg_s'], '{:+.1f} deg/s')} | {_f(x['heading_change_deg'], '{:+.1f} deg')} |")
    (out / "vehicle.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    return 0


def _plot_split(runs: dict, path: Path) -> None:
    """Split mu (left dry asphalt, right wet concrete): speed, yaw rate and heading of the
    car with four independent channels, with rear select-low and without ABS."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    colors = {"four channels": "tab:blue", "rear select-low": "tab:green", "no ABS": "tab:red"}
    for label, (data, r) in runs.items():
        tr = data["PLANT_TRUTH"]
        b = np.nonzero(tr.get("Phase") == data.contract.choices("PLANT_TRUTH", "Phase")["BRAKING"])[0]
        t0 = tr.t[b[0]] if len(b) else tr.t[0]
        t = tr.t - t0
        yaw = tr.get("YawRateTrue")
        heading = np.concatenate([[0.0], np.cumsum(0.5 * (yaw[1:] + yaw[:-1]) * np.diff(tr.t))])
        heading -= np.interp(0.0, t, heading)
        lab = f"{label}: stop {r.get('stopping_distance_m', 0):.1f} m"
        ax[0].plot(t, tr.get("VehSpeedTrue"), color=colors.get(label), lw=1.2, label=lab)
        ax[1].plot(t, yaw, color=colors.get(label), lw=1.2, label=label)
        ax[2].plot(t, heading, color=colors.get(label), lw=1.2, label=label)
    ax[0].set_ylabel("speed [m/s]")
    ax[1].set_ylabel("yaw rate [deg/s]\n(+ left: the dry side)")
    ax[2].set_ylabel("heading change [deg]")
    ax[2].set_xlabel("time from pedal application [s]")
    ax[2].set_xlim(-0.2, 3.0)
    for x in ax:
        x.grid(True, alpha=0.3)
        x.legend(loc="upper right", fontsize=8)
    fig.suptitle("split mu (left dry asphalt, right wet concrete) from 35 mph, steering held straight", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
