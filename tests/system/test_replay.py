"""abs-node replay: every log format, bit-exact replays, foreign DBCs, damaged logs, --to-bus."""

from __future__ import annotations

import gzip
import json
import os
import re
import subprocess
import sys
import time

import can
import cantools
import pytest

from abs_testcell.inproc import run_inproc

from ..conftest import ROOT, run_py, wait_ready

DATA = ROOT / "tests" / "data"


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay_src")
    res = run_inproc("fig5_dry_slip010", out)
    return res.log_path, out / "abs_node.yaml"


def convert(src, dst):
    with can.Logger(str(dst)) as w:
        for m in can.LogReader(str(src)):
            w.on_message_received(m)
    return dst


def replay_cli(*args, timeout=300):
    return run_py(["-m", "abs_node.cli", "replay", *map(str, args)], timeout=timeout)


FORMATS = ["log", "asc", "blf", "trc", "csv", "log.gz", "asc.gz", "mf4"]


@pytest.mark.parametrize("fmt", FORMATS)
def test_replay_each_format_bit_exact(lockstep_run, tmp_path, fmt):
    if fmt == "mf4":
        pytest.importorskip("asammdf")
    log, cfg = lockstep_run
    src = log if fmt == "log" else convert(log, tmp_path / f"run.{fmt}")
    p = replay_cli(src, "--config", cfg, "--out", tmp_path / "out", "--bit-exact")
    assert p.returncode == 0, p.stderr + p.stdout
    assert "AGREE" in p.stdout and "bit-exact yes" in p.stdout
    s = json.loads((tmp_path / "out" / "replay.json").read_text())
    assert s["comparison"]["compared"] >= 900 and s["comparison"]["max_duty_difference_pct"] == 0.0
    assert s["clock"] == "sim"


def test_replay_writes_its_record_and_csv(lockstep_run, tmp_path):
    """replay.log is the replay's record (the input, the recomputed controller frames in
    place of the logged ones): bit-exact here, so the log's bytes; the test cell reports it."""
    log, cfg = lockstep_run
    p = replay_cli(log, "--config", cfg, "--out", tmp_path)
    assert p.returncode == 0, p.stderr
    # the node's goodbye (ABS_STATUS SHUTDOWN, the passive command) is no cycle's answer
    assert (tmp_path / "replay.log").read_bytes() == b"".join(log.read_bytes().splitlines(keepends=True)[:-2])
    r = run_py(["-m", "abs_testcell.cli", "report", str(tmp_path / "replay.log"), "--out", str(tmp_path)])
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["run"]["efficiency"] > 0.97
    assert (tmp_path / "report.png").stat().st_size > 10_000
    header = (tmp_path / "decoded" / "WHEEL_SPEEDS.csv").read_text().splitlines()[0]
    assert header.startswith("time_s,") and "WheelSpeed_F" in header


def test_a_changed_controller_is_caught(lockstep_run, tmp_path):
    log, cfg = lockstep_run
    other = tmp_path / "other.yaml"
    other.write_text(cfg.read_text().replace("target_slip: -0.1", "target_slip: -0.12"))
    p = replay_cli(log, "--config", other, "--out", tmp_path)
    assert p.returncode == 1
    assert "DIFFER" in p.stdout and "first divergence at" in p.stdout


def sedan_log(src, dst):
    """The lock-step run re-expressed on the sedan bus (10 ms frames, km/h, m/s^2, no E2E)."""
    db = cantools.database.load_file(str(DATA / "sedan.dbc"))
    ws, kin, brk = (db.get_message_by_name(n) for n in ("WHEEL_SPEEDS", "KINEMATICS", "BRAKE"))
    from abs_common.dbc import load_contract

    c = load_contract()
    dec = {c.message(n).frame_id: c.message(n) for n in ("WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS")}
    k = 0
    with can.Logger(str(dst)) as w:
        for m in can.LogReader(str(src)):
            spec = dec.get(m.arbitration_id)
            if spec is None:
                continue
            v = spec.cantools_message.decode(m.data, decode_choices=False)
            if spec.name == "WHEEL_SPEEDS":
                k += 1
                if k % 2:
                    continue  # the sedan sends every 10 ms
                kph_f, kph_r = v["WheelSpeed_F"] * 0.3 * 3.6, v["WheelSpeed_R"] * 0.3 * 3.6
                data = ws.encode({"WHEEL_SPEED_FL": kph_f, "WHEEL_SPEED_FR": kph_f, "WHEEL_SPEED_RL": kph_r, "WHEEL_SPEED_RR": kph_r})
                out, t = ws.frame_id, m.timestamp + 0.002
            elif spec.name == "VEHICLE_MOTION":
                if k % 2:
                    continue
                data, out, t = kin.encode({"ACCEL_X": v["AccelX"] * 9.80665, "YAW_RATE": 0.0}), kin.frame_id, m.timestamp + 0.001
            else:
                if k % 2:
                    continue
                data = brk.encode({"BRAKE_PRESSED": int(v["PedalSwitch"]), "BRAKE_PRESSURE": v["MasterCylPressure"]})
                out, t = brk.frame_id, m.timestamp
            w.on_message_received(can.Message(timestamp=t, arbitration_id=out, data=data, is_extended_id=False))
    return dst


