#!/usr/bin/env bash
# Boot a throwaway VM with systemd as PID 1 and check the deploy/ path there: install.sh,
# can-link@vcan0 + abs-node@vcan0 (Type=notify, watchdog), candump, errsim BusOff into the
# running service, journalctl, systemctl stop. Results in .vm-systemd/ (inner.log,
# from the guest's console). Needs root: for the run it puts a boot-time unit into this
# machine's /etc (the guest's /etc is an overlay of it), guarded by a flag file, and
# removes both afterwards. Not part of CI (about 10 minutes, emulated).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$PWD
RES=$ROOT/.vm-systemd
rm -rf "$RES"; mkdir -p "$RES"
UNIT=/etc/systemd/system/abs-systemd-check.service
cat > "$UNIT" <<UNITEOF
[Unit]
Description=abs-node deployment check (only in the check VM)
ConditionPathExists=$RES/go
After=multi-user.target

[Service]
Type=oneshot
ExecStart=/bin/sh $ROOT/scripts/systemd-vm-inner.sh $ROOT $RES
ExecStopPost=/bin/systemctl poweroff
StandardOutput=journal+console
StandardError=journal+console
UNITEOF
mkdir -p /etc/systemd/system/multi-user.target.wants
ln -sf "$UNIT" /etc/systemd/system/multi-user.target.wants/abs-systemd-check.service
touch "$RES/go"
KERNEL=$(ls -1 /boot/vmlinuz-* | sort -V | tail -n 1)
t0=$(date +%s)
timeout 1500 "$ROOT/.venv/bin/vng" --systemd --disable-kvm --force-9p --cpus 2 --memory 2G --rwdir "$RES" \
  --overlay-rwdir /etc --overlay-rwdir /opt --overlay-rwdir /var \
  --run "$KERNEL" > "$RES/console.log" 2>&1 < /dev/null || true
rm -f /etc/systemd/system/multi-user.target.wants/abs-systemd-check.service "$UNIT" "$RES/go"
echo "systemd-vm-check: VM finished in $(( $(date +%s) - t0 )) s" >&2
# the check's own output, from the console
sed -n '/### systemd/,/### done/p' "$RES/console.log" | sed 's/\x1b\[[0-9;]*m//g' > "$RES/inner.log"
cat "$RES/inner.log"
