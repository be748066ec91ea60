"""Bus errors: error-warning, error-passive and bus-off reactions, restart and recovery,
send failures; error frames injected as can-utils' canerrsim makes them.

The lock-step cases have the emulator put the error frames on the bus at scenario
times (``bus_error`` faults); the real-time cases inject them from outside with
``abs-testcell errsim`` into a running closed loop, over udp_multicast and on vcan.
"""

from __future__ import annotations

import errno
import subprocess
import sys
import threading
import time

import can
import numpy as np
import pytest

from abs_common import errframes
from abs_common.bus import BusSpec, open_bus
from abs_common.wire import Encoder
from abs_node import loop
from abs_node.config import load_abs
from abs_node.node import AbsNode
from abs_testcell.inproc import run_inproc
from abs_common.logs import iter_log, read_log

from ..conftest import ROOT, run_py, wait_ready

FAULT, READY, ACTIVE = 3, 1, 2
PERIOD = 0.005


def at(series, sig, t):
    return series.get(sig)[min(np.searchsorted(series.t, t), len(series.t) - 1)]


# ---------------------------------------------------------------- error frames themselves


def test_error_frames_follow_linux_can_error_h():
    m = errframes.error_frame(["BusOff"])
    assert m.is_error_frame and m.arbitration_id == 0x040 and m.dlc == 8
    m = errframes.error_frame(["TxPassive", "TxErrorCount=128", "RxErrorCount=7"])
    assert m.arbitration_id == 0x004 | 0x200 and m.data[1] == 0x20 and m.data[6] == 128 and m.data[7] == 7
    assert errframes.controller_state(errframes.error_frame(["RxWarning"]), 0) == (1, False)
    assert errframes.controller_state(errframes.error_frame(["TxPassive"]), 1) == (2, False)
    assert errframes.controller_state(errframes.error_frame(["BusOff"]), 2) == (3, False)
    # only a restart ends bus-off
    assert errframes.controller_state(errframes.error_frame(["Active"]), 3) == (3, False)
    assert errframes.controller_state(errframes.error_frame(["Restarted"]), 3) == (0, True)


def test_errsim_refuses_unknown_conditions_in_one_line():
    p = run_py(["-m", "abs_testcell.cli", "errsim", "BusOf", "-i", "udp_multicast"])
    assert p.returncode == 2
    assert p.stderr.strip().startswith("error: unknown error condition 'BusOf'") and "\n" not in p.stderr.strip()
    p = run_py(["-m", "abs_testcell.cli", "errsim", "TxErrorCount=300", "-i", "udp_multicast"])
    assert p.returncode == 2 and p.stderr.strip() == "error: TxErrorCount=300 is out of 0..255"


def test_a_bus_error_fault_needs_conditions(tmp_path):
    scen = tmp_path / "s.yaml"
    scen.write_text("faults:\n  - {kind: bus_error, at_s: 1.0}\n")
    p = run_py(["-m", "abs_testcell.cli", "run", str(scen), "--out", str(tmp_path / "o")])
    assert p.returncode != 0 and "needs conditions" in p.stderr and "Traceback" not in p.stderr


# ---------------------------------------------------------------- lock-step, scenario-driven


@pytest.fixture(scope="module")
def bus_off_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("busoff")
    res = run_inproc("bus_off_recovery", out / "inproc")
    return res, read_log(res.log_path), out


def test_warning_and_passive_do_not_stop_control(bus_off_run, contract):
    _, d, _ = bus_off_run
    st, dg = d["ABS_STATUS"], d["ABS_DIAG"]
    assert at(dg, "BusState", 2.05) == 1  # ERROR_WARNING
    assert at(dg, "BusState", 2.16) == 2  # ERROR_PASSIVE
    m = (st.t > 1.95) & (st.t < 2.3)
    assert (st.get("State")[m] == ACTIVE).all()


def test_bus_off_is_a_fault_with_passive_valves_within_one_period(bus_off_run, contract):
    res, d, _ = bus_off_run
    st, cmd = d["ABS_STATUS"], d["VALVE_CMD"]
    after = cmd.t >= 2.3
    passive = (cmd.get("Mode_F") < 0.5) & (cmd.get("Mode_R") < 0.5)
    t_passive = cmd.t[np.nonzero(after & passive)[0][0]]
    assert t_passive - 2.3 <= PERIOD + 1e-9
    assert contract.choice_name("ABS_STATUS", "FaultCode", int(at(st, "FaultCode", t_passive))) == "BUS_OFF"
    assert at(st, "State", t_passive) == FAULT
    assert passive[after].all() if (cmd.t[after] < 8.4).all() else passive[after & (cmd.t < 8.4)].all()


