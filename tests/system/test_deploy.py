"""Deployment: the systemd units, the install script, the CAN link script, the service
protocol (sd_notify, watchdog) and the real-time options, granted and refused."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from abs_node.config import load_abs

from ..conftest import ROOT

DEPLOY = ROOT / "deploy"
ENV = Path(sys.executable).parent.parent  # the environment the tests run in has abs-node installed


def install(tmp_path: Path) -> dict[str, Path]:
    dirs = {"PREFIX": tmp_path / "opt", "ETC": tmp_path / "etc", "UNITDIR": tmp_path / "units"}
    env = dict(os.environ, ENV=str(ENV), **{k: str(v) for k, v in dirs.items()})
    p = subprocess.run(["sh", str(DEPLOY / "install.sh")], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    return dirs


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    return install(tmp_path_factory.mktemp("deploy"))


def verify(unit: Path) -> subprocess.CompletedProcess:
    if not shutil.which("systemd-analyze"):
        pytest.fail("systemd-analyze is missing: scripts/setup.sh installs it (apt-get install systemd)")
    return subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)


def test_units_pass_systemd_analyze_verify(installed):
    units = installed["UNITDIR"]
    for name in ("abs-node", "can-link"):
        inst = units / f"{name}@can0.service"  # verify an instance of each template
        inst.unlink(missing_ok=True)
        inst.symlink_to(units / f"{name}@.service")
        p = verify(inst)
        assert p.returncode == 0 and not p.stderr.strip(), p.stderr
    text = (units / "abs-node@.service").read_text()
    assert f"ExecStart={ENV}/bin/abs-node -v run --config {installed['ETC']}/abs_node.yaml --interface socketcan --channel %i" in text
    for key in ("Type=notify", "Restart=on-failure", "WatchdogSec=", "LimitRTPRIO=", "LimitMEMLOCK=infinity", "StandardError=journal"):
        assert key in text


def test_verify_catches_a_broken_unit(installed, tmp_path):
    """The check above has teeth: a bad directive and a missing binary fail it."""
    bad = tmp_path / "abs-node@can0.service"
    text = (installed["UNITDIR"] / "abs-node@.service").read_text()
    bad.write_text(text.replace("Restart=on-failure", "Restart=sometimes").replace(f"{ENV}/bin/abs-node", "/nonexistent/abs-node"))
    p = verify(bad)
    assert p.returncode != 0 and "restart" in p.stderr.lower() and "/nonexistent/abs-node" in p.stderr


def test_installed_config_and_link_settings(installed):
    cfg = load_abs(installed["ETC"] / "abs_node.yaml")
    assert cfg.clock == "wall" and cfg.realtime.sched_fifo and cfg.realtime.lock_memory and cfg.realtime.priority == 80
    env = (installed["ETC"] / "can-link.env").read_text()
    assert "BITRATE=500000" in env and "RESTART_MS=100" in env and "TXQUEUELEN=1000" in env
    assert os.access(installed["PREFIX"] / "bin" / "can-link", os.X_OK)
    # the installer keeps a config the user edited
    (installed["ETC"] / "abs_node.yaml").write_text("period_ms: 5.0\n")
    env2 = dict(os.environ, ENV=str(ENV), **{k: str(v) for k, v in installed.items()})
    subprocess.run(["sh", str(DEPLOY / "install.sh")], check=True, capture_output=True, env=env2)
    assert (installed["ETC"] / "abs_node.yaml").read_text() == "period_ms: 5.0\n"


def test_can_link_script_errors_are_one_line():
    p = subprocess.run(["sh", str(DEPLOY / "can-link.sh")], capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.strip() == "usage: can-link up|down IFACE"
    p = subprocess.run(["sh", str(DEPLOY / "can-link.sh"), "up", "can9"], capture_output=True, text=True)
    assert p.returncode == 1 and p.stderr.strip().startswith("error: no CAN interface can9")


def test_networkd_files_name_the_can_settings():
    net = (DEPLOY / "80-can.network").read_text()
    link = (DEPLOY / "80-can.link").read_text()
    assert "[CAN]" in net and "BitRate=500K" in net and "RestartSec=100ms" in net
    assert "TransmitQueueLength=1000" in link


# ---------------------------------------------------------------- the service protocol


def _node(tmp_path, udp_port, *extra, env=None, user=None):
    ready = tmp_path / "ready"
    cmd = [sys.executable, "-m", "abs_node.cli", "run", "-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}",
           "--ready-file", str(ready), *extra]
    if user:
        # no RLIMIT_RTPRIO, the default 8 MiB RLIMIT_MEMLOCK: what a plain user has without the unit's limits
        cmd = ["prlimit", "--rtprio=0:0", "--memlock=8388608:8388608",
               "setpriv", f"--reuid={user}", f"--regid={user}", "--clear-groups", "--inh-caps=-all", *cmd]
    p = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, text=True, env=dict(os.environ, **(env or {})))
    for _ in range(300):
        if ready.exists() or p.poll() is not None:
            break
        time.sleep(0.05)
    assert ready.exists(), p.stderr.read() if p.poll() is not None else "no ready file"
    return p


def test_sd_notify_ready_status_watchdog_and_stopping(tmp_path, udp_port):
    """systemd's notify protocol, spoken to a real unix datagram socket as systemd would
    listen on it: READY=1 with a STATUS once the bus is open, WATCHDOG=1 at least every
    half WatchdogSec while the loop runs, STOPPING=1 on SIGTERM."""
    path = tmp_path / "notify.sock"
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(str(path))
    srv.settimeout(10)
    p = _node(tmp_path, udp_port, env={"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "400000"})
    try:
        msgs = []
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            msgs.append((time.monotonic(), srv.recv(4096).decode()))
        p.terminate()
        _, err = p.communicate(timeout=30)
        while True:
            try:
                srv.settimeout(1)
                msgs.append((time.monotonic(), srv.recv(4096).decode()))
            except TimeoutError:
                break
    finally:
        if p.poll() is None:
            p.kill()
        srv.close()
    assert p.returncode == 0, err
    texts = [m for _, m in msgs]
    assert texts[0].startswith("READY=1\nSTATUS=robust law on udp_multicast")
    pings = [t for t, m in msgs if m == "WATCHDOG=1"]
    assert len(pings) >= 6 and max(b - a for a, b in zip(pings, pings[1:])) < 0.4
    assert texts[-1] == "STOPPING=1"


# ---------------------------------------------------------------- real-time options


def _summary(err: str) -> str:
    return [ln for ln in err.splitlines() if ln.startswith("abs-node:")][-1]


@pytest.mark.skipif(os.geteuid() != 0, reason="granting SCHED_FIFO and mlockall needs root (or the unit's limits)")
def test_realtime_options_granted(tmp_path, udp_port):
    p = _node(tmp_path, udp_port, "--sched-fifo", "20", "--cpu", "0", "--lock-memory")
    try:
        time.sleep(0.3)
        assert os.sched_getscheduler(p.pid) == os.SCHED_FIFO
        assert os.sched_getparam(p.pid).sched_priority == 20
        assert os.sched_getaffinity(p.pid) == {0}
        status = Path(f"/proc/{p.pid}/status").read_text()
        locked_kb = int(next(ln for ln in status.splitlines() if ln.startswith("VmLck:")).split()[1])
        assert locked_kb > 10_000  # the whole interpreter is locked in memory
        p.terminate()
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert "real time: granted: cpu 0, SCHED_FIFO 20, locked memory, gc frozen" in _summary(err)
    assert "refused" not in err


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("setpriv"), reason="needs root to drop to an unprivileged user")
def test_realtime_options_refused_with_one_warning(udp_port):
    """As an unprivileged user without RLIMIT_RTPRIO: one warning names what was refused,
    and the node runs on (and still stops cleanly)."""
    d = Path(tempfile.mkdtemp(prefix="abs-rt-"))
    d.chmod(0o777)
    try:
        p = _node(d, udp_port, "--sched-fifo", "20", "--lock-memory", user="65534",
                  env={"HOME": str(d), "MPLCONFIGDIR": str(d), "PYTHONDONTWRITEBYTECODE": "1"})
        try:
            time.sleep(0.3)
            assert p.poll() is None, "the node must run on"
            assert os.sched_getscheduler(p.pid) == os.SCHED_OTHER
            p.terminate()
            _, err = p.communicate(timeout=30)
        finally:
            if p.poll() is None:
                p.kill()
    finally:
        shutil.rmtree(d, ignore_errors=True)
    assert p.returncode == 0, err
    warnings = [ln for ln in err.splitlines() if "refused" in ln and "WARNING" in ln]
    assert len(warnings) == 1, err
    assert "SCHED_FIFO 20 (not permitted)" in warnings[0] and "locked memory" in warnings[0]
    assert "granted: gc frozen; refused: SCHED_FIFO 20 (not permitted), locked memory" in _summary(err)


# ---------------------------------------------------------------- the systemd VM check


def test_the_systemd_vm_tests_run_in_ci_and_only_in_their_vm():
    """CI (scripts/test.sh, from .ci/run) runs the deployment under systemd as PID 1 in a
    VM of its own; here, without systemd as PID 1 in that VM, tests/vm is not collected
    (those tests install units and change the machine)."""
    assert "bash scripts/systemd-vm-check.sh" in (ROOT / "scripts" / "test.sh").read_text()
    assert "bash scripts/test.sh" in (ROOT / ".ci" / "run").read_text()
    env = {k: v for k, v in os.environ.items() if k != "ABS_SYSTEMD_GUEST"}
    p = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", "tests/vm"],
                       cwd=ROOT, capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 5 and "no tests collected" in p.stdout, p.stdout  # 5: nothing collected
    p = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", "tests/vm"],
                       cwd=ROOT, capture_output=True, text=True, env=dict(env, ABS_SYSTEMD_GUEST="1"), timeout=120)
    assert p.returncode == 0 and "test_watchdog_restarts_a_stopped_loop_and_the_plant_fails_safe" in p.stdout, p.stdout


def test_install_refuses_an_interpreter_the_service_user_cannot_run(tmp_path):
    """A venv under a directory closed to others (pytest's tmp_path is 0700, as /root is for
    a pyenv Python there): the unit's dynamic user would fail with 203/EXEC; the installer
    says so in one line and installs nothing."""
    if os.geteuid() != 0 or not shutil.which("runuser"):
        pytest.skip("the check runs as root, with runuser")
    closed = tmp_path / "closed"
    (closed / "venv" / "bin").mkdir(parents=True)
    closed.chmod(0o700)
    (closed / "venv" / "bin" / "python").symlink_to(sys.executable)
    (closed / "venv" / "bin" / "abs-node").write_text(f"#!{closed}/venv/bin/python\n")
    (closed / "venv" / "bin" / "abs-node").chmod(0o755)
    dirs = {"PREFIX": tmp_path / "opt", "ETC": tmp_path / "etc", "UNITDIR": tmp_path / "units"}
    env = dict(os.environ, ENV=str(closed / "venv"), **{k: str(v) for k, v in dirs.items()})
    p = subprocess.run(["sh", str(DEPLOY / "install.sh")], capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 1 and p.stderr.count("\n") == 1, p.stderr
    assert p.stderr.startswith(f"error: {closed}/venv/bin/python: an unprivileged user (the service's) cannot run it"), p.stderr
    assert not dirs["UNITDIR"].exists()
