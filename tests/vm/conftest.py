"""tests/vm: tests that need a machine of their own with systemd as PID 1 (the VM that
scripts/systemd-vm-check.sh boots; it sets ABS_SYSTEMD_GUEST=1). Anywhere else they are
not collected: they change the machine (units, /etc/abs-node, vcan0)."""

from __future__ import annotations

import os

collect_ignore_glob = [] if os.environ.get("ABS_SYSTEMD_GUEST") == "1" else ["test_*.py"]


def pytest_configure(config):
    config.addinivalue_line("markers", "systemd_vm: runs only in the systemd VM (scripts/systemd-vm-check.sh)")
