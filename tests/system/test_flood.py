"""Load: a flood of high-priority frames on the bus while the closed loop runs in real
time. The controller either keeps its deadlines or fails safe (FAULT, passive valves),
never crashes, and recovers by its rules once the flood stops."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

from abs_common.bus import BusSpec, open_bus
from abs_common.logs import read_log

from ..conftest import ROOT, scenario_file, udp_args


def test_flood_on_udp_multicast_keeps_deadlines_or_fails_safe_and_recovers(tmp_path, udp_port, contract):
    bus_args = udp_args(udp_port)
    scen = scenario_file(tmp_path / "flood.yaml", "dry stop with a flood mid-stop; pedal released at 7.5 s", "dry_drum", 12.0,
                         "{apply_at_s: 1.5, ramp_s: 0.05, release_at_s: 7.5}", more="end: duration\n")
    out = tmp_path / "run"
    run = subprocess.Popen([sys.executable, "-m", "abs_testcell.cli", "run", str(scen), "--realtime", "--out", str(out), "--no-plot", *bus_args],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    bus, _ = open_bus(BusSpec("udp_multicast", None, None, {"port": udp_port}))
    st = contract.message("ABS_STATUS")
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end:
            m = bus.recv(0.5)
            if m is not None and m.arbitration_id == st.frame_id and contract.db.decode_message(m.arbitration_id, m.data)["State"] == "ACTIVE":
                break
        else:
            raise AssertionError("never ACTIVE")
    finally:
        bus.shutdown()
    fl = subprocess.run([sys.executable, str(ROOT / "tests" / "peers" / "flooder.py"), *bus_args, "--seconds", "1.5"],
                        cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert fl.returncode == 0, fl.stderr
    flooded = int(fl.stdout.split()[0])
    o, e = run.communicate(timeout=120)
    # the run judges itself: a flood that made the controller fault or miss deadlines makes
    # it an invalid run (exit 1, one line naming what happened), never an incomplete log
    assert run.returncode in (0, 1), e[-2000:]
    assert "incomplete log" not in e and "Traceback" not in e, e[-2000:]
    if run.returncode == 1:
        assert "error: " in e and ("fault" in e or "late" in e or "command" in e), e[-2000:]
    d = read_log(out / "run.log")
    s = d["ABS_STATUS"]
    state = s.get("State")
    fault = state == 3
    cmd = d["VALVE_CMD"]
    for sig in ("ApplyDuty_F", "ReleaseDuty_F", "ApplyDuty_R", "ReleaseDuty_R"):
        assert cmd.get(sig).min() >= 0 and cmd.get(sig).max() <= 100
    assert flooded > 5000  # (several thousand frames a second from one Python process)
    if fault.any():  # failed safe: passive from the fault on, until it recovered
        t_f = s.t[np.argmax(fault)]
        # (room to recover: 1 s of good input after the release at 7.5 s, and a late plant
        # cycle on a loaded machine restarts that second; the last state is SHUTDOWN)
        rec = np.nonzero(~fault & (state != 4) & (s.t > t_f))[0]
        t_end = s.t[rec[0]] if len(rec) else np.inf
        during = (cmd.t > t_f + 0.011) & (cmd.t < t_end)
        assert ((cmd.get("Mode_F")[during] < 0.5) & (cmd.get("Mode_R")[during] < 0.5)).all()
        assert len(rec) and state[rec[0]] == 1, "recovered to READY (standstill, pedal released)"
    else:  # kept its deadlines through the flood
        tm = d["ABS_TIMING"]
        assert tm.get("LateCycles").max() < 10, tm.get("LateCycles").max()
    code = contract.choice_name("ABS_STATUS", "FaultCode", int(s.get("FaultCode")[np.argmax(fault)])) if fault.any() else "-"
    print(f"flood {flooded} frames in 1.5 s; fault {code}; late cycles {d['ABS_TIMING'].get('LateCycles').max()}")
