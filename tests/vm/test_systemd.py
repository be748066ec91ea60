"""The deployment under systemd as PID 1: the README's steps, then the service's life.

Runs only inside the VM of scripts/systemd-vm-check.sh (virtme-ng --systemd on this
machine's files, software-emulated): root, systemd as PID 1, nothing of it left on the
host. The guest sees the host's files read-only; the machine fixture gives /etc, /opt,
/var and /tmp a writable layer in the guest's memory (overlayfs), as any Linux box has
them, so that the README's steps run as written:

    ENV=<the checkout's venv> deploy/install.sh
    systemctl enable --now can-link@vcan0 abs-node@vcan0
    plant-node run <scenario> --realtime -i socketcan -c vcan0

and then: the unit active (running) through READY=1, its STATUS and journal; the
real-time grants seen in /proc; a short stop of the loop (frames wait in the kernel's
receive queue: late from their kernel timestamps); the systemd watchdog restarting a
stopped loop while the plant falls back to passive valves; the freshness of
authenticated commands across restarts; systemctl stop; a crash and a crash loop.

Each test appends what it saw to $ABS_VM_RESULTS/evidence.log (the CI log shows it).
Tests run in file order and build on the one before (one machine, one service).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from abs_common.bus import BusSpec, open_bus
from abs_common.dbc import load_contract

from ..conftest import ROOT

pytestmark = pytest.mark.systemd_vm

UNIT = "abs-node@vcan0.service"
LINK = "can-link@vcan0.service"
RES = Path(os.environ.get("ABS_VM_RESULTS", "/tmp"))
VENV = Path(sys.executable).parent.parent
ETC = Path("/etc/abs-node")
STATE = Path("/var/lib/abs-node")  # StateDirectory= (with DynamicUser a link to /var/lib/private/abs-node)
START_S = 300.0  # Python with numpy and cantools starting in the emulated guest: tens of seconds, seen over 60
WATCHDOG_S, RESTART_S, STOP_TIMEOUT_S = 2.0, 1.0, 5.0  # the unit's WatchdogSec, RestartSec, TimeoutStopSec
SLACK_S = 1.5  # systemd and the emulated guest's scheduling on top of the unit's figures
C = load_contract()
ID = {n: C.message(n).frame_id for n in ("VALVE_CMD", "VALVE_CMD_AUTH", "ABS_STATUS", "ABS_TIMING", "PLANT_TRUTH")}
NAME = {v: k for k, v in ID.items()}


def note(*lines: str) -> None:
    text = "\n".join(lines)
    print(text)
    with open(RES / "evidence.log", "a") as f:
        f.write(text + "\n")


def sh(cmd: str, check: bool = True, timeout: float = 600) -> subprocess.CompletedProcess:
    p = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=timeout)
    if check:
        assert p.returncode == 0, f"{cmd}: exit {p.returncode}: {p.stderr.strip()[-1500:]}"
    return p


def show(*props: str, unit: str = UNIT) -> dict[str, str]:
    out = sh(f"systemctl show {unit} " + " ".join(f"-p {p}" for p in props)).stdout
    return dict(line.split("=", 1) for line in out.splitlines() if "=" in line)


def main_pid() -> int:
    return int(show("MainPID")["MainPID"])


def mono() -> float:
    return time.monotonic()


def wait_for(what: str, pred, timeout: float, every: float = 0.1):
    end = mono() + timeout
    while mono() < end:
        v = pred()
        if v:
            return v
        time.sleep(every)
    pytest.fail(f"{what}: not within {timeout:g} s; {UNIT}: {show('ActiveState', 'SubState', 'Result', 'MainPID', 'NRestarts')}")


def journal(since_s: float = 0.0, unit: str = UNIT) -> list[tuple[float, str, str]]:
    """(monotonic s, who, message) of the unit's journal: systemd's lines about it and its own output."""
    out = sh(f"journalctl -u {unit} -o json --no-pager --output-fields=MESSAGE,_PID,SYSLOG_IDENTIFIER,__MONOTONIC_TIMESTAMP").stdout
    rows = []
    for line in out.splitlines():
        try:
            e = json.loads(line)
        except ValueError:
            continue
        t = int(e.get("__MONOTONIC_TIMESTAMP", 0)) / 1e6
        msg = e.get("MESSAGE")
        if isinstance(msg, list):  # non-UTF-8 bytes
            msg = bytes(msg).decode(errors="replace")
        if t >= since_s and msg is not None:
            rows.append((t, e.get("SYSLOG_IDENTIFIER", ""), str(msg)))
    return rows


def first(rows, pattern: str, after: float = 0.0):
    rx = re.compile(pattern)
    for t, who, m in rows:
        if t >= after and rx.search(m):
            return t, m
    return None


class Recorder:
    """The frames of interest on vcan0 with the kernel's receive time (monotonic s)."""

    def __init__(self) -> None:
        self.bus, _ = open_bus(BusSpec("socketcan", "vcan0", None, {"can_filters": [{"can_id": i, "can_mask": 0x7FF} for i in ID.values()]},
                                       receive_buffer=8 << 20))
        self.offset = time.time() - time.monotonic()
        self.frames: list[tuple[float, int, bytes]] = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            m = self.bus.recv(0.2)
            if m is not None and not m.is_error_frame:
                with self.lock:
                    self.frames.append((m.timestamp - self.offset, m.arbitration_id, bytes(m.data)))

    def between(self, name: str, t0: float = 0.0, t1: float = 1e18) -> list[tuple[float, dict]]:
        fid = ID[name]
        with self.lock:
            sel = [(t, d) for t, i, d in self.frames if i == fid and t0 <= t < t1]
        return [(t, C.db.decode_message(fid, d, decode_choices=False)) for t, d in sel]

    def raw(self, name: str, t0: float = 0.0, t1: float = 1e18) -> list[tuple[float, bytes]]:
        fid = ID[name]
        with self.lock:
            return [(t, d) for t, i, d in self.frames if i == fid and t0 <= t < t1]

    def close(self) -> None:
        self.stop.set()
        self.th.join(5)
        self.bus.shutdown()


