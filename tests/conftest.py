"""Shared fixtures: a private udp_multicast port per test, the contract, helpers for processes."""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

from abs_common.bus import socketcan_available
from abs_common.dbc import load_contract

ROOT = Path(__file__).resolve().parents[1]
PEERS = Path(__file__).resolve().parent / "peers"


@pytest.fixture(scope="session")
def contract():
    return load_contract()


@pytest.fixture
def udp_port() -> int:
    """A udp_multicast port of this test's own, so parallel runs do not hear each other."""
    return random.Random(os.getpid() * 7919 + random.getrandbits(16)).randint(40000, 60000)


@pytest.fixture
def vcan() -> str:
    """The vcan0 interface; the test fails (it does not skip) where there is none, because
    tests marked vcan only run where one exists (directly or inside the CI's VM)."""
    if not socketcan_available("vcan0"):
        pytest.fail("no vcan0 here: run the vcan tests with scripts/vcan-tests.sh")
    return "vcan0"


def udp_args(port: int) -> list[str]:
    """The bus options of a process on the test's own udp_multicast port."""
    return ["-i", "udp_multicast", "--bus-kwargs", f"port={port}"]


def scenario_file(path: Path, description: str, surface: str, duration_s: float, pedal: str, more: str = "") -> Path:
    """A 40 mph drum stop scenario written to ``path`` (``pedal``: its YAML mapping)."""
    path.write_text(f"description: {description}\nduration_s: {duration_s}\n{more}initial_speed_mps: 17.88\n"
                    f"pedal: {pedal}\nsurfaces: {{front: {surface}, rear: {surface}}}\n")
    return path


def run_py(args: list[str], timeout: float = 120, env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    """Run ``python ARGS`` from the project root; ``timeout`` is the host's, three times
    that in the software-emulated VM (a short CLI there was seen to take over 120 s to
    start while a lock-step loop kept both of its CPUs busy)."""
    if os.environ.get("ABS_EMULATED_GUEST"):
        timeout *= 3
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout, env=e, cwd=ROOT, **kw)


def wait_ready(proc: subprocess.Popen, ready: Path, timeout: float | None = None) -> None:
    """Wait until a started process wrote its ready file; fail at once (with its stderr)
    if it exits first, or after ``timeout`` seconds (60 s; 300 s in the software-emulated
    VM, where starting Python with numpy and cantools has been seen to take over 60 s
    while other processes start beside it)."""
    import time

    if timeout is None:
        timeout = 300.0 if os.environ.get("ABS_EMULATED_GUEST") else 60.0

    end = time.monotonic() + timeout
    while not ready.exists():
        if proc.poll() is not None:
            err = proc.stderr.read() if proc.stderr else ""
            pytest.fail(f"{proc.args[1:4]} exited ({proc.returncode}) before it was ready: {err[-1500:]}")
        if time.monotonic() > end:
            proc.kill()
            pytest.fail(f"{proc.args[1:4]} not ready after {timeout:g} s")
        time.sleep(0.05)


def pytest_collection_modifyitems(config, items):
    # where a vcan0 exists, nothing to do; elsewhere `-m vcan` is run by scripts/vcan-tests.sh in a VM
    return
