#!/bin/sh
# Install abs-node as a systemd service (run as root from a clone of the repository):
#   deploy/install.sh              a venv in /opt/abs-node with the package (pip, from PyPI)
#   ENV=/path/to/venv deploy/install.sh   use an environment that already has it installed
# Then: systemctl enable --now abs-node@can0   (or abs-node@vcan0 to try it on vcan)
# Paths: PREFIX (default /opt/abs-node), ETC (/etc/abs-node), UNITDIR (/etc/systemd/system).
set -eu
SRC=$(cd "$(dirname "$0")/.." && pwd)
PREFIX=${PREFIX:-/opt/abs-node}
ETC=${ETC:-/etc/abs-node}
UNITDIR=${UNITDIR:-/etc/systemd/system}
PY=${PYTHON:-python3}

# The service runs as an unprivileged dynamic user (DynamicUser=yes): it must be able to
# run the interpreter, or systemd fails it with status 203/EXEC, Permission denied (seen
# with a pyenv Python under /root). Checked as root, where runuser and nobody exist.
runnable() {
  [ "$(id -u)" != 0 ] || ! command -v runuser >/dev/null 2>&1 || ! id -u nobody >/dev/null 2>&1 \
    || runuser -u nobody -- test -x "$1" || {
    echo "error: $1: an unprivileged user (the service's) cannot run it: a directory on its path is closed to others (as /root is for a pyenv Python there); use a python3 outside it (PYTHON=/usr/bin/python3, or such an ENV)" >&2
    exit 1; }
}

if [ -n "${ENV:-}" ]; then
  [ -x "$ENV/bin/abs-node" ] || { echo "error: $ENV/bin/abs-node does not exist (ENV must be a venv with abs-testcell installed)" >&2; exit 1; }
  runnable "$ENV/bin/python"
  BIN=$ENV/bin
else
  runnable "$(command -v "$PY" || echo "$PY")"
  "$PY" -m venv "$PREFIX" || { echo "error: cannot create a venv in $PREFIX (apt-get install python3-venv)" >&2; exit 1; }
  "$PREFIX/bin/python" -m pip install -q --disable-pip-version-check "$SRC"
  BIN=$PREFIX/bin
fi
install -d "$PREFIX/bin" "$PREFIX/share/doc/abs-node" "$ETC" "$UNITDIR"
install -m 755 "$SRC/deploy/can-link.sh" "$PREFIX/bin/can-link"
install -m 644 "$SRC/README.md" "$PREFIX/share/doc/abs-node/README.md"
# keep a config the user has edited
for f in abs_node.yaml can-link.env; do
  [ -e "$ETC/$f" ] || install -m 644 "$SRC/deploy/$f" "$ETC/$f"
done
for u in abs-node@.service can-link@.service; do
  sed -e "s#/opt/abs-node/bin/abs-node#$BIN/abs-node#g" -e "s#/opt/abs-node#$PREFIX#g" -e "s#/etc/abs-node#$ETC#g" \
    "$SRC/deploy/$u" > "$UNITDIR/$u"
  chmod 644 "$UNITDIR/$u"
done
if [ -d /run/systemd/system ]; then
  systemctl daemon-reload
fi
echo "installed: $BIN/abs-node, $PREFIX/bin/can-link, $ETC/abs_node.yaml, $ETC/can-link.env, $UNITDIR/abs-node@.service, $UNITDIR/can-link@.service"
echo "next: systemctl enable --now abs-node@can0; journalctl -u abs-node@can0 -f; candump -t d can0"