# ---------------------------------------------------------------- the machine


def _mounts_below(path: str) -> list[str]:
    out = []
    for line in Path("/proc/self/mountinfo").read_text().splitlines():
        mnt = line.split()[4].replace("\\040", " ")
        if mnt.startswith(path.rstrip("/") + "/"):
            out.append(mnt)
    return sorted(out, key=len)


def make_writable(path: str) -> str:
    """A writable layer (overlayfs, upper in the guest's /run) over ``path``, keeping the
    mounts below it (the result directory, virtme-ng's /etc/fstab)."""
    probe = Path(path, ".abs-vm-writable")
    try:
        probe.touch()
        probe.unlink()
        return f"{path}: writable"
    except OSError:
        pass
    base = Path("/run/abs-vm-overlay", path.strip("/").replace("/", "_"))
    (base / "upper").mkdir(parents=True, exist_ok=True)
    (base / "work").mkdir(parents=True, exist_ok=True)
    keep = []
    for i, sub in enumerate(_mounts_below(path)):
        k = base / f"keep{i}"
        if Path(sub).is_dir():
            k.mkdir(exist_ok=True)
        else:  # a file or a device (virtme-ng's /etc/fstab is /dev/null bound over it)
            k.touch()
        sh(f"mount --bind '{sub}' '{k}'")
        keep.append((sub, k))
    sh(f"mount -t overlay overlay -o lowerdir={path},upperdir={base}/upper,workdir={base}/work {path}")
    for sub, k in keep:
        sh(f"mount --bind '{k}' '{sub}' && umount '{k}'")
    probe.touch()
    probe.unlink()
    return f"{path}: overlay in memory" + (f" (kept {', '.join(s for s, _ in keep)})" if keep else "")


@pytest.fixture(scope="module")
def machine():
    assert Path("/proc/1/comm").read_text().strip() == "systemd", "PID 1 is not systemd"
    # (not --wait: this machine's own services, e.g. a slow e2scrub_reap, may still be starting)
    state = sh("systemctl is-system-running", check=False).stdout.strip()
    assert state in ("running", "degraded", "starting"), f"system state {state!r}"
    assert sh("systemctl is-active basic.target", check=False).stdout.strip() == "active"
    failed = sh("systemctl --failed --no-legend --plain", check=False).stdout.strip()
    # systemd sets up a unit's credentials in a namespace of their own and moves the mount to
    # /run/credentials, which reaches the unit only where / is a shared mount (as systemd makes it
    # at boot on a normal machine; not here, where a shell mounted the root before exec'ing it)
    prop = sh("findmnt -no PROPAGATION /run").stdout.strip()
    if "shared" not in prop:
        sh("mount --make-rshared /")
    made = [f"/run: propagation {prop}" + ("" if "shared" in prop else " -> made shared (mount --make-rshared /)")]
    made += [make_writable(d) for d in ("/etc", "/opt", "/var", "/tmp")]
    sh("systemctl daemon-reload")
    # PID 1 at debug level: it logs each notification it gets (READY=1, STATUS=, WATCHDOG=1, STOPPING=1)
    sh("systemd-analyze log-level debug")
    note("### the machine",
         f"PID 1: {Path('/proc/1/comm').read_text().strip()}, {sh('systemctl --version').stdout.splitlines()[0]}, kernel {os.uname().release}",
         f"system state: {state} ({failed or 'no failed units'})", *made)
    yield
    sh("systemd-analyze log-level info", check=False)