def test_restart_resynchronises_and_recovers_by_the_latched_rule(bus_off_run):
    res, d, _ = bus_off_run
    st, dg = d["ABS_STATUS"], d["ABS_DIAG"]
    assert at(dg, "BusState", 2.9) == 0  # ERROR_ACTIVE again after the restart
    assert res.node.restarts == 1
    assert res.node.parser.rejected() == 0  # the new counter sequence was accepted, not counted as jumps
    # latched: FAULT through the stop, READY once at standstill, pedal released (7.5 s) and recovery_s (1 s) passed
    m = (st.t > 2.31) & (st.t < 8.45)
    assert (st.get("State")[m] == FAULT).all()
    assert st.get("State")[-2] == READY and st.get("FaultCode")[-1] == 0  # (the last: SHUTDOWN, the goodbye)


def test_bus_off_over_udp_multicast_equals_the_inprocess_run(bus_off_run, tmp_path, udp_port):
    """The emulator and the node as two processes on a real bus: error frames travel as
    error frames, and the recorded log is byte-identical to the in-process one."""
    res, _, _ = bus_off_run
    out = tmp_path / "udp"
    p = run_py(["-m", "abs_testcell.cli", "run", "bus_off_recovery", "--out", str(out), "--no-plot",
                "-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}"], timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "BUS_OFF at 2.300 s" in p.stdout
    assert (out / "run.log").read_bytes() == res.log_path.read_bytes()


# ---------------------------------------------------------------- send failures (ENOBUFS)


class FullQueueBus(can.BusABC):
    """A python-can virtual bus whose sends fail with ENOBUFS while ``full`` is set:
    the kernel's answer when a SocketCAN transmit queue is full (the real thing, on
    vcan with a throttled qdisc, is in test_enobufs_on_vcan)."""

    def __init__(self, channel: str) -> None:
        self.ch = channel
        self.inner = can.Bus(interface="virtual", channel=channel)
        self.full = threading.Event()
        super().__init__(channel=channel)

    def send(self, msg, timeout=None):  # noqa: ANN001
        if self.full.is_set():
            raise can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):  # noqa: ANN001
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def _sensor_feeder(contract, channel, stop, period=PERIOD):
    """Standstill sensor frames every period, as a plant at rest sends them."""
    bus = can.Bus(interface="virtual", channel=channel)
    enc = Encoder(contract, ["WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS"])
    k = 0
    while not stop.is_set():
        bus.send(enc.encode("BRAKE_STATUS", {"PedalSwitch": 0, "MasterCylPressure": 0.0, "CaliperPressure_F": 0.0, "CaliperPressure_R": 0.0}))
        bus.send(enc.encode("VEHICLE_MOTION", {"AccelQual": 0, "DrumQual": 0, "AccelX": 0.002 * (k % 3), "DrumSpeed": 0.0}))
        bus.send(enc.encode("WHEEL_SPEEDS", {"WheelQual_F": 0, "WheelQual_R": 0, "WheelSpeed_F": 0.0, "WheelSpeed_R": 0.0}))
        k += 1
        time.sleep(period)
    bus.shutdown()


def closed_loop(bus, contract, cfg=None):
    """The node's loop on ``bus`` in a thread, standstill sensor frames fed beside it;
    ``finish()`` stops both and returns the loop's stats."""
    node = AbsNode(load_abs(None, cfg or {}), contract)
    stop, feed_stop = threading.Event(), threading.Event()
    feeder = threading.Thread(target=_sensor_feeder, args=(contract, bus.ch, feed_stop), daemon=True)
    box = {}
    runner = threading.Thread(target=lambda: box.setdefault("s", loop.run(bus, node, stop)), daemon=True)

    def finish():
        stop.set()
        feed_stop.set()
        runner.join(5)
        feeder.join(5)
        bus.shutdown()
        assert not runner.is_alive()
        return box["s"]

    feeder.start()
    runner.start()
    return node, finish


