"""Run the fault-injection matrix and print its table (markdown) and figures (JSON).

    python scripts/fault_matrix.py [--out out/fault_matrix]

Each cell is one lock-step run of the controller against the emulator with the fault
injected at the phase's time; see abs_testcell/faultmatrix.py. Exit code 1 if a cell
fails that is not a documented limit.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


from abs_testcell import faultmatrix as fm


def main() -> int:
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--out", default="out/fault_matrix", help="directory for the runs' logs and matrix.json")
    args = a.parse_args()
    out = Path(args.out)
    t0 = time.perf_counter()
    cells = fm.run_matrix(out)
    s = fm.summary(cells)
    s["wall_s"] = round(time.perf_counter() - t0, 1)
    (out / "matrix.json").write_text(json.dumps(s, indent=1))
    print(fm.table(cells))
    s.pop("cells_detail")
    print(json.dumps(s, indent=1))
    return 1 if s["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