@pytest.fixture(scope="module")
def installed(machine):
    t0 = mono()
    # README step 2, with an environment that already has the package (no PyPI in the VM)
    p = sh(f"ENV={VENV} sh {ROOT}/deploy/install.sh")
    # the user's edits: pin the loop to CPU 1, authenticated commands with a key the unit passes
    cfg = ETC / "abs_node.yaml"
    text = cfg.read_text()
    assert "cpu: null" in text and "authenticate_commands: false" in text
    assert "recovery: latched" in text and "\nwire:" not in text
    cfg.write_text(
        text.replace("cpu: null", "cpu: 1").replace("authenticate_commands: false", "authenticate_commands: true")
        .replace("period_ms: 5.0", "period_ms: 15.0")
        # the emulated guest is about ten times slower than a machine this config is for: a 15 ms
        # period (as the shipped *_15ms scenarios; at 5 ms the emulated plant falls seconds behind),
        # the loop overruns its 2 ms deadline all the time (counted, not a fault here) and the plant's
        # frames come late
        .replace("recovery: latched", "recovery: latched\n  overrun_cycles: 1000000") + "\nwire:\n  timeout_cycles: 20\n"
    )
    sh(f"install -m 600 {ROOT}/configs/keys/demo_cmd.key {ETC}/cmd.key")
    dropin = Path("/etc/systemd/system/abs-node@.service.d")
    dropin.mkdir(parents=True, exist_ok=True)
    (dropin / "key.conf").write_text("[Service]\nLoadCredential=cmd.key:/etc/abs-node/cmd.key\n")
    extra = ""
    if str(VENV.resolve()).startswith("/tmp/"):
        # a checkout under /tmp (a test machine's): PrivateTmp= hides it from the service; bind it
        # into the service's private /tmp (an installation in /opt needs nothing of the kind)
        (dropin / "checkout-in-tmp.conf").write_text(f"[Service]\nBindReadOnlyPaths={ROOT}\n")
        extra = f"; the checkout is under /tmp: drop-in BindReadOnlyPaths={ROOT}"
    sh("systemctl daemon-reload")
    note("### install (README step 2)", f"$ ENV={VENV} deploy/install.sh   ({mono() - t0:.1f} s)", *p.stdout.strip().splitlines(),
         f"edits: {cfg}: cpu: 1, security.authenticate_commands: true (for the emulated guest: period_ms 15, supervisor.overrun_cycles 1000000, wire.timeout_cycles 20); {ETC}/cmd.key (600); drop-in {dropin}/key.conf: LoadCredential=cmd.key:/etc/abs-node/cmd.key{extra}")
    return cfg


@pytest.fixture(scope="module")
def service(installed):
    """README step 3 and the plant: ``systemctl enable --now``, then the emulator on vcan0."""
    t0 = mono()
    p = sh("systemctl enable --now can-link@vcan0 abs-node@vcan0", timeout=900)
    t_enabled = mono()
    rec = Recorder()
    scen = RES / "systemd_vm_cell.yaml"
    scen.write_text(
        "description: \"the systemd VM test: the cell at speed, braked for a while every 16 s, authenticated commands\"\n"
        "period_ms: 15.0\nduration_s: 3600.0\nend: duration\ninitial_speed_mps: 17.88\n"
        "pedal: {apply_at_s: 2.0, ramp_s: 0.05, release_at_s: 4.0, repeat_s: 16.0, respin_s: 5.0}\n"
        "surfaces: {front: dry_drum, rear: dry_drum}\n"
        f"plant:\n  security: {{authenticate_commands: true, key_file: {ROOT}/configs/keys/demo_cmd.key}}\n"
    )
    ready = RES / "plant.ready"
    ready.unlink(missing_ok=True)
    plant_log = open(RES / "plant.err", "w")
    plant = subprocess.Popen(
        [str(VENV / "bin" / "plant-node"), "run", str(scen), "--realtime", "-i", "socketcan", "-c", "vcan0",
         "--ready-file", str(ready), "--summary", str(RES / "plant.json")],
        stdout=subprocess.DEVNULL, stderr=plant_log, cwd=ROOT,
    )
    box = {"plant": plant, "rec": rec, "t_start": t0, "t_enabled": t_enabled, "enable_out": p.stdout + p.stderr}
    try:
        yield box
    finally:
        plant.send_signal(signal.SIGINT)
        try:
            plant.wait(120)
        except subprocess.TimeoutExpired:
            plant.kill()
        plant_log.close()
        rec.close()


