"""Installed like a user installs it: the wheel into a fresh venv with the base
dependencies only (no numba, no matplotlib), and into a bare ``--target`` folder.
The shipped DBC and configs are package data and are found from either."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from ..conftest import ROOT


def _run(cmd: list[str], timeout: float = 600, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("wheel")
    p = _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(ROOT), "-w", str(d)])
    if p.returncode != 0:  # no setuptools in this venv: build in isolation
        p = _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(ROOT), "-w", str(d)])
    assert p.returncode == 0, p.stderr[-2000:]
    (w,) = d.glob("abs_testcell-*.whl")
    return w


@pytest.fixture(scope="module")
def base_venv(tmp_path_factory, wheel) -> Path:
    """A venv with the wheel and its base dependencies only."""
    d = tmp_path_factory.mktemp("basevenv") / "v"
    venv.EnvBuilder(with_pip=True).create(d)
    py = d / "bin" / "python"
    p = _run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", str(wheel)])
    assert p.returncode == 0, p.stderr[-2000:]
    return d


def test_base_install_has_no_jit_and_no_plots(base_venv):
    p = _run([str(base_venv / "bin" / "python"), "-c", "import importlib.util as u; print(u.find_spec('numba'), u.find_spec('matplotlib'), u.find_spec('llvmlite'))"])
    assert p.stdout.split() == ["None", "None", "None"], p.stdout + p.stderr
    for cmd in ("abs-node", "plant-node", "abs-testcell"):
        v = _run([str(base_venv / "bin" / cmd), "--version"])
        assert v.returncode == 0 and v.stdout.strip().startswith(f"{cmd} 0."), v.stdout + v.stderr


def test_shipped_data_from_the_installed_wheel(base_venv, tmp_path):
    p = _run([str(base_venv / "bin" / "abs-testcell"), "scenarios"], cwd=tmp_path)  # not from the checkout
    assert p.returncode == 0, p.stderr
    assert "fig5_dry_slip010" in p.stdout and "bus_off_recovery" in p.stdout
    q = _run([str(base_venv / "bin" / "python"), "-c", "from abs_common.dbc import default_dbc_path; print(default_dbc_path())"], cwd=tmp_path)
    assert "site-packages/abs_common/data/dbc/abs_testcell.dbc" in q.stdout, q.stdout + q.stderr


def test_the_wheel_ships_every_tracked_dbc_and_config(wheel):
    """Every file git tracks under dbc/ and configs/ is package data in the wheel (a folder
    added later, such as configs/maps/, must not be forgotten in pyproject's package-data)."""
    import zipfile

    tracked = subprocess.run(["git", "ls-files", "dbc", "configs"], capture_output=True, text=True, cwd=ROOT, check=True).stdout.split()
    if not tracked:
        pytest.skip("not a git checkout")
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [f for f in tracked if f"abs_common/data/{f}" not in names]
    assert not missing, f"not in the wheel: {missing}"


def test_controller_commands_work_without_numba_and_matplotlib(base_venv, tmp_path, udp_port):
    from abs_testcell.inproc import run_inproc

    run = run_inproc("fig5_dry_slip010", tmp_path / "run")
    bin_ = base_venv / "bin"
    # replay, bit for bit, with its record; the test cell's report of it without plots
    p = _run([str(bin_ / "abs-node"), "replay", str(run.log_path), "--config", str(tmp_path / "run" / "abs_node.yaml"),
              "--bit-exact", "--out", str(tmp_path / "replay")], cwd=tmp_path)
    import can
    n_trig = sum(1 for m in can.LogReader(str(run.log_path)) if m.arbitration_id == 0x100)  # WHEEL_SPEEDS
    assert p.returncode == 0 and f"AGREE: {n_trig} commands" in p.stdout and "bit-exact yes" in p.stdout, p.stdout + p.stderr
    r = _run([str(bin_ / "abs-testcell"), "report", str(tmp_path / "replay" / "replay.log")], cwd=tmp_path)
    assert r.returncode == 0 and "efficiency 0.99" in r.stdout, r.stdout + r.stderr
    assert (tmp_path / "replay" / "report.json").exists()
    assert "report.png not written: matplotlib is not installed" in r.stderr
    # run on a real bus, answered by the emulator (pure Python, no JIT) in lock-step, and watched by monitor
    bus = ["-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}"]
    node = subprocess.Popen([str(bin_ / "abs-node"), "run", "--clock", "sim", "--summary", str(tmp_path / "node.json"), *bus],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    plant = subprocess.Popen([str(bin_ / "plant-node"), "run", "fig5_dry_slip010", *bus],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        mon = _run([str(bin_ / "abs-node"), "monitor", "--once", "--duration", "60", *bus], timeout=120, cwd=tmp_path)
        assert mon.returncode == 0 and "state " in mon.stdout, mon.stdout + mon.stderr
    finally:
        plant.send_signal(signal.SIGTERM)
        plant.communicate(timeout=60)
        node.send_signal(signal.SIGTERM)
        _, err = node.communicate(timeout=60)
    assert node.returncode == 0, err
    assert "robust law (kv*dt 0.1133), sim clock" in err and "state " in err


def test_target_install_finds_its_data(wheel, tmp_path):
    """A bare ``pip install --target`` (no venv, no share/ folder): data from the package."""
    t = tmp_path / "t"
    p = _run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(t), str(wheel)])
    assert p.returncode == 0, p.stderr
    env = dict(os.environ, PYTHONPATH=str(t))
    q = _run([sys.executable, "-c", "import abs_common.dbc as d, plant_node.config as c; print(d.default_dbc_path()); print(c.scenarios_dir())"],
             cwd=tmp_path, env=env)
    assert q.returncode == 0, q.stderr
    assert all(line.startswith(str(t)) for line in q.stdout.split()), q.stdout
