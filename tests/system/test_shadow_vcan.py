"""abs-node shadow on SocketCAN: can-utils' canplayer plays the RAV4 log onto vcan0, candump is
the independent listener; the shadow sends nothing and its record replays bit for bit."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from collections import Counter

import pytest
import yaml

from .test_shadow import (
    MAP,
    SLOW,
    check_record,
    contract_cfg,
    first_seconds,
    frames_of,
    interrupt,
    start_shadow,
    status_series,
    wait_idle,
)


@pytest.mark.vcan
def test_shadow_on_vcan_with_canplayer(tmp_path, vcan):
    t_start = time.monotonic()
    played_file = tmp_path / "rav4_20s.log"
    played = first_seconds(played_file, 20.0, channel=vcan)  # candump -l format, vcan0 for can0, no can1 frames
    # candump writes to a file (a pipe nobody reads would stall it and its socket would drop
    # frames), with an 8 MiB receive queue (-r) for a guest that does not schedule it for a while
    dump_file = tmp_path / "candump.log"
    with open(dump_file, "w") as fh:
        dump = subprocess.Popen(["candump", "-L", "-r", str(8 << 20), vcan], stdout=fh, stderr=subprocess.PIPE, text=True)
    # the map with every cycle given (no warm-up): canplayer in the emulated, loaded guest sends
    # in bursts, and a cycle measured from bursts (0.3 ms once) means nothing; the warm-up's
    # measurement is the udp_multicast test's
    raw = yaml.safe_load(MAP.read_text())
    raw["dbc"] = str((MAP.parent / raw["dbc"]).resolve())
    for name, cyc in (("WHEEL_SPEEDS", 10), ("VSC1S29", 20), ("SPEED", 20)):
        raw["sources"].setdefault(name, {})["cycle_ms"] = cyc
    fmap = tmp_path / "rav4_cycles.yaml"
    fmap.write_text(yaml.safe_dump(raw, sort_keys=False))
    out = tmp_path / "shadow"
    shadow = None
    try:
        # an 8 MiB receive queue: a shadow that is not scheduled for a while (the emulated VM)
        # computes late instead of losing frames; its times are the kernel's receive times
        shadow = start_shadow(out, ["-i", "socketcan", "-c", vcan, "--rcvbuf", str(8 << 20)], map_path=fmap)
        time.sleep(2.0 if SLOW else 0.5)
        p = subprocess.run(["canplayer", "-I", str(played_file)], capture_output=True, text=True, timeout=300, check=False)
        assert p.returncode == 0, p.stderr
        waited = wait_idle(shadow, 600 if SLOW else 60)  # the shadow works through its queue
        rc, err = interrupt(shadow, 300 if SLOW else 60)
    finally:
        if shadow is not None and shadow.poll() is None:
            shadow.kill()
        dump.send_signal(signal.SIGINT)
        dump.communicate(timeout=60)
    dout = dump_file.read_text()
    assert rc == 0, err
    heard = Counter(ln.split()[2].split("#")[0] for ln in dout.splitlines() if ln.startswith("("))
    # candump saw exactly canplayer's frames: the shadow put none on the bus
    assert heard == Counter(f"{fid:03X}" for _, fid, _ in played), (sum(heard.values()), len(played))
    s = json.loads((out / "shadow.json").read_text())
    assert s["frames"]["received"] == len(played), s["frames"]
    assert s["frames"]["warmup"] == 0 and s["sources"]["WHEEL_SPEEDS"]["cycle_from"] == "map"
    rec = check_record(out, err)
    _, contract = contract_cfg()
    st = status_series(frames_of(out / "shadow.log"), contract)
    assert st["active"] == 0
    figures = {"played": len(played), "heard": sum(heard.values()), "received": s["frames"]["received"], "sent": 0,
               "commands_compared": rec["commands_compared"], "bit_exact": True, "faults": sorted(st["faults"]),
               "drain_wait_s": round(waited, 1),
               "test_s": round(time.monotonic() - t_start, 1)}
    (tmp_path / "figures.json").write_text(json.dumps(figures))

