#!/usr/bin/env bash
# Set everything up and run the whole test suite: the tests that need no vcan here,
# then the vcan tests (directly where vcan0 can exist, else inside a virtme-ng VM), then
# the deployment under systemd as PID 1 (tests/vm, in a VM of its own; SYSTEMD_VM=0 skips it).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
.venv/bin/python -m pytest -m "not vcan" "$@"
# the VM step sees the distribution's PATH only, so it cannot depend on a program that
# happens to be on the caller's PATH (an activated venv, ~/.local/bin, pyenv shims)
env -i HOME="$HOME" PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8 \
  ${VCAN_K:+VCAN_K="$VCAN_K"} bash scripts/vcan-tests.sh
# (SYSTEMD_VM=0 skips it, for a quick local run: about 8 minutes of emulated VM)
if [ "${SYSTEMD_VM:-1}" != 0 ]; then
  env -i HOME="$HOME" PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8 \
    bash scripts/systemd-vm-check.sh
else
  echo "test.sh: the systemd VM check (tests/vm) is skipped (SYSTEMD_VM=0)" >&2
fi