def abs_states(rec: Recorder, t0: float, t1: float = 1e18) -> list[tuple[float, str, str]]:
    return [(t, C.choice_name("ABS_STATUS", "State", int(d["State"])), C.choice_name("ABS_STATUS", "FaultCode", int(d["FaultCode"])))
            for t, d in rec.between("ABS_STATUS", t0, t1)]


def wait_state(rec: Recorder, states: tuple[str, ...], after: float, timeout: float) -> float:
    def seen():
        for t, s, _ in abs_states(rec, after):
            if s in states:
                return t
        return None
    return wait_for(f"ABS_STATUS {'/'.join(states)}", seen, timeout, 0.5)


def wait_active_running(after_pid: int | None, timeout: float = START_S) -> int:
    """Wait until the unit runs a process other than ``after_pid`` that sent READY=1."""
    def ok():
        s = show("ActiveState", "SubState", "MainPID")
        pid = int(s["MainPID"])
        return pid if s["ActiveState"] == "active" and s["SubState"] == "running" and pid and pid != after_pid else None
    return wait_for("active (running)", ok, timeout, 0.2)


# ---------------------------------------------------------------- the tests, in order


def test_enable_now_reaches_active_running_through_ready(service):
    rec = service["rec"]
    s = show("ActiveState", "SubState", "Type", "NotifyAccess", "WatchdogUSec", "StatusText", "MainPID", "User",
             "DynamicUser", "ExecMainStartTimestampMonotonic")
    # Type=notify: systemctl start returns once the node sent READY=1
    assert s["Type"] == "notify" and s["ActiveState"] == "active" and s["SubState"] == "running", s
    assert s["WatchdogUSec"] in ("2s", "2000000")
    assert s["StatusText"].startswith("robust law on socketcan vcan0") and "SCHED_FIFO 80" in s["StatusText"], s["StatusText"]
    link = show("ActiveState", "SubState", "Result", unit=LINK)
    assert link["ActiveState"] == "active" and link["SubState"] == "exited" and link["Result"] == "success", link
    assert "qlen 1000" in sh("ip link show vcan0").stdout
    enabled = sh("systemctl is-enabled can-link@vcan0 abs-node@vcan0").stdout.split()
    assert enabled == ["enabled", "enabled"]
    status = sh(f"systemctl status --no-pager -n 0 {UNIT}", check=False).stdout
    assert re.search(r"Active: active \(running\)", status) and "Status: \"robust law on socketcan vcan0" in status, status
    pid = int(s["MainPID"])
    j = journal()
    ready = first(j, rf"Got notification message from PID {pid} \(READY=1")
    assert ready, "no READY=1 from the main process in PID 1's debug log"
    own = [m for _, who, m in j if who == "abs-node-vcan0"]
    assert any(m.startswith("abs_common.bus: INFO: bus: socketcan vcan0") for m in own), own[:20]
    # the node waits in INIT until the plant's frames come, then READY (or ACTIVE while braked)
    t_ready = wait_state(rec, ("READY", "ACTIVE"), service["t_enabled"], START_S)
    assert service["plant"].poll() is None, (RES / "plant.err").read_text()[-2000:]
    note("### README step 3: systemctl enable --now can-link@vcan0 abs-node@vcan0",
         f"returned after {service['t_enabled'] - service['t_start']:.1f} s (Type=notify: once READY=1 came)",
         *[l for l in service["enable_out"].strip().splitlines()],
         f"is-enabled: {' '.join(enabled)}; {LINK}: {link['ActiveState']} ({link['SubState']}); vcan0: qlen 1000",
         "$ systemctl status abs-node@vcan0", *status.rstrip().splitlines()[:12],
         f"PID 1: {ready[1][:160]}",
         "$ journalctl -u abs-node@vcan0 (the node's lines)", *own[:8],
         f"the plant started; ABS_STATUS READY/ACTIVE on the bus {t_ready - service['t_enabled']:.1f} s after enable returned")


