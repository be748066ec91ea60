#!/usr/bin/env bash
# The deployment under systemd as PID 1: boots a throwaway VM (virtme-ng --systemd on
# this machine's own files, read-only, software-emulated where there is no KVM) and runs
# tests/vm/test_systemd.py there: install.sh, systemctl enable --now can-link@vcan0
# abs-node@vcan0 with the plant on vcan0, the real-time grants, the watchdog, the
# freshness file, systemctl stop, crashes and the start limit. Nothing is written
# outside the repository (the results are in .vm-systemd/) and /tmp. Fails unless every
# test ran and passed.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$PWD
RES=$ROOT/.vm-systemd
rm -rf "$RES"
mkdir -p "$RES/tmp" "$RES/numba" "$RES/home"
PY=$ROOT/.venv/bin/python
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }

need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
ls /boot/vmlinuz-* >/dev/null 2>&1 || need+=(linux-image-amd64)
dpkg -s busybox-static >/dev/null 2>&1 || need+=(busybox-static)
command -v ip >/dev/null || need+=(iproute2)
dpkg -s can-utils >/dev/null 2>&1 || need+=(can-utils)
dpkg -s kmod >/dev/null 2>&1 || need+=(kmod)
# the guest boots this machine's systemd (PID 1, systemctl, journalctl)
[ -x /lib/systemd/systemd ] || need+=(systemd)
if [ ${#need[@]} -gt 0 ]; then
  echo "systemd-vm: installing ${need[*]}" >&2
  as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
fi
[ -x "$ROOT/.venv/bin/vng" ] || "$PY" -m pip install -q --disable-pip-version-check -e ".[vm]"
KERNEL=$(ls -1 /boot/vmlinuz-* | sort -V | tail -n 1)
# the emulator's numba kernels, compiled here for a generic x86-64 (a cache the emulated
# guest's CPU can load: compiling them there takes minutes)
NUMBA_CACHE_DIR="$RES/numba" NUMBA_CPU_NAME=generic "$PY" -c "from plant_node import core; core.warm_up()" > "$RES/warmup-host.out" 2>&1
t0=$(date +%s)
echo "systemd-vm: booting $KERNEL with systemd as PID 1 (emulated: about 10 minutes)" >&2
# HOME: virtme-ng keeps its per-run files under ~/.cache (here inside .vm-systemd), among
# them the directory it puts first on the guest's unit path (SYSTEMD_UNIT_PATH, for its
# serial-console drop-in). The check's boot unit goes there once vng has made it: the
# guest's systemd starts it with multi-user.target. (vng --exec cannot be used: it relies
# on a serial getty that the guest does not start here.) vng starts virtme-run by name:
# the venv's bin on PATH.
env HOME="$RES/home" PATH="$ROOT/.venv/bin:$PATH" "$ROOT/.venv/bin/vng" --systemd --disable-kvm --force-9p \
  --cpus 2 --memory 2G --cwd "$ROOT" --rwdir "$RES" --run "$KERNEL" --verbose > "$RES/console.log" 2>&1 < /dev/null &
VNG=$!
# at most 40 minutes (a hung guest)
( sleep 2400; kill "$VNG" 2>/dev/null ) &
LIMIT=$!
UNITDIR=
for _ in $(seq 1 1200); do
  for d in "$RES"/home/.cache/virtme-ng/guest/run-*; do
    [ -f "$d/serial-getty@.service.d/virtme-ng.conf" ] && UNITDIR=$d
  done
  [ -n "$UNITDIR" ] && break
  kill -0 "$VNG" 2>/dev/null || break
  sleep 0.1
done
if [ -n "$UNITDIR" ]; then
  cat > "$UNITDIR/abs-systemd-vm-check.service" <<UNITEOF
[Unit]
Description=abs-node deployment check under systemd (tests/vm, scripts/systemd-vm-check.sh)
After=basic.target

[Service]
Type=simple
ExecStart=/bin/sh $ROOT/scripts/systemd-vm-inner.sh $ROOT $RES
StandardOutput=journal+console
StandardError=journal+console
UNITEOF
  # at boot systemd-tmpfiles would walk all of the host's /tmp (read-only here, so it
  # cannot empty it, but a big /tmp takes minutes over 9p in the emulated guest)
  mkdir -p "$UNITDIR/systemd-tmpfiles-setup.service.d"
  printf '[Service]\nExecStart=\nExecStart=systemd-tmpfiles --create --remove --boot --exclude-prefix=/dev --exclude-prefix=/tmp --exclude-prefix=/var/tmp\n' \
    > "$UNITDIR/systemd-tmpfiles-setup.service.d/abs-vm.conf"
  mkdir -p "$UNITDIR/multi-user.target.wants"
  ln -s ../abs-systemd-vm-check.service "$UNITDIR/multi-user.target.wants/abs-systemd-vm-check.service"
else
  echo "systemd-vm: FAILED: virtme-ng's guest unit directory did not appear (another virtme-ng version?)" >&2
  kill "$VNG" 2>/dev/null || true
fi
wait "$VNG" || true
kill "$LIMIT" 2>/dev/null || true
echo "systemd-vm: VM finished in $(( $(date +%s) - t0 )) s" >&2
[ -f "$RES/progress.log" ] && cat "$RES/progress.log" >&2
if [ -f "$RES/evidence.log" ]; then cat "$RES/evidence.log"; fi
if [ -f "$RES/pytest.out" ]; then tail -n 60 "$RES/pytest.out"; else tail -n 40 "$RES/console.log" >&2; fi
"$PY" - "$RES/junit.xml" <<'PYEOF'
import sys, xml.etree.ElementTree as ET
from pathlib import Path
p = Path(sys.argv[1])
if not p.exists():
    print("systemd-vm: FAILED: no test results (the systemd VM tests did not run)", file=sys.stderr); sys.exit(1)
root = ET.parse(p).getroot()
suites = [root] if root.tag == "testsuite" else list(root)
n = sum(int(s.get("tests", 0)) for s in suites)
bad = sum(int(s.get("failures", 0)) + int(s.get("errors", 0)) for s in suites)
skipped = sum(int(s.get("skipped", 0)) for s in suites)
names = [c.get("name") for s in suites for c in s.iter("testcase")]
ok = n > 0 and bad == 0 and skipped == 0
print(f"systemd-vm: {'PASSED' if ok else 'FAILED'}: {n} run, {bad} failed, {skipped} skipped: {', '.join(names)}", file=sys.stderr)
sys.exit(0 if ok else 1)
PYEOF
