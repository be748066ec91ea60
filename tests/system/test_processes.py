"""Two separate processes exchanging protected frames on a real bus."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from ..conftest import PEERS, ROOT, wait_ready


def exchange(tmp_path, interface, channel, port=None, count=120, corrupt=30):
    ready = tmp_path / "ready"
    extra = ["--bus-kwargs", f"port={port}"] if port else []
    rx = subprocess.Popen(
        [sys.executable, str(PEERS / "wire_peer.py"), "recv", "-i", interface, "-c", channel, "--count", str(count), "--ready", str(ready), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )
    wait_ready(rx, ready)
    time.sleep(0.2)
    tx = subprocess.run(
        [sys.executable, str(PEERS / "wire_peer.py"), "send", "-i", interface, "-c", channel, "--count", str(count), "--corrupt", str(corrupt), *extra],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )
    assert tx.returncode == 0, tx.stderr
    out, err = rx.communicate(timeout=120)
    assert rx.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def check(res, count=120):
    assert res["results"].get("ok") == count - 2  # the corrupted frame and the one after it (counter jump)
    assert res["results"].get("crc") == 1
    assert res["results"].get("counter_jump") == 1
    assert res["last"]["WheelSpeed_F"] == pytest.approx((count - 1) * 0.25)
    assert res["last"]["WheelSpeed_R"] == pytest.approx(600.0)
    assert res["last"]["WheelQual_R"] == 1


def test_two_processes_over_udp_multicast(tmp_path, udp_port):
    res = exchange(tmp_path, "udp_multicast", "239.74.163.2", udp_port)
    assert "udp_multicast" in res["bus"]
    check(res)


@pytest.mark.vcan
def test_two_processes_over_vcan(tmp_path, vcan):
    res = exchange(tmp_path, "socketcan", vcan)
    assert "socketcan" in res["bus"]
    check(res)