def test_realtime_grants_seen_from_inside_the_service(service):
    pid = main_pid()
    sched = Path(f"/proc/{pid}/sched").read_text()
    status = Path(f"/proc/{pid}/status").read_text()
    limits = Path(f"/proc/{pid}/limits").read_text()
    field = lambda text, key: re.search(rf"^{re.escape(key)}\s*:?\s*(.+)$", text, re.M).group(1).strip()  # noqa: E731
    assert field(sched, "policy") == "1", sched  # SCHED_FIFO
    assert field(sched, "prio") == str(99 - 80), sched  # the kernel's number for real-time priority 80
    assert field(status, "Cpus_allowed_list") == "1"
    vmlck = int(field(status, "VmLck").split()[0])
    vmrss = int(field(status, "VmRSS").split()[0])
    assert vmlck > 0.9 * vmrss and vmlck > 20_000, (vmlck, vmrss)  # mlockall: all of it resident and locked
    assert re.search(r"Max realtime priority\s+95\s+95", limits) and re.search(r"Max locked memory\s+unlimited\s+unlimited", limits)
    uid = int(field(status, "Uid").split()[0])
    assert uid != 0  # DynamicUser: not root
    chrt = sh(f"chrt -p {pid}").stdout.strip().splitlines()
    note("### real time, as the running service has it",
         f"/proc/{pid}/sched: policy {field(sched, 'policy')} (SCHED_FIFO), prio {field(sched, 'prio')} (= 99 - 80)", *chrt,
         f"/proc/{pid}/status: Cpus_allowed_list {field(status, 'Cpus_allowed_list')}, VmLck {vmlck} kB of VmRSS {vmrss} kB, Uid {uid} (DynamicUser)",
         f"/proc/{pid}/limits: " + "; ".join(" ".join(l.split()) for l in limits.splitlines() if "realtime priority" in l or "locked memory" in l),
         f"StatusText: {show('StatusText')['StatusText']}")


def test_watchdog_restarts_a_stopped_loop_and_the_plant_fails_safe(service):
    rec = service["rec"]
    pid = main_pid()
    fresh_before = int((STATE / "freshness").read_text())
    n0 = int(show("NRestarts")["NRestarts"])
    time.sleep(1.0)
    t_stop = mono()
    os.kill(pid, signal.SIGSTOP)
    new = wait_active_running(pid)
    t_up = mono()
    s = show("NRestarts", "ExecMainStartTimestampMonotonic", "Result")
    t_exec = int(s["ExecMainStartTimestampMonotonic"]) / 1e6
    service["fresh"] = [(fresh_before, int((STATE / "freshness").read_text()))]
    j = journal(t_stop - 1)
    wd = first(j, r"Watchdog timeout \(limit 2s\)")
    killed = first(j, r"Main process exited, code=(dumped|killed), status=6/ABRT")
    sched = first(j, r"Scheduled restart job, restart counter is at")
    assert wd and killed and sched, [m for _, _, m in j if "abs-node" in m or "Watchdog" in m][:20]
    t_wd, t_killed, t_sched = wd[0], killed[0], sched[0]
    assert int(s["NRestarts"]) == n0 + 1
    # the watchdog: 2 s after the last ping (the loop pings every second), so 1 to 2 s after the stop
    assert t_wd - t_stop <= WATCHDOG_S + SLACK_S
    # restart: RestartSec after the process is gone
    assert RESTART_S - 0.1 <= t_exec - t_killed <= RESTART_S + SLACK_S
    assert t_exec - t_stop <= WATCHDOG_S + RESTART_S + 2 * SLACK_S
    # meanwhile: no commands, the plant's valves fail safe (passive) after its 3 periods
    last_cmd = max(t for t, _ in rec.raw("VALVE_CMD", t_stop - 1.0, t_stop + 0.05))
    assert not rec.raw("VALVE_CMD", t_stop + 0.05, t_exec)
    truth = rec.between("PLANT_TRUTH", last_cmd, t_exec)
    failsafe = [t for t, d in truth if d["ValveFailsafe_F"] == 1 and d["ValveFailsafe_R"] == 1]
    # passive while the node is gone, and until the new process commands again. The plant
    # counts its 3 periods in the cycles in which it reads its receive queue: at this
    # scenario's 15 ms the passive PLANT_TRUTH is the 4th after the last command when the
    # plant reads at once, but the emulated guest's plant reads late by a varying number of
    # periods (seen: 5 and 12 frames, its cycles up to 1.4 s late), so the count is in the
    # note; the 3 periods themselves are asserted on the host (tests/unit/test_physics.py,
    # tests/loop/test_fault_matrix.py)
    assert failsafe, truth[:5]
    n_before = sum(1 for t, _ in truth if t < failsafe[0])
    assert failsafe[0] < t_exec
    assert all(d["ValveFailsafe_F"] == 1 for t, d in truth if t > failsafe[0])
    # and control resumes: the new process commands the valves again, READY/ACTIVE on the bus
    # (from the new process's exec: its first READY frames can come before systemd reports
    # READY=1, seen 0.75 s before it in the emulated guest)
    t_back = wait_state(rec, ("READY", "ACTIVE"), t_exec, START_S)
    wait_for("the plant applying commands again", lambda: any(d["ValveFailsafe_F"] == 0 for _, d in rec.between("PLANT_TRUTH", t_back)), 30, 0.5)
    t_cmd = min(t for t, _ in rec.raw("VALVE_CMD", t_exec))
    t_fs0 = min(t for t, d in rec.between("PLANT_TRUTH", t_exec) if d["ValveFailsafe_F"] == 0)
    fresh_after = int((STATE / "freshness").read_text())
    service["fresh"] = [(fresh_before, fresh_after)]
    note("### watchdog: SIGSTOP to the loop (t = 0)",
         f"last VALVE_CMD of PID {pid}: {last_cmd - t_stop:+.2f} s; plant ValveFailsafe=1 (passive valves) from {failsafe[0] - t_stop:+.2f} s "
         f"(PLANT_TRUTH number {n_before + 1} after that command)",
         f"{wd[1]}  at {t_wd - t_stop:+.2f} s",
         f"{killed[1]}  at {t_killed - t_stop:+.2f} s",
         f"{sched[1]}  at {t_sched - t_stop:+.2f} s",
         f"new process PID {new} exec'd at {t_exec - t_stop:+.2f} s (WatchdogSec 2 + RestartSec 1 = 3 s), READY=1 (active running) at {t_up - t_stop:+.2f} s",
         f"its first VALVE_CMD at {t_cmd - t_stop:+.2f} s, plant ValveFailsafe=0 again at {t_fs0 - t_stop:+.2f} s, ABS_STATUS READY/ACTIVE at {t_back - t_stop:+.2f} s",
         f"NRestarts {n0} -> {s['NRestarts']}; freshness file {fresh_before} -> {fresh_after}")


