"""The recorder keeps every frame, in every format, on a loaded machine; a log that
lacks frames fails its run; lock-step logs carry a sane, fixed date."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from datetime import datetime, timezone

import can
import pytest

from abs_common.logs import LOCKSTEP_EPOCH_S, iter_log

from ..conftest import run_py

FORMATS = ("log", "asc", "blf", "trc", "csv", "mf4", "log.gz", "asc.gz", "trc.gz", "csv.gz")


@pytest.fixture(scope="module")
def cpu_hog():
    """Two busy processes, one per core of the CI machine, beside each run."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    yield
    for p in procs:
        p.kill()
        p.wait()


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_frame_in_the_log_with_a_cpu_hog(fmt, cpu_hog, tmp_path):
    out = tmp_path / "run"
    p = run_py(["-m", "abs_testcell.cli", "run", "fig5_dry_slip010", "--out", str(out), "--log-format", fmt, "--no-plot"], timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    # independently of the run's own check: the log holds exactly what the two nodes sent
    sent = Counter()
    for node in ("abs_node", "plant_node"):
        sent.update(json.loads((out / f"{node}.summary.json").read_text())["sent"])
    from abs_common.dbc import load_contract

    c = load_contract()
    logged = Counter(c.by_id[m.arbitration_id].name for m in iter_log(out / f"run.{fmt}") if not m.is_error_frame)
    assert logged == sent
    assert sum(logged.values()) > 6000
    rep = json.loads((out / "report.json").read_text())
    assert rep["valid"] is True and 0.98 < rep["run"]["efficiency"] < 1.0


def test_a_run_whose_recorder_falls_behind_fails_with_one_line(tmp_path):
    """Real loss, no mock: the test cell's process (its recorder) is stopped for 2 s while the
    lock-step nodes go on (thousands of frames a second); its socket buffer, 256 KiB here
    (``--rcvbuf``; a few hundred frames), overflows, the kernel drops frames, and the run
    must end with exit 1, the one ``incomplete log`` line and no figures."""
    import os
    import signal
    import time

    scen = tmp_path / "long.yaml"
    scen.write_text("description: a dry stop, then standing\nduration_s: 60\nend: duration\npedal: {apply_at_s: 1.5, ramp_s: 0.05}\n")
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "abs_testcell.cli", "run", str(scen), "--out", str(out), "--no-plot",
                          "--rcvbuf", "262144"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 120
        while not (out / "run.log").exists() or (out / "run.log").stat().st_size < 20000:
            assert p.poll() is None and time.monotonic() < end, "the run ended before its log grew"
            time.sleep(0.02)
        p.send_signal(signal.SIGSTOP)
        time.sleep(2.0)
    finally:
        os.kill(p.pid, signal.SIGCONT)
    o, e = p.communicate(timeout=300)
    assert p.returncode == 1, e[-2000:]
    errs = [ln for ln in e.splitlines() if ln.startswith("error:")]
    assert len(errs) == 1 and "incomplete log: " in errs[0] and " frames missing (" in errs[0], e[-2000:]
    assert "efficiency" not in o + e
    rep = json.loads((out / "report.json").read_text())
    assert rep["valid"] is False and "incomplete log" in rep["failure"]


@pytest.fixture(scope="module")
def inproc_run(tmp_path_factory):
    from abs_testcell.inproc import run_inproc

    return run_inproc("fig5_dry_slip010", tmp_path_factory.mktemp("rec") / "run")


def test_a_log_that_lacks_frames_fails_with_one_line(inproc_run, tmp_path):
    lines = inproc_run.log_path.read_text().splitlines(keepends=True)
    # drop 0.1 s in the middle of the braking: every message loses its frames of 20 cycles
    kept = [ln for ln in lines if not ln.startswith(f"({LOCKSTEP_EPOCH_S + 2.1:.1f}")]
    assert len(lines) - len(kept) > 100
    bad = tmp_path / "run.log"
    bad.write_text("".join(kept))
    p = run_py(["-m", "abs_testcell.cli", "report", str(bad), "--no-plot"])
    assert p.returncode == 1, p.stdout + p.stderr
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {bad}: incomplete log: {len(lines) - len(kept)} frames missing (")
    assert "WHEEL_SPEEDS 20" in err[0] and "VALVE_CMD 20" in err[0]
    assert "efficiency" not in p.stdout  # no figures from a broken log
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["valid"] is False and "incomplete log" in rep["failure"] and "run" not in rep


def test_counter_check_counts_gaps_longer_than_the_counter(inproc_run, tmp_path, contract):
    """40 lost WHEEL_SPEEDS frames (more than 16 counter values) are counted from the time."""
    from abs_testcell import verdict
    from abs_testcell.runner import check_log

    ws = f"{contract.message('WHEEL_SPEEDS').frame_id:03X}#"
    lines = inproc_run.log_path.read_text().splitlines(keepends=True)
    idx = [i for i, ln in enumerate(lines) if f" {ws}" in ln][300:340]
    bad = tmp_path / "gap.log"
    bad.write_text("".join(ln for i, ln in enumerate(lines) if i not in set(idx)))
    _, problems = check_log(bad, contract, verdict.Expectations(), 5.0)
    assert problems and problems[0] == "incomplete log: 40 frames missing (WHEEL_SPEEDS 40)", problems


def test_lockstep_logs_start_at_the_fixed_epoch(inproc_run, tmp_path):
    first = next(iter(iter_log(inproc_run.log_path)))
    assert first.timestamp == LOCKSTEP_EPOCH_S == datetime(2000, 1, 1, tzinfo=timezone.utc).timestamp()
    from abs_testcell.recorder import open_writer

    msgs = list(iter_log(inproc_run.log_path))[:500]
    for fmt in ("asc", "blf", "trc", "mf4"):
        path = tmp_path / f"x.{fmt}"
        w = open_writer(str(path), LOCKSTEP_EPOCH_S)
        for m in msgs:
            w.on_message_received(m)
        w.stop()
        back = list(can.ASCReader(str(path), relative_timestamp=False) if fmt == "asc" else can.LogReader(str(path)))
        assert len(back) == len(msgs)
        assert abs(back[0].timestamp - LOCKSTEP_EPOCH_S) < 1e-3, (fmt, back[0].timestamp)
    assert (tmp_path / "x.asc").read_text().startswith("date Sat Jan 01 00:00:00")
    from asammdf import MDF

    mdf = MDF(str(tmp_path / "x.mf4"))
    assert mdf.header.start_time.year == 2000
    t = mdf.get("CAN_DataFrame.ID").timestamps
    assert 0.0 <= t[0] < 0.01 and t[-1] < 1.0  # times from the start of the measurement, not -8e8 s


def test_two_lockstep_runs_give_byte_identical_asc_logs(tmp_path):
    from abs_testcell.inproc import run_inproc

    a = run_inproc("fig5_dry_slip010", tmp_path / "a", log_name="run.asc").log_path
    b = run_inproc("fig5_dry_slip010", tmp_path / "b", log_name="run.asc").log_path
    assert a.read_bytes() == b.read_bytes()


def test_recorder_socket_buffer_is_large(udp_port):
    """The recorder's receive queue (udp_multicast as on SocketCAN) holds about 10 000
    frames: SO_RCVBUFFORCE as root, else up to net.core.rmem_max with a warning."""
    import os

    from abs_common.bus import BusSpec, open_bus, set_receive_buffer
    from abs_testcell.recorder import RECORDER_RCVBUF

    bus, _ = open_bus(BusSpec("udp_multicast", None, None, {"port": udp_port}))
    try:
        note = set_receive_buffer(bus, "udp_multicast", RECORDER_RCVBUF)
    finally:
        bus.shutdown()
    if os.geteuid() == 0:
        assert note == f", receive buffer {RECORDER_RCVBUF} bytes"
    else:
        assert note.startswith(", receive buffer ")


def test_can_utils_log2asc_reads_a_lockstep_log_with_its_date(inproc_run, tmp_path):
    """can-utils' log2asc (Debian 12) on a lock-step candump log: one date line, 2000,
    and the frames at their simulation times (a log from t = 0 gave a banner per second)."""
    import shutil

    assert shutil.which("log2asc"), "can-utils' log2asc is missing (scripts/setup.sh installs it)"
    head = "".join(inproc_run.log_path.read_text().splitlines(keepends=True)[:400])
    (tmp_path / "head.log").write_text(head)
    p = subprocess.run(["log2asc", "-I", str(tmp_path / "head.log"), "vcan0"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0] == "date Sat Jan  1 00:00:00 2000"
    assert sum(1 for ln in lines if ln.startswith("date")) == 1
    times = [float(ln.split()[0]) for ln in lines[3:] if ln.strip() and ln.split()[0][0].isdigit()]
    assert times[0] == 0.0 and 0.05 < times[-1] < 1.0 and times == sorted(times)
