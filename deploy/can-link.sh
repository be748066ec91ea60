#!/bin/sh
# can-link up|down IFACE: configure a SocketCAN interface for abs-node.
#   up can0:  ip link set can0 type can bitrate $BITRATE restart-ms $RESTART_MS; txqueuelen; up
#   up vcan0: creates the vcan interface (modprobe vcan) if it does not exist; txqueuelen; up
#   down IFACE: sets it down (a vcan is left in place)
# Settings from the environment (see can-link.env): BITRATE, RESTART_MS, TXQUEUELEN.
set -eu
action=${1:-}
dev=${2:-}
if [ -z "$dev" ] || { [ "$action" != up ] && [ "$action" != down ]; }; then
  echo "usage: can-link up|down IFACE" >&2
  exit 2
fi
BITRATE=${BITRATE:-500000}
RESTART_MS=${RESTART_MS:-100}
TXQUEUELEN=${TXQUEUELEN:-1000}
if [ "$action" = down ]; then
  ip link set "$dev" down 2>/dev/null || true
  exit 0
fi
case $dev in
  vcan*)
    if ! ip link show "$dev" >/dev/null 2>&1; then
      modprobe vcan 2>/dev/null || true
      ip link add dev "$dev" type vcan || { echo "error: cannot create $dev (no vcan module?)" >&2; exit 1; }
    fi
    ip link set "$dev" txqueuelen "$TXQUEUELEN"
    ip link set "$dev" up
    ;;
  *)
    if ! ip link show "$dev" >/dev/null 2>&1; then
      echo "error: no CAN interface $dev (is the adapter plugged in and its driver loaded? see: ip -details link)" >&2
      exit 1
    fi
    ip link set "$dev" down
    ip link set "$dev" type can bitrate "$BITRATE" restart-ms "$RESTART_MS"
    ip link set "$dev" txqueuelen "$TXQUEUELEN"
    ip link set "$dev" up
    ;;
esac
ip -details link show "$dev" | sed -n '1,3p'