def test_freshness_file_survives_the_restart(service):
    """The new process continues ahead of the freshness values the old one used: the
    file it reserved from, and the values on the bus (never repeated, never back)."""
    rec = service["rec"]
    (before, after), = service["fresh"]
    assert after > before  # the new process reserved its block beyond the old one's
    fv = [int(d["FreshnessLow"]) for _, d in rec.between("VALVE_CMD_AUTH")]
    assert len(fv) > 100
    steps = [(b - a) % 65536 for a, b in zip(fv, fv[1:])]
    assert all(0 < s < 32768 for s in steps), [s for s in steps if not 0 < s < 32768][:5]
    jumps = [s for s in steps if s > 1]
    assert jumps and max(jumps) <= 4096, jumps  # a restart skips to the reserved block's end
    link = os.readlink(STATE) if STATE.is_symlink() else str(STATE)
    note("### freshness across the restart",
         f"{STATE} -> {link}: reserved {before} before the watchdog restart, {after} after",
         f"VALVE_CMD_AUTH.FreshnessLow on the bus: {len(fv)} frames, every step ahead (1..32767 mod 2^16), jumps at restarts: {jumps}")


def test_frames_that_wait_in_the_receive_queue_are_late(service):
    """The loop stopped for 0.25 s (below the watchdog's 2 s): the trigger frames wait in
    the socket's receive queue, and their kernel timestamps make the cycles that answer
    them late (ABS_TIMING.LateCycles), although the loop answers each at once."""
    rec = service["rec"]
    pid = main_pid()
    time.sleep(1.0)
    t0 = mono()
    before = rec.between("ABS_TIMING", t0 - 1.0, t0)
    assert before, "no ABS_TIMING"
    late0 = int(before[-1][1]["LateCycles"])
    os.kill(pid, signal.SIGSTOP)
    time.sleep(0.25)
    os.kill(pid, signal.SIGCONT)
    time.sleep(2.0)
    after = rec.between("ABS_TIMING", t0 + 0.3, mono())
    assert after and main_pid() == pid
    late1 = int(after[-1][1]["LateCycles"])
    worst = float(after[-1][1]["WorstLateness"])
    # the 16 triggers of the 0.25 s waited up to 250 ms: all late, answered within a few hundred ms
    soon = [d for t, d in rec.between("ABS_TIMING", t0 + 0.3, t0 + 0.9)]
    assert soon and int(soon[-1]["LateCycles"]) - late0 >= 14, (late0, [int(d["LateCycles"]) for d in soon])
    assert worst >= 65_000  # (the signal saturates at 65.535 ms)
    service["queue_stop_pid"] = pid
    gap = [t for t, _ in rec.raw("VALVE_CMD", t0 - 0.1, t0 + 1.0)]
    longest = max(b - a for a, b in zip(gap, gap[1:]))
    note("### receive timestamps: the loop stopped 0.25 s, its frames waited in the kernel's queue",
         f"ABS_TIMING.LateCycles {late0} -> {int(soon[-1]['LateCycles'])} within 0.9 s of the stop, {late1} after 2.25 s, WorstLateness {worst:.0f} us (saturated), longest VALVE_CMD gap {longest * 1000:.0f} ms",
         "states after: " + ", ".join(sorted({f'{s} {f}' for _, s, f in abs_states(rec, t0, mono())})))


