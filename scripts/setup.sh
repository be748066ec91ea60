#!/usr/bin/env bash
# Set up .venv with the project and its test tools (idempotent). Needs Python 3.10+;
# on Debian/Ubuntu installs python3-venv first if the interpreter lacks it.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PY=${PYTHON:-python3}

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }
apt_install() {
  command -v apt-get >/dev/null || { echo "error: cannot install $* (no apt-get); install it and rerun" >&2; exit 1; }
  as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}

if ! command -v "$PY" >/dev/null 2>&1; then
  apt_install python3 python3-venv
fi
if ! "$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else 1)'; then
  echo "error: $("$PY" --version 2>&1) is too old; Python 3.10 or newer is needed (set PYTHON=...)" >&2
  exit 1
fi
if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c 'import pip' >/dev/null 2>&1; then
  rm -rf .venv
  if ! "$PY" -m venv .venv >/dev/null 2>&1; then
    rm -rf .venv
    ver=$("$PY" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
    apt_install python3-venv "python${ver}-venv" || apt_install python3-venv
    "$PY" -m venv .venv
  fi
fi
# the deployment tests check the unit files with systemd-analyze (Debian: package systemd);
# the log tests read logs with can-utils' log2asc, as a user's tools would
need=()
command -v systemd-analyze >/dev/null 2>&1 || need+=(systemd)
command -v log2asc >/dev/null 2>&1 || need+=(can-utils)
if [ ${#need[@]} -gt 0 ] && command -v apt-get >/dev/null 2>&1; then
  apt_install "${need[@]}" || echo "setup: warning: could not install ${need[*]}; the unit-file and log tests will fail" >&2
fi
.venv/bin/python -m pip install -q --disable-pip-version-check --upgrade pip
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[test]"
echo "setup: .venv ready ($(.venv/bin/python --version))" >&2
