"""The fault-injection matrix (each fault against each phase of a stop), and the process
faults that need real processes on a bus: the controller killed mid-stop and restarted,
the plant killed mid-stop and restarted. See abs_testcell/faultmatrix.py."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import can
import pytest

from abs_common.bus import BusSpec, open_bus
from abs_testcell import faultmatrix as fm

from ..conftest import ROOT, scenario_file, udp_args

PERIOD = 0.005


def test_fault_matrix(tmp_path, contract):
    cells = fm.run_matrix(tmp_path)
    s = fm.summary(cells)
    assert len(cells) == len(fm.FAULTS) * len(fm.PHASES)
    assert s["failed"] == [], s["failed"]
    for c in cells:
        assert c.limits_ok, c  # no command outside its DBC limits, in any cell
        if c.known_limit:  # not in time, but the valves still end passive (base braking)
            assert c.passive_s is not None and c.passive_s < 0.25, c
    assert s["worst_detection_ms_3_period_faults"] <= 3 * PERIOD * 1000 + 0.5
    assert len(s["known_limits"]) <= 2


class Tap:
    """Records every frame on the bus with its receive time (a third node, listen-only)."""

    def __init__(self, spec: BusSpec) -> None:
        self.bus, _ = open_bus(spec)
        self.frames: list[can.Message] = []
        self.stop = threading.Event()
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            m = self.bus.recv(0.05)
            if m is not None:
                m.timestamp = time.monotonic()
                self.frames.append(m)

    def close(self) -> None:
        self.stop.set()
        self.t.join(2)
        self.bus.shutdown()

    def wait(self, pred, timeout: float, since: float = 0.0):  # noqa: ANN001
        end = time.monotonic() + timeout
        i = 0
        while time.monotonic() < end:
            while i < len(self.frames):
                m = self.frames[i]
                i += 1
                if m.timestamp >= since and pred(m):
                    return m
            time.sleep(0.005)
        return None


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


@pytest.fixture
def rig(tmp_path, udp_port):
    """A plant (real time) and a controller, separate processes on a udp_multicast bus."""
    bus = udp_args(udp_port)
    scen = scenario_file(tmp_path / "long_stop.yaml", "a slow wet stop, long enough to kill and restart a node in it",
                         "wet_drum", 30, "{apply_at_s: 1.5, ramp_s: 0.05}")
    procs: dict[str, subprocess.Popen] = {}

    def plant() -> subprocess.Popen:
        procs["plant"] = _start(["plant_node.cli", "run", "--scenario", str(scen), "--realtime", *bus])
        return procs["plant"]

    def node() -> subprocess.Popen:
        procs["node"] = _start(["abs_node.cli", "run", "--quiet", *bus])
        return procs["node"]

    tap = Tap(BusSpec("udp_multicast", None, None, {"port": udp_port}))
    try:
        yield plant, node, tap, procs
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
            p.communicate(timeout=10)
        tap.close()


def _dec(contract, m):  # noqa: ANN001
    """Decoded with value-table names for State and FaultCode, numbers for the rest."""
    raw = contract.db.decode_message(m.arbitration_id, m.data, decode_choices=False)
    named = contract.db.decode_message(m.arbitration_id, m.data)
    for k in ("State", "FaultCode"):
        if k in named:
            raw[k] = str(named[k])
    return raw


def test_controller_killed_mid_stop_and_restarted(rig, contract):
    plant, node, tap, procs = rig
    st_id, cmd_id, tr_id = (contract.message(n).frame_id for n in ("ABS_STATUS", "VALVE_CMD", "PLANT_TRUTH"))
    node()
    time.sleep(1.5)  # the controller's imports, before the plant starts its stop
    plant()
    assert tap.wait(lambda m: m.arbitration_id == st_id and _dec(contract, m)["State"] == "ACTIVE", 30), "never ACTIVE"
    time.sleep(0.5)
    procs["node"].send_signal(signal.SIGKILL)  # no passive command on the way out
    procs["node"].wait(5)
    t_kill = time.monotonic()
    last_cmd = max(m.timestamp for m in tap.frames if m.arbitration_id == cmd_id)
    fs = tap.wait(lambda m: m.arbitration_id == tr_id and _dec(contract, m)["ValveFailsafe_F"] == 1
                  and _dec(contract, m)["ValveFailsafe_R"] == 1, 2, since=last_cmd)
    if fs is None:
        after = [_dec(contract, m) for m in tap.frames if m.arbitration_id == tr_id and m.timestamp > last_cmd][:5]
        pytest.fail(f"the plant's valves never went fail-safe: {after}; plant: {procs['plant'].poll()}")
    # 3 lost periods, then the next 10 ms truth frame; plus scheduling on a 2-core machine
    assert fs.timestamp - last_cmd <= 3 * PERIOD + 0.010 + 0.015, fs.timestamp - last_cmd
    node()  # restarted: INIT, then READY (or ACTIVE again) on the plant's frames
    back = tap.wait(lambda m: m.arbitration_id == st_id and _dec(contract, m)["State"] in ("READY", "ACTIVE"), 30, since=t_kill)
    assert back is not None, "the restarted controller did not come back"
    ok = tap.wait(lambda m: m.arbitration_id == tr_id and _dec(contract, m)["ValveFailsafe_F"] == 0, 5, since=back.timestamp)
    assert ok is not None, "the plant did not take the restarted controller's commands"
    assert procs["plant"].poll() is None, procs["plant"].communicate()[1]


def test_plant_restarted_mid_stop(rig, contract):
    plant, node, tap, procs = rig
    st_id, ws_id = contract.message("ABS_STATUS").frame_id, contract.message("WHEEL_SPEEDS").frame_id
    node()
    time.sleep(1.5)
    plant()
    assert tap.wait(lambda m: m.arbitration_id == st_id and _dec(contract, m)["State"] == "ACTIVE", 30), "never ACTIVE"
    time.sleep(0.5)
    procs["plant"].send_signal(signal.SIGKILL)
    procs["plant"].wait(5)
    last_ws = max(m.timestamp for m in tap.frames if m.arbitration_id == ws_id)
    d = tap.wait(lambda m: m.arbitration_id == st_id and _dec(contract, m)["State"] in ("DEGRADED", "FAULT"), 2, since=last_ws)
    assert d is not None, "the controller did not react when the plant stopped"
    code = _dec(contract, d)["FaultCode"]
    # every input stopped at once: the first of their timeouts the controller sees names it
    assert str(code) in ("WHEEL_SPEED_TIMEOUT", "MOTION_TIMEOUT", "BRAKE_STATUS_TIMEOUT"), code
    # the watchdog step runs on the period; 3 periods of timeout plus scheduling slack: DEGRADED
    # (valves passive), then FAULT once the timeout has lasted timeout_latch_ms (100 ms)
    assert d.timestamp - last_ws <= 3 * PERIOD + 0.010, d.timestamp - last_ws
    f = tap.wait(lambda m: m.arbitration_id == st_id and _dec(contract, m)["State"] == "FAULT", 2, since=d.timestamp)
    assert f is not None, "the timeout did not latch FAULT"
    assert f.timestamp - d.timestamp <= 0.100 + 2 * PERIOD + 0.010, f.timestamp - d.timestamp
    t_fault = d.timestamp
    cmds = [m for m in tap.frames if m.arbitration_id == contract.message("VALVE_CMD").frame_id and m.timestamp > t_fault]
    assert cmds and all(m.data[1] & 0x30 == 0 for m in cmds), "commands after the fault must be passive"
    plant()  # a new plant: its counters start again; the latched FAULT holds during its stop
    again = tap.wait(lambda m: m.arbitration_id == ws_id, 30, since=t_fault)
    assert again is not None
    time.sleep(1.0)
    later = [m for m in tap.frames if m.arbitration_id == st_id and m.timestamp > again.timestamp + 0.5]
    assert later and all(str(_dec(contract, m)["State"]) == "FAULT" for m in later), "FAULT is latched mid-stop"
    assert procs["node"].poll() is None, procs["node"].communicate()[1]