def test_systemctl_stop_sends_a_last_passive_command_and_exits_clean(service):
    rec = service["rec"]
    pid = main_pid()
    time.sleep(2.0)
    t0 = mono()
    sh(f"systemctl stop {UNIT}", timeout=120)
    dt = mono() - t0
    s = show("ActiveState", "Result", "ExecMainCode", "ExecMainStatus")
    assert s["ActiveState"] == "inactive" and s["Result"] == "success" and s["ExecMainStatus"] == "0", s
    assert dt < STOP_TIMEOUT_S, dt
    j = journal(t0 - 0.5)
    stopping = first(j, rf"Got notification message from PID {pid} \(STOPPING=1")
    assert stopping, "no STOPPING=1"
    summary = first(j, r"^abs-node: robust law")
    queue = first(j, r"receive queue \(kernel timestamps\)")
    assert summary and queue
    # this process was stopped for 0.25 s (the receive queue test): its frames waited that long
    assert service.get("queue_stop_pid") == pid
    queue_max_us = float(re.search(r"max (\d+) us", queue[1]).group(1))
    assert queue_max_us >= 200_000, queue[1]
    time.sleep(0.5)
    cmds = rec.between("VALVE_CMD", t0 - 0.5)
    assert cmds, "no VALVE_CMD around the stop"
    t_last, last = cmds[-1]
    assert last["Mode_F"] == 0 and last["Mode_R"] == 0 and last["ApplyDuty_F"] == 0 and last["ApplyDuty_R"] == 0
    st = abs_states(rec, t0 - 0.5)
    assert st[-1][1] == "SHUTDOWN"
    assert not Path(f"/proc/{pid}").exists()
    fresh = int((STATE / "freshness").read_text())
    service["fresh_stopped"] = fresh
    note("### systemctl stop abs-node@vcan0",
         f"returned after {dt:.2f} s (TimeoutStopSec 5): ActiveState {s['ActiveState']}, Result {s['Result']}, exit status {s['ExecMainStatus']}",
         f"PID 1: {stopping[1][:120]}  at {stopping[0] - t0:+.2f} s",
         f"last frames: VALVE_CMD Mode_F/R PASSIVE, duties 0 at {t_last - t0:+.2f} s; ABS_STATUS {st[-1][1]}",
         f"journal: {summary[1][:200]}", f"journal: {queue[1]}")


def test_a_crash_restarts_and_the_start_limit_stops_a_crash_loop(service):
    rec = service["rec"]
    t0 = mono()
    sh(f"systemctl start {UNIT}", timeout=900)
    pid = main_pid()
    fresh_restart = int((STATE / "freshness").read_text())
    assert fresh_restart > service["fresh_stopped"]
    wait_state(rec, ("READY", "ACTIVE"), t0, START_S)
    # a crash: SIGKILL -> Restart=on-failure
    n0 = int(show("NRestarts")["NRestarts"])
    t_kill = mono()
    os.kill(pid, signal.SIGKILL)
    new = wait_active_running(pid)
    s = show("NRestarts", "ExecMainStartTimestampMonotonic")
    t_exec = int(s["ExecMainStartTimestampMonotonic"]) / 1e6
    j = journal(t_kill - 0.5)
    died = first(j, r"Main process exited, code=killed, status=9/KILL")
    assert died and int(s["NRestarts"]) == n0 + 1
    assert t_exec - t_kill <= RESTART_S + SLACK_S
    # the new process's READY/ACTIVE, from its exec on (a window from "now - 1 s" missed it
    # in a slow emulated guest: READY and ACTIVE for 150 ms, then a fault at once, as the
    # plant there ran up to 1.9 s late)
    wait_state(rec, ("READY", "ACTIVE"), t_exec, START_S)
    note("### crash: SIGKILL to the node (t = 0)",
         f"{died[1]}  at {died[0] - t_kill:+.2f} s; new PID {new} exec'd at {t_exec - t_kill:+.2f} s (RestartSec 1), NRestarts {n0} -> {s['NRestarts']}",
         f"freshness file after the stop and start: {service['fresh_stopped']} -> {fresh_restart}")
    # a crash loop: kill every new process at once; at most 5 starts in 60 s
    sh(f"systemctl reset-failed {UNIT}", check=False)  # (a fresh start counter for this part)
    t_loop = mono()
    killed = []
    while mono() - t_loop < 60:
        s = show("ActiveState", "Result", "MainPID")
        if s["ActiveState"] == "failed":
            break
        p = int(s["MainPID"])
        if p and p not in killed:
            try:
                os.kill(p, signal.SIGKILL)
                killed.append(p)
            except ProcessLookupError:
                pass
        time.sleep(0.05)
    s = show("ActiveState", "SubState", "Result", "NRestarts", "MainPID")
    assert s["ActiveState"] == "failed", s  # (Result stays that of the last failure, 'signal', in systemd 252)
    t_failed = mono()
    time.sleep(5.0)
    assert show("ActiveState")["ActiveState"] == "failed" and int(show("MainPID")["MainPID"]) == 0  # no further starts
    hit = first(journal(t_loop), r"Start request repeated too quickly")
    assert hit
    # the running process, then starts 1..5 (killed); the 6th refused (reset-failed reset the counter)
    assert 2 <= len(killed) <= 6
    note("### crash loop: every new process SIGKILLed",
         f"{len(killed)} processes killed in {t_failed - t_loop:.1f} s; then {hit[1]}",
         f"ActiveState {s['ActiveState']} (StartLimitBurst 5 in StartLimitIntervalSec 60); still failed 5 s later, no new process")
    # the operator's way back
    sh(f"systemctl reset-failed {UNIT} && systemctl start {UNIT}", timeout=900)
    assert show("ActiveState")["ActiveState"] == "active"


