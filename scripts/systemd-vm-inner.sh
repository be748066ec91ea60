#!/bin/sh
# Runs inside the systemd VM of scripts/systemd-vm-check.sh, as root, with systemd as
# PID 1: the boot unit abs-systemd-vm-check.service starts it once basic.target is reached
# and the VM powers off when it ends. The guest sees the host's files read-only; $2 is
# the one writable directory (virtme-ng's --rwdir, mounted here: virtme-ng's own guest
# agent does not run when systemd is PID 1).
# tests/vm/test_systemd.py does the rest: the README's deployment steps and the
# service's life under systemd.
ROOT=$1
RES=$2
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
# scratch files in the guest's memory (/run): an unlinked open file on the 9p result
# directory cannot be read back (pytest's output capture uses such files)
SCRATCH=/run/abs-vm-scratch
mkdir -p "$SCRATCH"
export ABS_EMULATED_GUEST=1 ABS_SYSTEMD_GUEST=1 ABS_VM_RESULTS=$RES HOME=$SCRATCH TMPDIR=$SCRATCH \
  PYTHONDONTWRITEBYTECODE=1 NUMBA_CACHE_DIR=$RES/numba NUMBA_CPU_NAME=generic MPLCONFIGDIR=$SCRATCH
trap 'sync; systemctl --no-block poweroff' EXIT
mount -t 9p -o trans=virtio,version=9p2000.L,msize=131072 virtme.initmount0 "$RES" || { echo "systemd-vm: cannot mount $RES"; exit 1; }
mkdir -p "$RES/numba"
cd "$ROOT" || exit 1
echo "systemd-vm: guest up $(cut -d' ' -f1 /proc/uptime) s, PID 1 $(cat /proc/1/comm)" > "$RES/progress.log"
# the emulator's numba kernels: the host compiled them for a generic CPU; loading them here
"$ROOT/.venv/bin/python" -c "from plant_node import core; core.warm_up()" > "$RES/warmup.out" 2>&1
echo "systemd-vm: warm-up done $(cut -d' ' -f1 /proc/uptime) s" >> "$RES/progress.log"
"$ROOT/.venv/bin/python" -m pytest tests/vm -p no:cacheprovider --basetemp="$SCRATCH/pytest" \
  --junitxml="$RES/junit.xml" -q -rA > "$RES/pytest.out" 2>&1
echo $? > "$RES/rc"
cat "$RES/pytest.out" | tail -n 40
echo "systemd-vm: tests done $(cut -d' ' -f1 /proc/uptime) s" >> "$RES/progress.log"
journalctl -u abs-node@vcan0.service -u can-link@vcan0.service --no-pager -o short-monotonic > "$RES/journal.txt" 2>&1
journalctl -b --no-pager -o short-monotonic -p warning > "$RES/journal-warnings.txt" 2>&1
sync