def test_a_full_transmit_queue_is_counted_and_faults_without_blocking(contract):
    bus = FullQueueBus(f"enobufs-{time.monotonic_ns()}")
    node, finish = closed_loop(bus, contract, {"supervisor": {"recovery": "auto", "recovery_s": 0.2}})
    try:
        time.sleep(0.5)
        assert node.sup.state == "READY"
        bus.full.set()
        cycles_at_full = node.cycle
        time.sleep(0.3)
        assert node.sup.state == "FAULT" and node.sup.fault == "TX_FAILURE"
        assert node.cycle - cycles_at_full > 20  # the loop kept its pace while every send failed
        bus.full.clear()
        time.sleep(0.8)
        assert node.sup.state == "READY"  # recovery: auto, inputs good and sends going out again
    finally:
        stats = finish()
    assert stats.send_errors > 20


# ---------------------------------------------------------------- real time, injected from outside


def _watch(bus, until, pred, deadline_s, contract=None, run=None):
    end = time.monotonic() + deadline_s
    last = None
    errors, last_error = 0, None
    while time.monotonic() < end:
        if run is not None and run.poll() is not None:
            pytest.fail(f"the run ended (exit {run.returncode}) before {until}")
        try:
            m = bus.recv(timeout=0.1)
        except can.CanOperationError as exc:  # ENETDOWN, reported once on this socket after a link flap
            errors, last_error = errors + 1, exc
            time.sleep(0.01)
            continue
        if m is not None and pred(m):
            return m, time.monotonic()
        if m is not None and m.arbitration_id == 0x200:
            last = m
    seen = contract.db.decode_message(last.arbitration_id, last.data) if (last and contract) else last
    pytest.fail(f"not seen within {deadline_s} s: {until}; last ABS_STATUS: {seen}; {errors} receive errors on the test's socket (last: {last_error})")


def _run_diagnostics(run, run_err, out) -> str:
    """What the runner and both nodes said, for a failure message (a CI log is all there is)."""
    if run.poll() is None:
        run.terminate()
    try:
        run.wait(timeout=60)
    except subprocess.TimeoutExpired:
        run.kill()
        run.wait()
    err = run_err.read_text(errors="replace")
    lines = [f"runner exit {run.returncode}: " + " | ".join(err.replace("\r", "\n").splitlines()[-4:])]
    for name in ("abs_node.stderr", "plant_node.stderr"):
        f = out / name
        lines.append(f"{name}: " + (" | ".join(f.read_text(errors="replace").splitlines()[-8:]) if f.exists() else "(none)"))
    return "\n".join(lines)


