#!/usr/bin/env bash
# Set everything up and run the main job: a braking run of the controller against the
# emulator (the paper's Fig. 5, dry drum, target slip 0.1), two processes on one bus.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
scenario=${1:-fig5_dry_slip010}
.venv/bin/abs-testcell run "$scenario" --out "out/$scenario"
echo "report: out/$scenario/report.json and out/$scenario/report.png; log: out/$scenario/run.log"