def test_freshness_never_reused_and_the_plant_accepted_every_restart(service):
    """Over every restart of the run (watchdog, stop and start, crash, crash loop):
    the freshness values on the bus only go ahead, the plant's verifier never saw one
    that was not ahead of the last it accepted, and after each restart the plant,
    which applies a command only when its authenticator is fresh, took the new
    process's commands (its valves left fail-safe again)."""
    rec = service["rec"]
    t0 = mono()
    wait_state(rec, ("READY", "ACTIVE"), t0 - 1.0, START_S)
    wait_for("the plant applying commands", lambda: any(d["ValveFailsafe_F"] == 0 for _, d in rec.between("PLANT_TRUTH", t0)), 60, 0.5)
    auth = rec.between("VALVE_CMD_AUTH")
    fv = [int(d["FreshnessLow"]) for _, d in auth]
    steps = [(b - a) % 65536 for a, b in zip(fv, fv[1:])]
    assert all(0 < s < 32768 for s in steps)
    starts = [0] + [k + 1 for k, s in enumerate(steps) if s > 1]  # each process's first authenticated command
    assert len(starts) >= 4, f"{len(starts) - 1} restarts seen on the bus"  # watchdog, stop/start, crash, after the crash loop
    truth = rec.between("PLANT_TRUTH")
    took = []
    for n, k in enumerate(starts[1:], 1):
        t_prev, t_new = auth[k - 1][0], auth[k][0]
        t_end = auth[starts[n + 1] - 1][0] if n + 1 < len(starts) else 1e18
        # between the old process's last command and the new one's first the plant went fail-safe ...
        assert any(d["ValveFailsafe_F"] == 1 for t, d in truth if t_prev < t < t_new), f"restart {n}: the plant never fail-safe in the gap"
        # ... and it applied the new process's commands: a reused freshness value would keep it there
        applied = [t for t, d in truth if t_new <= t <= t_end + 0.5 and d["ValveFailsafe_F"] == 0]
        assert applied, f"restart {n} at FV step {steps[k - 1]}: the plant applied none of the new process's commands"
        took.append(applied[0] - t_new)
    plant = service["plant"]
    plant.send_signal(signal.SIGINT)
    plant.wait(120)
    summary = json.loads((RES / "plant.json").read_text())
    counts, extra = summary["authentication"], summary["extra"]
    assert counts["stale"] == 0, summary  # no freshness value reused or rolled back, at any restart
    assert counts["accepted"] == summary["commands"] > 0, summary
    # the commands the plant did not apply are the wire's own checks on an emulated guest's lateness:
    # after a gap longer than the timeout two frames resynchronise the alive counter (AUTOSAR's
    # SyncCounter), a frame it took late jumps the counter; never a bad CRC, DLC or MAC
    causes = {k: v for k, v in extra.items() if k.startswith("commands_rejected_")}
    assert set(causes) <= {"commands_rejected_resync", "commands_rejected_counter_jump"}, summary
    assert counts["bad_mac"] == 0, summary
    note("### freshness over the whole run",
         f"{len(fv)} authenticated commands, {len(starts) - 1} jumps (restarts): {[steps[k - 1] for k in starts[1:]]}; every step ahead",
         f"plant took each new process's commands {', '.join(f'{x:.2f}' for x in took)} s after its first; verifier: {counts}",
         f"plant: {summary['commands']} commands applied, {summary['rejected_commands']} rejected ({causes}), {summary['lost_commands']} cycles without one, "
         f"{summary['late_cycles']} late cycles (worst {summary['worst_lateness_us'] / 1000:.1f} ms)")