def errsim_against_running_loop(tmp_path, bus_args, spec, contract, realtime=True):
    """Inject error frames from outside into a running closed loop: real time with
    SCHED_FIFO (so that starting the injector's Python does not starve the nodes), or
    lock-step where a machine is too slow for real time (the emulated VM)."""
    out = tmp_path / "rt"
    mode = ["--realtime", "--sched-fifo"] if realtime else []
    # long enough for a slow machine (a CI run once took over 10 s for the injections and
    # the two monitors); stopped with SIGTERM once checked. The inputs time out after 50 ms:
    # this test is about error frames, and a CI run once saw a start-up scheduling gap over
    # the default 15 ms latch WHEEL_SPEED_TIMEOUT before braking (input timing has its own tests)
    scen = str(tmp_path / "long.yaml")
    (tmp_path / "long.yaml").write_text(
        (ROOT / "configs/scenarios/realtime_10s.yaml").read_text().replace("duration_s: 10.0", "duration_s: 300")
        + "controller:\n  wire: {timeout_cycles: 10}\n"
    )
    # the runner's output goes to a file: its progress line would fill an undrained pipe
    # within minutes and block it
    run_err = tmp_path / "runner.stderr"
    with open(run_err, "w") as err_file:
        run = subprocess.Popen(
            [sys.executable, "-m", "abs_testcell.cli", "run", scen, *mode, "--out", str(out), "--no-plot", *bus_args],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err_file, text=True,
        )
    bus, _ = open_bus(spec)
    st_id = contract.message("ABS_STATUS").frame_id
    dg_id = contract.message("ABS_DIAG").frame_id
    cmd_id = contract.message("VALVE_CMD").frame_id
    dec = lambda m: contract.db.decode_message(m.arbitration_id, m.data)  # noqa: E731
    try:
        _watch(bus, "ACTIVE", lambda m: m.arbitration_id == st_id and dec(m)["State"] == "ACTIVE", 180, contract, run)
        # (generous: starting Python and python-can takes over ten seconds in the emulated VM)
        mon = run_py(["-m", "abs_node.cli", "monitor", "--once", "--duration", "60", *bus_args], timeout=120)
        assert mon.returncode == 0, mon.stderr
        # (in lock-step the stop may be over by now: READY at standstill)
        assert ("state ACTIVE" in mon.stdout or not realtime) and "fault NONE" in mon.stdout, mon.stdout
        assert "bus ERROR_ACTIVE" in mon.stdout, mon.stdout
        assert "deadlines:" in mon.stdout or not realtime
        p = run_py(["-m", "abs_testcell.cli", "errsim", "TxPassive", "TxErrorCount=128", *bus_args])
        assert p.returncode == 0, p.stderr
        _watch(bus, "ERROR_PASSIVE", lambda m: m.arbitration_id == dg_id and dec(m)["BusState"] == "ERROR_PASSIVE", 5)
        t0 = time.monotonic()
        p = run_py(["-m", "abs_testcell.cli", "errsim", "BusOff", *bus_args])
        assert p.returncode == 0, p.stderr
        m, t_fault = _watch(bus, "FAULT BUS_OFF", lambda m: m.arbitration_id == st_id and dec(m)["FaultCode"] == "BUS_OFF", 5, contract)
        m, _ = _watch(bus, "passive command", lambda m: m.arbitration_id == cmd_id and m.data[1] & 0x30 == 0, 1)
        p = run_py(["-m", "abs_testcell.cli", "errsim", "Restarted", *bus_args])
        assert p.returncode == 0, p.stderr
        _watch(bus, "restart", lambda m: m.arbitration_id == dg_id and dec(m)["BusState"] == "ERROR_ACTIVE", 5)
        mon = run_py(["-m", "abs_node.cli", "monitor", "--once", "--duration", "60", *bus_args], timeout=120)
        assert "state FAULT" in mon.stdout and "fault BUS_OFF" in mon.stdout, mon.stdout
        run.terminate()  # the runner closes the log and exits 143 (SIGTERM)
        run.wait(timeout=300)
        e = run_err.read_text(errors="replace")
    except (AssertionError, pytest.fail.Exception) as exc:
        pytest.fail(f"{exc}\n{_run_diagnostics(run, run_err, out)}")
    finally:
        if run.poll() is None:
            run.kill()
        bus.shutdown()
    assert run.returncode == 143 and "error: terminated (SIGTERM)" in e, e[-2000:]
    d = read_log(out / "run.log")
    errs = [m for m in iter_log(out / "run.log") if m.is_error_frame]
    assert [m.arbitration_id for m in errs] == [0x204, 0x040, 0x100]  # passive with its count, bus-off, restarted
    st = d["ABS_STATUS"]
    assert contract.choice_name("ABS_STATUS", "FaultCode", int(st.get("FaultCode")[-1])) == "BUS_OFF"
    return t_fault - t0


def test_errsim_into_a_realtime_closed_loop_over_udp_multicast(tmp_path, udp_port, contract):
    args = ["-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}"]
    errsim_against_running_loop(tmp_path, args, BusSpec("udp_multicast", None, None, {"port": udp_port}), contract)


def test_errsim_into_a_lockstep_closed_loop_over_udp_multicast(tmp_path, udp_port, contract):
    """The vcan test's lock-step path, on the host."""
    args = ["-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}"]
    errsim_against_running_loop(tmp_path, args, BusSpec("udp_multicast", None, None, {"port": udp_port}), contract, realtime=False)


@pytest.mark.vcan
def test_errsim_into_a_closed_loop_on_vcan(tmp_path, vcan, contract):
    args = ["-i", "socketcan", "-c", vcan]
    errsim_against_running_loop(tmp_path, args, BusSpec("socketcan", vcan, None, {}), contract, realtime=False)


# ---------------------------------------------------------------- vcan: the kernel's own send failures


def _sh(cmd: str) -> None:
    p = subprocess.run(cmd, shell=True, capture_output=True, text=True)
    assert p.returncode == 0, f"{cmd}: {p.stderr.strip()}"


