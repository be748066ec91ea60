"""Every control law over a scenario set: one table (markdown and JSON) and a plot.

Each run is a lock-step closed loop (in-process by default, over the bus
with ``bus=True``), reported from its own log by the same report code.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import numpy as np

from abs_node.config import CONTROL_LAWS as LAWS

from . import report
from .inproc import run_inproc
from abs_common.logs import read_log

DEFAULT_SCENARIOS = (
    "dry_peak",
    "wet_peak",
    "dry_peak_15ms",
    "mu_jump_dry_to_wet",
    "split_mu",
    "valve_gain_beta02",
    "valve_gain_beta12",
)
COLUMNS = ("efficiency", "slip_rms_error", "duty_tv_per_s", "pressure_tv_bar_per_s", "lock_events")


def _wheel_mean(metrics: dict[str, Any], key: str) -> float | None:
    vals = [w.get(key) for w in metrics.get("wheels", {}).values()]
    vals = [v for v in vals if v is not None]
    if not vals:
        return None
    return float(np.sum(vals)) if key == "lock_events" else float(np.mean(vals))


def summarise(metrics: dict[str, Any]) -> dict[str, Any]:
    return {
        "efficiency": metrics.get("run", {}).get("efficiency"),
        "efficiency_full": metrics.get("run", {}).get("efficiency_full"),
        "slip_rms_error": _wheel_mean(metrics, "slip_rms_error"),
        "duty_tv_per_s": _wheel_mean(metrics, "duty_tv_per_s"),
        "pressure_tv_bar_per_s": _wheel_mean(metrics, "pressure_tv_bar_per_s"),
        "lock_events": _wheel_mean(metrics, "lock_events"),
    }


def run_compare(
    out_dir: str | Path,
    scenarios: tuple[str, ...] = DEFAULT_SCENARIOS,
    laws: tuple[str, ...] = LAWS,
    runner: Callable[[str, Path, str], Path] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for sc in scenarios:
        for law in laws:
            run_dir = out / sc / law
            if runner is None:
                log_path = run_inproc(sc, run_dir, law=law).log_path
            else:
                log_path = runner(sc, run_dir, law)
            m = report.compute(read_log(log_path))
            report.write_json(m, run_dir / "report.json")
            results.setdefault(sc, {})[law] = summarise(m)
            if progress:
                progress(f"{sc:<22} {law:<20} efficiency {_fmt(results[sc][law]['efficiency'])}")
    mean: dict[str, dict[str, Any]] = {}
    for law in laws:
        mean[law] = {}
        for col in COLUMNS + ("efficiency_full",):
            vals = [results[sc][law][col] for sc in scenarios if results[sc][law][col] is not None]
            mean[law][col] = float(np.mean(vals)) if vals else None
    doc = {"scenarios": list(scenarios), "laws": list(laws), "results": results, "mean": mean}
    (out / "compare.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    (out / "compare.md").write_text(markdown(doc), encoding="utf-8")
    if report.have_matplotlib(out / "compare.png"):
        plot(doc, out / "compare.png")
    return doc


def _fmt(v: Any, fmt: str = "{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def markdown(doc: dict[str, Any]) -> str:
    lines = [
        "| law | efficiency | efficiency (full stop) | slip RMS error | duty TV [1/s] | pressure TV [bar/s] | locks |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for law in doc["laws"]:
        m = doc["mean"][law]
        lines.append(
            f"| {law} | {_fmt(m['efficiency'])} | {_fmt(m['efficiency_full'])} | {_fmt(m['slip_rms_error'], '{:.4f}')} | "
            f"{_fmt(m['duty_tv_per_s'], '{:.1f}')} | {_fmt(m['pressure_tv_bar_per_s'], '{:.0f}')} | {_fmt(m['lock_events'], '{:.1f}')} |"
        )
    lines.append("")
    lines.append(f"Means over {len(doc['scenarios'])} scenarios: {', '.join(doc['scenarios'])}.")
    lines.append("")
    lines.append("| scenario | " + " | ".join(doc["laws"]) + " |")
    lines.append("|---|" + "---:|" * len(doc["laws"]))
    for sc in doc["scenarios"]:
        lines.append(f"| {sc} | " + " | ".join(_fmt(doc["results"][sc][law]["efficiency"]) for law in doc["laws"]) + " |")
    lines.append("")
    lines.append("(per-scenario table: braking efficiency, 0.8 v0 to 0.1 v0 window)")
    return "\n".join(lines) + "\n"


def plot(doc: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    laws = doc["laws"]
    cols = [("efficiency", "braking efficiency"), ("slip_rms_error", "slip RMS error"),
            ("duty_tv_per_s", "valve duty TV [1/s]"), ("pressure_tv_bar_per_s", "pressure TV [bar/s]")]
    fig, ax = plt.subplots(1, 4, figsize=(14, 4))
    for a, (key, label) in zip(ax, cols):
        vals = [doc["mean"][law][key] if doc["mean"][law][key] is not None else 0.0 for law in laws]
        a.bar(range(len(laws)), vals, color=["tab:green" if law == "robust" else "tab:gray" for law in laws])
        a.set_xticks(range(len(laws)))
        a.set_xticklabels(laws, rotation=45, ha="right", fontsize=8)
        a.set_title(label, fontsize=9)
        if key == "efficiency":
            a.set_ylim(min(0.6, min(vals) - 0.05), 1.01)
        a.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"Control laws over {len(doc['scenarios'])} scenarios (means)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