def test_foreign_dbc_through_a_signal_map(lockstep_run, tmp_path):
    log, _ = lockstep_run
    foreign = sedan_log(log, tmp_path / "sedan.log")
    p = replay_cli(foreign, "--map", DATA / "sedan_map.yaml", "--config", DATA / "sedan_abs.yaml", "--out", tmp_path / "out", "--no-compare")
    assert p.returncode == 0, p.stderr + p.stdout
    assert "no logged commands to compare" in p.stdout and "wall clock" in p.stdout
    st = {}
    for line in (tmp_path / "out" / "decoded" / "ABS_STATUS.csv").read_text().splitlines()[1:]:
        row = line.split(",")
        st.setdefault("state", []).append(float(row[3]))
        st.setdefault("active", []).append(float(row[4]))
        st.setdefault("fault", []).append(float(row[6]))
    assert max(st["active"]) == 1.0  # the controller took over during the stop
    assert max(st["fault"]) == 0.0 and 3.0 not in st["state"]  # no fault on the translated frames


def test_bad_map_is_one_line(tmp_path):
    bad = tmp_path / "map.yaml"
    bad.write_text((DATA / "sedan_map.yaml").read_text().replace("WHEEL_SPEED_FL", "NO_SUCH"))
    (tmp_path / "sedan.dbc").write_text((DATA / "sedan.dbc").read_text())
    p = replay_cli(tmp_path / "x.log", "--map", bad)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "NO_SUCH" in p.stderr


