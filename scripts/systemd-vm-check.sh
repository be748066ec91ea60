#!/usr/bin/env bash
# Boot a throwaway VM with systemd as PID 1 and check the deploy/ path there: install.sh,
# can-link@vcan0 + abs-node@vcan0 (Type=notify, watchdog), candump, errsim BusOff into the
# running service, journalctl, systemctl stop. Results in .vm-systemd/ (inner.log,
# journal.txt). Needs root (it adds a boot-time unit to /etc, guarded by a kernel
# command-line flag, so it does nothing on this host or any normal boot).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$PWD
RES=$ROOT/.vm-systemd
rm -rf "$RES"; mkdir -p "$RES"
UNIT=/etc/systemd/system/abs-systemd-check.service
cat > "$UNIT" <<UNITEOF
[Unit]
Description=abs-node deployment check (only in the check VM)
ConditionKernelCommandLine=abs_systemd_check
After=multi-user.target

[Service]
Type=oneshot
ExecStart=/bin/sh $ROOT/scripts/systemd-vm-inner.sh $ROOT $RES
StandardOutput=journal+console
UNITEOF
mkdir -p /etc/systemd/system/multi-user.target.wants
ln -sf "$UNIT" /etc/systemd/system/multi-user.target.wants/abs-systemd-check.service
KERNEL=$(ls -1 /boot/vmlinuz-* | sort -V | tail -n 1)
t0=$(date +%s)
timeout 1500 "$ROOT/.venv/bin/vng" --systemd --disable-kvm --force-9p --cpus 2 --memory 2G --rwdir "$RES" \
  --append "abs_systemd_check" --run "$KERNEL" > "$RES/console.log" 2>&1 < /dev/null || true
rm -f /etc/systemd/system/multi-user.target.wants/abs-systemd-check.service "$UNIT"
echo "systemd-vm-check: VM finished in $(( $(date +%s) - t0 )) s" >&2
cat "$RES/inner.log" 2>/dev/null || tail -n 40 "$RES/console.log"
