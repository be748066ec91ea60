"""plant-node as a separate process against a scripted peer, on udp_multicast and vcan."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time

import pytest

from ..conftest import PEERS, ROOT, wait_ready


def run_plant(tmp_path, interface, channel, port=None, realtime=False, hold=150):
    scen = tmp_path / "scen.yaml"
    scen.write_text("duration_s: 1.0\nend: duration\npedal: {apply_at_s: 0.2, ramp_s: 0.02}\n")
    plant = tmp_path / "plant.yaml"
    plant.write_text("timing: {lockstep_wait_ms: 40}\n")
    ready = tmp_path / "ready"
    busargs = ["-i", interface, "-c", channel] + (["--bus-kwargs", f"port={port}"] if port else [])
    peer = subprocess.Popen(
        [sys.executable, str(PEERS / "plant_peer.py"), "-i", interface, "-c", channel, "--ready", str(ready), "--hold", str(hold)]
        + (["--bus-kwargs", f"port={port}"] if port else []) + (["--realtime"] if realtime else []),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )
    wait_ready(peer, ready)
    time.sleep(0.3)
    p = subprocess.run(
        [sys.executable, "-m", "plant_node.cli", "run", "--config", str(plant), "--scenario", str(scen),
         "--realtime" if realtime else "--lockstep", *busargs],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )
    assert p.returncode == 0, p.stderr
    out, err = peer.communicate(timeout=120)
    assert peer.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1]), p.stderr


def check_lockstep(res, summary):
    c = res["counts"]
    assert c["SIM_TIME"] == 201 and c["WHEEL_SPEEDS"] == 201  # 1 s at 5 ms, cycles 0..200
    assert c["BRAKE_STATUS"] == 201 and c["PLANT_TRUTH"] == 101  # 10 ms frames on every other cycle
    assert c["PLANT_INFO"] == 11  # every 100 ms (the final cycle 200 is one of them)
    assert res["before_sim"] == ["WHEEL_SPEEDS"]  # the trigger is the last plant frame of each cycle
    b = res["brake"]
    # commands held the pressure at zero until cycle 150, then the fail-safe opened the inlet
    assert b["MasterCylPressure"] == pytest.approx(120, abs=1)
    assert b["CaliperPressure_F"] > 100
    assert res["truth"]["ValveFailsafe_F"] == 1
    assert "150 commands, 0 rejected, 50 cycles without one" in summary


def test_plant_lockstep_against_scripted_peer_udp(tmp_path, udp_port):
    res, summary = run_plant(tmp_path, "udp_multicast", "239.74.163.2", udp_port)
    check_lockstep(res, summary)


def test_plant_realtime_paces_at_5_ms_udp(tmp_path, udp_port):
    res, summary = run_plant(tmp_path, "udp_multicast", "239.74.163.2", udp_port, realtime=True, hold=1000)
    assert res["ws_period_ms"] == pytest.approx(5.0, rel=0.05)
    assert res["counts"]["SIM_TIME"] == 0  # never in real time
    assert res["counts"]["WHEEL_SPEEDS"] == 201  # cycles at 0, 5, ... 1000 ms: the last one (the final frames) as in lock-step
    commands = int(re.search(r"(\d+) commands", summary).group(1))
    assert commands >= 180  # the peer's answers were applied (a loaded machine may lose a few)


@pytest.mark.vcan
def test_plant_lockstep_against_scripted_peer_vcan(tmp_path, vcan):
    res, summary = run_plant(tmp_path, "socketcan", vcan)
    check_lockstep(res, summary)
