#!/usr/bin/env bash
# Run the tests marked vcan on a real SocketCAN vcan0: directly where the kernel can
# give one, otherwise inside a throwaway VM (virtme-ng, software-emulated). Fails if the
# vcan tests did not all run and pass. VCAN_K=expr runs only the tests pytest -k selects.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$PWD
RES=$ROOT/.vm
rm -rf "$RES"
mkdir -p "$RES/tmp" "$RES/numba"
PY=$ROOT/.venv/bin/python
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }

have_vcan() { ip link show vcan0 >/dev/null 2>&1 && "$PY" -c 'import socket; socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)' 2>/dev/null; }
make_vcan() {
  as_root modprobe vcan 2>/dev/null || return 1
  as_root modprobe can-raw 2>/dev/null || true
  ip link show vcan0 >/dev/null 2>&1 || as_root ip link add dev vcan0 type vcan 2>/dev/null || return 1
  as_root ip link set up vcan0 2>/dev/null || return 1
}

if have_vcan || { make_vcan && have_vcan; }; then
  echo "vcan-tests: vcan0 available here, running directly" >&2
  "$PY" -m pytest $(grep -rl --include="test_*.py" "mark.vcan" tests) -m vcan ${VCAN_K:+-k "$VCAN_K"} -p no:cacheprovider --junitxml="$RES/junit.xml" || true
else
  echo "vcan-tests: no vcan here; running them inside a virtme-ng VM" >&2
  need=()
  command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
  ls /boot/vmlinuz-* >/dev/null 2>&1 || need+=(linux-image-amd64)
  [ -e /bin/busybox ] || [ -e /usr/bin/busybox ] || need+=(busybox-static)
  dpkg -s busybox-static >/dev/null 2>&1 || need+=(busybox-static)
  command -v ip >/dev/null || need+=(iproute2)
  dpkg -s can-utils >/dev/null 2>&1 || need+=(can-utils)
  dpkg -s kmod >/dev/null 2>&1 || need+=(kmod)
  if [ ${#need[@]} -gt 0 ]; then
    echo "vcan-tests: installing ${need[*]}" >&2
    as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
  fi
  [ -x "$ROOT/.venv/bin/vng" ] || "$PY" -m pip install -q --disable-pip-version-check -e ".[vm]"
  KERNEL=$(ls -1 /boot/vmlinuz-* | sort -V | tail -n 1)
  t0=$(date +%s)
  # vng starts virtme-run (and virtme-ng-init) by name: the venv's bin must be on PATH
  PATH="$ROOT/.venv/bin:$PATH" "$ROOT/.venv/bin/vng" --disable-kvm --force-9p --cpus 2 --memory 2G --cwd "$ROOT" --rwdir "$RES" \
    --run "$KERNEL" --exec "sh $ROOT/scripts/vm-inner.sh $ROOT $RES '${VCAN_K:-}'" > "$RES/console.log" 2>&1 < /dev/null || true
  echo "vcan-tests: VM finished in $(( $(date +%s) - t0 )) s" >&2
  if [ -f "$RES/pytest.out" ]; then cat "$RES/pytest.out"; else tail -n 30 "$RES/console.log" >&2; fi
fi
"$PY" - "$RES/junit.xml" <<'PYEOF'
import sys, xml.etree.ElementTree as ET
from pathlib import Path
p = Path(sys.argv[1])
if not p.exists():
    print("vcan-tests: FAILED: no test results (the vcan tests did not run)", file=sys.stderr); sys.exit(1)
root = ET.parse(p).getroot()
suites = [root] if root.tag == "testsuite" else list(root)
n = sum(int(s.get("tests", 0)) for s in suites)
bad = sum(int(s.get("failures", 0)) + int(s.get("errors", 0)) for s in suites)
skipped = sum(int(s.get("skipped", 0)) for s in suites)
names = [c.get("name") for s in suites for c in s.iter("testcase")]
print(f"vcan-tests: {n} run, {bad} failed, {skipped} skipped: {', '.join(names)}", file=sys.stderr)
sys.exit(0 if n > 0 and bad == 0 and skipped == 0 else 1)
PYEOF
