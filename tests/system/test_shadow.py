"""abs-node shadow: the controller listening on a live foreign bus (the RAV4 log played onto a
udp_multicast bus by python-can's player), computing and recording, never transmitting; its
record replays offline to the same commands bit for bit. (The vcan/canplayer case:
test_shadow_vcan.py.)"""

from __future__ import annotations

import io
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import can
import numpy as np

from abs_common.candump import CandumpWriter
from abs_common.dbc import load_contract
from abs_common.wire import Codec
from abs_node.config import load_abs
from abs_node.foreign_report import run_foreign
from abs_node.replay import merged_log
from abs_node.signalmap import load_foreign_map

from ..conftest import ROOT, run_py, wait_ready

LOG = ROOT / "tests" / "data" / "rav4" / "rav4_2019_drive.log.gz"
MAP = ROOT / "configs" / "maps" / "rav4_2019.yaml"
CFG = ROOT / "configs" / "maps" / "vehicle_abs.yaml"
GROUP = "239.74.163.2"
SLOW = bool(os.environ.get("ABS_EMULATED_GUEST"))

# an independent listener: every frame on the bus, counted per ID, until SIGINT
LISTENER = r"""
import json, signal, sys, threading
from collections import Counter
import can
stop = threading.Event()
signal.signal(signal.SIGINT, lambda *a: stop.set())
kw = json.loads(sys.argv[1])
bus = can.Bus(**kw)
open(sys.argv[2], "w").write("ready\n")
n = Counter()
while not stop.is_set():
    m = bus.recv(timeout=0.1)
    if m is not None:
        n[f"{m.arbitration_id:X}"] += 1
bus.shutdown()
print(json.dumps(n))
"""


def contract_cfg():
    cfg = load_abs(str(CFG))
    return cfg, load_contract(cfg.dbc)


def first_seconds(dst: Path, seconds: float, channel: str = "can0") -> list[tuple[float, int, bytes]]:
    """The log's can0 frames of its first ``seconds``, as a candump -l file naming ``channel``
    (what canplayer and python-can's player read); returns them."""
    out = []
    t0 = None
    with open(dst, "w", encoding="ascii") as fh:
        for m in can.LogReader(str(LOG)):
            t0 = m.timestamp if t0 is None else t0
            if m.timestamp - t0 > seconds:
                break
            if str(m.channel) != "can0":
                continue
            fh.write(f"({m.timestamp:f}) {channel} {m.arbitration_id:03X}#{bytes(m.data).hex().upper()}\n")
            out.append((m.timestamp, m.arbitration_id, bytes(m.data)))
    return out


def frames_of(path: Path) -> list[tuple[float, int, bytes]]:
    if not path.exists():
        return []
    return [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(path))]