@pytest.mark.vcan
def test_enobufs_and_link_down_on_vcan(tmp_path, vcan, contract):
    """Real ENOBUFS: VALVE_CMD (and only it) is steered into a plugged qdisc whose queue
    fills, so the kernel refuses the node's commands with ENOBUFS while its status frames
    still flow; then the interface goes down (ENETDOWN on send and receive). The node
    counts the failures, faults TX_FAILURE, never blocks, and recovers (recovery: auto)
    once sends go out again."""
    cfg = tmp_path / "abs.yaml"
    # generous timeouts and deadline: the VM is emulated (about ten times slower) and the
    # sensor feeder is a Python thread; this test is about send failures, not timing
    cfg.write_text("wire: {timeout_cycles: 20}\nsupervisor: {recovery: auto, recovery_s: 0.3, overrun_cycles: 1000000}\n")
    ready = tmp_path / "ready"
    node = subprocess.Popen(
        [sys.executable, "-m", "abs_node.cli", "run", "--config", str(cfg), "-i", "socketcan", "-c", vcan, "--ready-file", str(ready)],
        cwd=ROOT, stderr=subprocess.PIPE, text=True,
    )
    feeder_bus, _ = open_bus(BusSpec("socketcan", vcan, None, {}))
    bus, _ = open_bus(BusSpec("socketcan", vcan, None, {}))
    stop = threading.Event()

    def feed():
        enc = Encoder(contract, ["WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS"])
        k = 0
        while not stop.is_set():
            for name, sig in (
                ("BRAKE_STATUS", {"PedalSwitch": 0, "MasterCylPressure": 0.0, "CaliperPressure_F": 0.0, "CaliperPressure_R": 0.0}),
                ("VEHICLE_MOTION", {"AccelQual": 0, "DrumQual": 0, "AccelX": 0.002 * (k % 3), "DrumSpeed": 0.0}),
                ("WHEEL_SPEEDS", {"WheelQual_F": 0, "WheelQual_R": 0, "WheelSpeed_F": 0.0, "WheelSpeed_R": 0.0}),
            ):
                msg = enc.encode(name, sig)
                # a refused send (ENOBUFS while the qdisc is swapped, ENETDOWN while the
                # link is down) is retried with the same frame: a dropped one would be a
                # counter jump, an E2E fault that would hide the TX_FAILURE this test waits for
                while not stop.is_set():
                    try:
                        feeder_bus.send(msg)
                        break
                    except can.CanError:
                        time.sleep(0.002)
            k += 1
            time.sleep(PERIOD)

    th = threading.Thread(target=feed, daemon=True)
    dec = lambda m: contract.db.decode_message(m.arbitration_id, m.data)  # noqa: E731
    st_id = contract.message("ABS_STATUS").frame_id
    is_state = lambda s: (lambda m: m.arbitration_id == st_id and dec(m)["State"] == s)  # noqa: E731
    try:
        wait_ready(node, ready)
        th.start()
        _watch(bus, "READY", is_state("READY"), 60, contract)
        _sh(f"tc qdisc add dev {vcan} root handle 1: prio")
        _sh(f"tc qdisc add dev {vcan} parent 1:1 handle 10: plug limit 4")
        # every other frame gets a real queue: vcan's tx_queue_len is 0, and a band's
        # default fifo would refuse frames that only this test's plug should
        _sh(f"tc qdisc add dev {vcan} parent 1:2 handle 20: pfifo limit 1000")
        _sh(f"tc qdisc add dev {vcan} parent 1:3 handle 30: pfifo limit 1000")
        _sh(f"tc filter add dev {vcan} parent 1: prio 1 basic match 'canid(sff 0x0A0)' flowid 1:1")
        m, _ = _watch(bus, "TX_FAILURE", lambda m: m.arbitration_id == st_id and dec(m)["FaultCode"] == "TX_FAILURE", 20, contract)
        n = sum(1 for _ in range(400) if (x := bus.recv(timeout=1)) is not None and x.arbitration_id == st_id)
        assert n > 50  # the loop keeps cycling while its commands are refused
        _sh(f"tc qdisc del dev {vcan} root")
        _watch(bus, "READY again", is_state("READY"), 30, contract)
        # the link goes down and comes back: sends and receives fail, nothing breaks
        _sh(f"ip link set {vcan} down")
        time.sleep(1.0)
        _sh(f"ip link set {vcan} up")
        _watch(bus, "READY after link up", is_state("READY"), 30, contract)
        assert node.poll() is None, "the node died"
        node.terminate()
        _, err = node.communicate(timeout=60)
    finally:
        stop.set()
        subprocess.run(f"tc qdisc del dev {vcan} root", shell=True, capture_output=True)
        subprocess.run(f"ip link set {vcan} up", shell=True, capture_output=True)
        if node.poll() is None:
            node.kill()
        th.join(5) if th.is_alive() else None
        feeder_bus.shutdown()
        bus.shutdown()
    assert node.returncode == 0, err[-2000:]
    summary = err.strip().splitlines()[-1]
    sent_errors = int(summary.split(" send errors")[0].rsplit(" ", 1)[-1])
    assert sent_errors > 0, summary
    assert "Traceback" not in err
