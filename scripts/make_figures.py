"""Regenerate the README's figures and tables from fresh lock-step runs.

    .venv/bin/python scripts/make_figures.py [--out docs]

Runs the paper's scenarios (in-process lock-step: the same frames and logs as two
processes on a bus), plots each from its own log, runs the controller comparison, and
writes docs/img/*.png, docs/compare.md and docs/results.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path


from abs_testcell import report
from abs_testcell.compare import run_compare
from abs_testcell.inproc import run_inproc
from abs_common.logs import read_log

FIGURES = {
    "fig5_dry_slip010": "Fig. 5: dry drum, target slip 0.1",
    "fig5_dry_slip030": "Fig. 5: dry drum, target slip 0.3 (beyond the peak)",
    "fig6_wet_slip050": "Fig. 6: wet drum, target slip 0.5",
    "fig6_wet_no_abs": "Fig. 6: wet drum, no control",
    "fig7_dry_slip010_15ms": "Fig. 7: dry drum, target slip 0.1, 15 ms period",
    "dry_peak": "dry drum at the peak (efficiency goal)",
    "wet_peak": "wet drum at the peak (efficiency goal)",
    "mu_jump_dry_to_wet": "mu jump dry to wet mid-stop",
    "split_mu": "front dry, rear wet",
    "antispin_wet": "antispin on the wet drum",
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs")
    a = ap.parse_args()
    out = Path(a.out)
    (out / "img").mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp())
    results = {}
    for name, title in FIGURES.items():
        res = run_inproc(name, work / name)
        data = read_log(res.log_path)
        m = report.compute(data)
        results[name] = m
        if name != "antispin_wet":
            report.plot(data, out / "img" / f"{name}.png", title=title)
        print(name, m["run"].get("efficiency"), file=sys.stderr)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    doc = run_compare(work / "compare", progress=lambda s: print(s, file=sys.stderr))
    (out / "compare.md").write_text((work / "compare" / "compare.md").read_text(), encoding="utf-8")
    (out / "img" / "compare.png").write_bytes((work / "compare" / "compare.png").read_bytes())
    (out / "compare.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
