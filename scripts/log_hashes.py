"""SHA-256 of every shipped scenario's lock-step log (in-process run, the same bytes as
two processes on a bus), as JSON: the gate of a behaviour-preserving change.

    .venv/bin/python scripts/log_hashes.py > before.json
    ... change ...
    .venv/bin/python scripts/log_hashes.py --check before.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

from abs_testcell.inproc import run_inproc
from plant_node.config import scenarios_dir


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", help="compare with this earlier output; exit 1 on any difference")
    ap.add_argument("scenarios", nargs="*", help="scenario names (default: all shipped)")
    a = ap.parse_args()
    names = a.scenarios or sorted(p.stem for p in scenarios_dir().glob("*.yaml"))
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            log = run_inproc(name, Path(tmp) / name).log_path
            out[name] = hashlib.sha256(log.read_bytes()).hexdigest()
            print(f"{name}: {out[name][:16]}", file=sys.stderr)
    if a.check:
        want = json.loads(Path(a.check).read_text())
        bad = [n for n in names if want.get(n) != out[n]]
        print(f"{len(names) - len(bad)} of {len(names)} logs byte-identical" + (f"; differ: {', '.join(bad)}" if bad else ""))
        return 1 if bad else 0
    print(json.dumps(out, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
