#!/bin/sh
# Runs as a oneshot unit inside the systemd check VM (see systemd-vm-check.sh).
ROOT=$1
RES=$2
# (in systemd mode the guest's view of the host files is read-only: the output goes to
# the console, which the host keeps in console.log)
exec 2>&1
export PATH=/usr/sbin:/usr/bin:/sbin:/bin
step() { echo; echo "### $*"; }
step "systemd $(systemctl --version | head -n 1), PID 1: $(cat /proc/1/comm)"
modprobe vcan; modprobe can-raw
step "install (ENV: the checkout's venv)"
ENV=$ROOT/.venv sh "$ROOT/deploy/install.sh"
# the venv's interpreter lives under /root (pyenv), which a DynamicUser cannot read: run as root here
mkdir -p /etc/systemd/system/abs-node@.service.d
printf '[Service]\nDynamicUser=no\n' > /etc/systemd/system/abs-node@.service.d/check.conf
systemctl daemon-reload
step "systemctl enable --now abs-node@vcan0"
systemctl enable --now abs-node@vcan0.service
echo "enable: exit $?"
for i in $(seq 1 120); do
  [ "$(systemctl is-active abs-node@vcan0.service)" = active ] && break
  sleep 1
done
step "status after ${i} s"
systemctl status --no-pager can-link@vcan0.service abs-node@vcan0.service
systemctl show abs-node@vcan0.service -p Type -p NotifyAccess -p WatchdogUSec -p StatusText -p MainPID -p NRestarts -p LimitRTPRIO
step "candump -t d -n 12 vcan0"
timeout 60 candump -t d -n 12 vcan0
step "errsim TxPassive, then BusOff, then Restarted, into the running service"
"$ROOT/.venv/bin/abs-testcell" errsim TxPassive TxErrorCount=128 -i socketcan -c vcan0
sleep 3
"$ROOT/.venv/bin/abs-testcell" errsim BusOff -i socketcan -c vcan0
sleep 3
timeout 60 candump -n 6 vcan0,200:7FF
"$ROOT/.venv/bin/abs-testcell" errsim Restarted -i socketcan -c vcan0
sleep 3
step "abs-node monitor --once"
timeout 120 "$ROOT/.venv/bin/abs-node" monitor --once --duration 60 -i socketcan -c vcan0
step "watchdog: NRestarts and state after 30 s"
sleep 30
systemctl show abs-node@vcan0.service -p ActiveState -p SubState -p NRestarts -p StatusText
step "systemctl stop"
systemctl stop abs-node@vcan0.service
systemctl show abs-node@vcan0.service -p ActiveState -p Result -p ExecMainStatus
step "journalctl -u abs-node@vcan0"
journalctl -u abs-node@vcan0.service -u can-link@vcan0.service --no-pager -o short-monotonic
echo "### done"
sync
systemctl poweroff
