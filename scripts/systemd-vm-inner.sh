#!/bin/sh
# Runs inside the systemd VM of scripts/systemd-vm-check.sh, as root, with systemd as
# PID 1 (started by virtme-ng's guest agent on the serial console once the system is
# up). The guest sees the host's files read-only; $2 is the one writable directory.
# tests/vm/test_systemd.py does the rest: the README's deployment steps and the
# service's life under systemd.
ROOT=$1
RES=$2
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export ABS_EMULATED_GUEST=1 ABS_SYSTEMD_GUEST=1 ABS_VM_RESULTS=$RES HOME=$RES/tmp TMPDIR=$RES/tmp \
  PYTHONDONTWRITEBYTECODE=1 NUMBA_CACHE_DIR=$RES/numba MPLCONFIGDIR=$RES/tmp
cd "$ROOT" || exit 1
echo "systemd-vm: guest up $(cut -d' ' -f1 /proc/uptime) s, PID 1 $(cat /proc/1/comm)" > "$RES/progress.log"
# the emulator's numba kernels, compiled once into the cache the plant then loads
"$ROOT/.venv/bin/python" -c "from plant_node import core; core.warm_up()" > "$RES/warmup.out" 2>&1
echo "systemd-vm: warm-up done $(cut -d' ' -f1 /proc/uptime) s" >> "$RES/progress.log"
"$ROOT/.venv/bin/python" -m pytest tests/vm -p no:cacheprovider --basetemp="$RES/tmp/pytest" \
  --junitxml="$RES/junit.xml" -q -rA > "$RES/pytest.out" 2>&1
echo $? > "$RES/rc"
echo "systemd-vm: tests done $(cut -d' ' -f1 /proc/uptime) s" >> "$RES/progress.log"
journalctl -u abs-node@vcan0.service -u can-link@vcan0.service --no-pager -o short-monotonic > "$RES/journal.txt" 2>&1
journalctl -b --no-pager -o short-monotonic -p warning > "$RES/journal-warnings.txt" 2>&1
sync
