#!/usr/bin/env bash
# Set everything up and run the whole test suite: the tests that need no vcan here,
# then the vcan tests (directly where vcan0 can exist, else inside a virtme-ng VM).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
.venv/bin/python -m pytest -m "not vcan" "$@"
bash scripts/vcan-tests.sh