def start_shadow(out: Path, busargs: list[str], extra: list[str] = (), map_path: Path = MAP) -> subprocess.Popen:
    ready = out.parent / f"{out.name}.ready"
    p = subprocess.Popen([sys.executable, "-m", "abs_node.cli", "shadow", "--map", str(map_path), "--config", str(CFG), "--out", str(out),
                          *busargs, *extra, "--ready-file", str(ready)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_ready(p, ready)
    return p


def wait_idle(p: subprocess.Popen, timeout: float, busy: float = 0.5) -> float:
    """Wait until process ``p`` uses less than ``busy`` of a CPU over 2 s (it has worked
    through its receive queue); returns the seconds waited."""
    tck = os.sysconf("SC_CLK_TCK")

    def cpu() -> float:
        f = Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / tck

    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and p.poll() is None:
        a = cpu()
        time.sleep(2.0)
        if p.poll() is not None or cpu() - a < 2.0 * busy:
            break
    return time.monotonic() - t0


def interrupt(p: subprocess.Popen, timeout: float) -> tuple[int, str]:
    p.send_signal(signal.SIGINT)
    try:
        _, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        _, err = p.communicate()
        raise AssertionError(f"{p.args[2:4]} did not stop on SIGINT: {err[-1500:]}") from None
    return p.returncode, err


def record_lines(run, contract) -> list[str]:
    """A replay's record (its input frames and recomputed controller frames) as shadow.log's lines."""
    abs_ids = {m.frame_id for m in contract.sent_by("ABS")}
    buf = io.StringIO()
    w = CandumpWriter(buf)
    for m in merged_log(iter(run.frames), run.res.out_frames, abs_ids):
        w.on_message_received(m)
    return buf.getvalue().splitlines()


def check_record(out: Path, err: str) -> dict:
    """The shadow sent nothing, and the offline replay of its input.log with its map.yaml
    (--gaps live) recomputes its record line for line: every controller frame bit for bit."""
    cfg, contract = contract_cfg()
    s = json.loads((out / "shadow.json").read_text())
    assert s["sent"] == 0 and s["send_attempts_refused"] == 0, s
    assert ", 0 frames sent (0 send attempts refused)" in err, err
    # one summary line (a fresh HOME may add matplotlib's font-cache warning before it)
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("abs-node shadow on "), err
    assert s["frames"]["fed"] > 1000 and s["steps"] > 500, s
    fmap = load_foreign_map(out / "map.yaml", contract, cfg)
    run = run_foreign(out / "input.log", cfg, contract, fmap, "live")
    offline = record_lines(run, contract)
    last = s["last_frame_t"]
    shadow = [ln for ln in (out / "shadow.log").read_text().splitlines() if float(ln.split()[0][1:-1]) <= last + 0.0005]
    cmd = f" {contract.message('VALVE_CMD').frame_id:03X}#"
    n_cmd = sum(cmd in ln for ln in shadow)
    assert n_cmd > 500
    assert len(shadow) == len(offline)
    assert shadow == offline  # bit for bit, every input and controller frame
    return {"commands_compared": n_cmd, "lines_compared": len(shadow), "steps": s["steps"], "summary": s}


def status_series(lines_or_frames, contract) -> dict:
    st = contract.message("ABS_STATUS")
    codec = Codec(st.cantools_message)
    states = {v: k for k, v in contract.choices("ABS_STATUS", "State").items()}
    codes = {v: k for k, v in contract.choices("ABS_STATUS", "FaultCode").items()}
    t, v, active, faults = [], [], 0, set()
    for ts, fid, data in lines_or_frames:
        if fid != st.frame_id:
            continue
        d = codec.decode(data)
        t.append(ts)
        v.append(float(d["VehSpeedEst"]))
        active += any(int(d[k]) for k in d if k.startswith("Active"))
        if states.get(int(d["State"])) == "FAULT":
            faults.add(codes.get(int(d["FaultCode"])))
    return {"t": np.asarray(t), "v": np.asarray(v), "active": active, "faults": faults}


def compare_with_original(out: Path, played: list[tuple[float, int, bytes]], tmp: Path) -> dict:
    """The shadow's frames are the played ones (none lost or reordered); against the offline
    replay (--gaps live, the original map) of the same frames on their original times: the
    same activations (none), the same fault codes, the estimate close."""
    cfg, contract = contract_cfg()
    warm, inp = frames_of(out / "warmup.log"), frames_of(out / "input.log")
    assert [(i, d) for _, i, d in warm + inp] == [(i, d) for _, i, d in played]
    orig = played[len(warm):]
    offset = statistics.median(a[0] - b[0] for a, b in zip(inp, orig))
    src = tmp / "original_part.log"
    src.write_text("".join(f"({ts:f}) can0 {fid:03X}#{data.hex().upper()}\n" for ts, fid, data in orig), encoding="ascii")
    off = run_foreign(src, cfg, contract, load_foreign_map(MAP, contract, cfg), "live")
    a = status_series(frames_of(out / "shadow.log"), contract)
    b = status_series(off.res.out_frames, contract)
    ok = a["t"] <= inp[-1][0]
    ta = a["t"][ok] - offset
    vb = np.interp(ta, b["t"], b["v"])
    rms_kmh = float(np.sqrt(np.mean((a["v"][ok] - vb) ** 2))) * 3.6
    jitter = [abs((x[0] - y[0]) - offset) for x, y in zip(inp, orig)]
    return {"shadow": a, "offline": b, "rms_kmh": rms_kmh, "offset_s": offset, "jitter_p99_ms": float(np.percentile(jitter, 99)) * 1e3,
            "warmup_frames": len(warm), "fed": len(inp)}


def test_live_translator_is_the_offline_one():
    """ForeignMap.live(cycles).feed, frame by frame, makes the frames of read()+plan()+frames(bridge=False)."""
    from abs_common.logs import LogSource

    cfg, contract = contract_cfg()
    fm = load_foreign_map(MAP, contract, cfg)
    tr = fm.read(LogSource(LOG))
    fm.plan(tr)
    offline = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in fm.frames(tr, False)]
    live_map = load_foreign_map(MAP, contract, cfg)
    cycles = live_map.measured_cycles(LogSource(LOG))
    lv = live_map.live(cycles, channel="can0")
    live = [(m.timestamp, m.arbitration_id, bytes(m.data)) for f in LogSource(LOG) for m in lv.feed(f)]
    assert len(offline) > 8000 and live == offline
    assert lv.trace.stale == tr.stale and lv.trace.ref_v == tr.ref_v
    assert {n: s.cycle_ms for n, s in live_map.sources.items()} == {n: s.cycle_ms for n, s in fm.sources.items()}


def test_shadow_on_udp_multicast(tmp_path, udp_port):
    t_start = time.monotonic()
    played_file = tmp_path / "rav4_30s.log"
    played = first_seconds(played_file, 30.0)
    kw = json.dumps({"interface": "udp_multicast", "channel": GROUP, "port": udp_port})
    lready = tmp_path / "listener.ready"
    listener = subprocess.Popen([sys.executable, "-c", LISTENER, kw, str(lready)], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    busargs = ["-i", "udp_multicast", "-c", GROUP, "--bus-kwargs", f"port={udp_port}"]
    out = tmp_path / "shadow"
    try:
        shadow = start_shadow(out, busargs)
        wait_ready(listener, lready)
        time.sleep(0.3)
        player = run_py(["-m", "can.player", "--bus-kwargs", f"port={udp_port}", "-i", "udp_multicast", "-c", GROUP, str(played_file)],
                        timeout=120)
        assert player.returncode == 0, player.stderr
        time.sleep(0.5)
        rc, err = interrupt(shadow, 60)
    finally:
        if listener.poll() is None:
            listener.send_signal(signal.SIGINT)
        lout, _ = listener.communicate(timeout=30)
    assert rc == 0, err
    heard = Counter(json.loads(lout.strip().splitlines()[-1]))
    # the bus carried exactly the player's frames: no extra ID, none more or fewer
    assert heard == Counter(f"{fid:X}" for _, fid, _ in played), (sum(heard.values()), len(played))
    rec = check_record(out, err)
    cmp = compare_with_original(out, played, tmp_path)
    a, b = cmp["shadow"], cmp["offline"]
    assert a["active"] == 0 and b["active"] == 0  # no activation, as offline
    assert a["faults"] == b["faults"], (a["faults"], b["faults"])
    assert cmp["rms_kmh"] < 1.0, cmp["rms_kmh"]
    rep = json.loads((out / "report.json").read_text())
    assert rep["activations"] == [] and (out / "report.png").stat().st_size > 10_000
    figures = {"played": len(played), "heard": sum(heard.values()), "sent": 0, "commands_compared": rec["commands_compared"],
               "lines_compared": rec["lines_compared"], "bit_exact": True, "rms_kmh": round(cmp["rms_kmh"], 4),
               "faults": sorted(a["faults"]), "warmup_frames": cmp["warmup_frames"], "fed": cmp["fed"],
               "jitter_p99_ms": round(cmp["jitter_p99_ms"], 2), "test_s": round(time.monotonic() - t_start, 1)}
    (tmp_path / "figures.json").write_text(json.dumps(figures))



def test_shadow_without_the_trigger_fails_in_one_line(tmp_path, udp_port):
    p = subprocess.run([sys.executable, "-m", "abs_node.cli", "shadow", "--map", str(MAP), "--config", str(CFG), "--out", str(tmp_path / "o"),
                        "-i", "udp_multicast", "-c", GROUP, "--bus-kwargs", f"port={udp_port}", "--duration", "2"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert p.returncode == 1, p.stderr
    assert p.stderr.startswith("error: ") and p.stderr.count("\n") == 1 and "WHEEL_SPEEDS" in p.stderr, p.stderr
    h = run_py(["-m", "abs_node.cli", "shadow", "--help"])
    assert "listen-only on" in " ".join(h.stdout.split()) and "never transmits" in h.stdout