def test_damaged_log_counts_and_uses_every_good_frame(lockstep_run, tmp_path):
    log, cfg = lockstep_run
    lines = log.read_text().splitlines()
    n = len(lines)
    bad = lines[: n // 2]
    bad.insert(100, "(12.34) vcan0 this is not a frame")
    bad.insert(200, "(0.500000) vcan0 5AA#0011 R")  # unknown ID
    bad.insert(300, "(0.100000) vcan0 100#00 R")  # wrong DLC, and the time runs backwards
    bad.insert(400, "(1.000000) vcan0 20000080#0000000000000000")  # an error frame
    bad.append(lines[n // 2][: len(lines[n // 2]) // 2])  # truncated last line
    damaged = tmp_path / "damaged.log"
    damaged.write_text("\n".join(bad))
    p = replay_cli(damaged, "--config", cfg, "--out", tmp_path / "out")
    assert "Traceback" not in p.stderr
    s = json.loads((tmp_path / "out" / "replay.json").read_text())
    d = s["damage"]
    assert d["corrupt_lines"] == 2  # the garbage line and the truncated one
    assert d["unknown_id"] >= 1 and d["time_backwards"] >= 1 and d["error_frames"] >= 1
    assert d["rejected_by_checks"] >= 1
    assert s["comparison"]["compared"] > 400
    gz = tmp_path / "cut.log.gz"
    gz.write_bytes(gzip.compress(log.read_bytes())[:20000])  # a compressed log cut short
    p = replay_cli(gz, "--config", cfg, "--out", tmp_path / "gz")
    assert "Traceback" not in p.stderr
    assert json.loads((tmp_path / "gz" / "replay.json").read_text())["damage"]["read_error"]


def drive_node(tmp_path, lockstep_run, busargs, monitor_args, node_args=()):
    """--to-bus plays a real-time capture onto a bus on which a wall-clock abs-node runs."""
    log, _ = lockstep_run
    ready = tmp_path / "ready"
    node = subprocess.Popen([sys.executable, "-m", "abs_node.cli", "run", *busargs, *node_args, "--ready-file", str(ready)],
                            cwd=ROOT, stderr=subprocess.PIPE, text=True)
    mon = subprocess.Popen([sys.executable, str(ROOT / "tests" / "peers" / "count_peer.py"), *monitor_args, "--seconds", "300", "--stop-on-fault"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_ready(node, ready)
        time.sleep(1.0)
        # only the plant's frames: the node under test makes its own commands
        plant_only = tmp_path / "plant.log"
        with can.Logger(str(plant_only)) as w:
            for m in can.LogReader(str(log)):
                if m.arbitration_id in (0x100, 0x110, 0x120, 0x300, 0x301, 0x310):
                    w.on_message_received(m)
        p = replay_cli(plant_only, "--to-bus", *busargs, timeout=120)
        assert p.returncode == 0, p.stderr
        assert "frames sent" in p.stderr
        # the node may still be working through frames queued while it was not scheduled:
        # once it has, its inputs time out and it reports the fault that ends the monitor
        out, err = mon.communicate(timeout=240)
    finally:
        node.terminate()
        _, node_err = node.communicate(timeout=30)
        mon.kill()
    res = json.loads(out.strip().splitlines()[-1])
    res["n_trigger"] = sum(1 for m in can.LogReader(str(plant_only)) if m.arbitration_id == 0x100)
    res["diag"] = f"player: {p.stderr.strip()[-300:]} | node: {node_err.strip()[-600:]}"
    (tmp_path / "driven.json").write_text(json.dumps(res))  # kept with the test's files
    return res


def check_driven(res):
    why = res.pop("diag")
    m = re.search(r"(\d+) cycles on trigger frames", why)
    assert m, why
    # one command per trigger frame played (WHEEL_SPEEDS), none lost on the way
    n_trigger = res.pop("n_trigger")
    assert int(m[1]) == n_trigger, (res, why)
    assert res["active_max"] == 1, (res, why)  # the played stop made the node control
    # no fault while the log played: the first is an input timeout once the frames end
    assert res["first_fault"] in ("WHEEL_SPEED_TIMEOUT", "MOTION_TIMEOUT", "BRAKE_STATUS_TIMEOUT"), (res, why)
    assert res["status_before_fault"] > n_trigger, (res, why)


def test_to_bus_drives_a_running_node_udp(tmp_path, lockstep_run, udp_port):
    args = ["-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}"]
    # The player is a plain Python process on a 2-core machine: one CI run saw a playback
    # gap over the default 15 ms input timeout 0.7 s into the capture. This test is about
    # --to-bus driving the node, so the inputs time out after 50 ms here; the default
    # timeout under real-time load is what bench/realtime.py, the soak and the flood test check.
    cfg = tmp_path / "player_gaps.yaml"
    cfg.write_text("wire:\n  timeout_cycles: 10\n")
    monitor = ["-i", "udp_multicast", "-c", "239.74.163.2", "--bus-kwargs", f"port={udp_port}"]
    check_driven(drive_node(tmp_path, lockstep_run, args, monitor, ["--config", str(cfg)]))


@pytest.mark.vcan
def test_to_bus_drives_a_running_node_vcan(tmp_path, lockstep_run, vcan):
    args = ["-i", "socketcan", "-c", vcan]
    # an 8 MiB receive queue (candump -r) holds the whole capture: a process that is not
    # scheduled for a while answers late instead of losing frames (and then tripping E2E_COUNTER)
    rcv = ["--rcvbuf", str(8 << 20)]
    node_args = rcv
    if os.environ.get("ABS_EMULATED_GUEST"):
        # The software-emulated VM runs about ten times slower than the host, so three
        # Python processes cannot hold 5 ms real time there: the 15 ms input timeout would
        # trip on scheduling gaps alone. This test is about the SocketCAN path of --to-bus;
        # real-time input timing is checked on the host (the udp test above).
        cfg = tmp_path / "slow_guest.yaml"
        cfg.write_text("wire:\n  timeout_cycles: 100\n  max_fail: 50\nsupervisor:\n  overrun_cycles: 1000000\n")
        node_args = [*rcv, "--config", str(cfg)]
    res = drive_node(tmp_path, lockstep_run, args, ["-i", "socketcan", "-c", vcan, *rcv], node_args)
    assert f"receive buffer {8 << 20} bytes" in (tmp_path / "ready").read_text()
    check_driven(res)
