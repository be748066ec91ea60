"""Spoofed and injected frames: a third node with the right IDs.

In-process (exact accounting, the frames the bus would carry): a spoofer's frames
without valid protection are rejected every time and counted; one that knows the E2E
scheme can command the valves unless commands are authenticated (SecOC style), and
then it cannot: no spoofed or replayed command is ever applied. On a real bus
(udp_multicast, three processes): the controller sees a foreign sender of its own
command ID and goes to FAULT FOREIGN_SENDER, and an authenticated closed loop runs
with a spoofer on the bus without applying one of its commands.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time

import can
import numpy as np
import pytest

from abs_common import config as cfgmod
from abs_common.dbc import load_contract
from abs_common.e2e import Profile2
from abs_common.secoc import FreshnessStore, SecOCError, Signer, Verifier, load_key, mac
from abs_node.config import AbsConfig
from abs_node.node import AbsNode
from abs_testcell.runner import resolved_configs
from plant_node.config import PlantConfig
from abs_testcell.lockstep import Lockstep
from plant_node.node import PlantNode

from ..conftest import ROOT, run_py

KEY_HEX = "4f1c9a0b7d2e83f6a5c4b3d2e1f00718"


@pytest.fixture
def key_file(tmp_path):
    p = tmp_path / "cmd.key"
    p.write_text(KEY_HEX + "\n")
    return p


def loop(auth_key=None, spoof=None, seed=0, scenario="fig5_dry_slip010"):  # noqa: ANN001
    """Closed loop in process; ``spoof(cycle, rng, genuine_frames) -> frames`` adds a third
    node's frames after the controller's. Returns (plant, node, applied, spoofed payloads)."""
    scen, spath, plant_raw, abs_raw = resolved_configs(scenario, None, None, None)
    abs_raw["clock"] = "sim"
    if auth_key:
        sec = {"authenticate_commands": True, "key_file": str(auth_key)}
        plant_raw["security"] = abs_raw["security"] = sec
    plant = PlantNode(cfgmod.build(PlantConfig, plant_raw, "plant"), scen, lockstep=True)
    node = AbsNode(cfgmod.build(AbsConfig, abs_raw, "abs"), plant.contract)
    applied: list[tuple] = []
    orig = plant.cell.set_command

    def record(cmd):  # noqa: ANN001
        applied.append(cmd)
        orig(cmd)

    plant.cell.set_command = record
    rng = np.random.default_rng(seed)
    spoofed: list[bytes] = []
    cycle = [0]

    def to_plant(answer):  # noqa: ANN001 - the genuine answer, then the third node's frames
        extra = spoof(cycle[0], rng, answer) if spoof else []
        spoofed.extend(bytes(m.data) for m in extra if m.arbitration_id == 0xA0)
        cycle[0] += 1
        return answer + extra

    Lockstep(plant, node, to_plant=to_plant).run()
    return plant, node, applied, spoofed


def is_spoofed(c) -> bool:  # noqa: ANN001 - a plant ValveCommand
    return not c.passive[0] and abs(c.apply[0] - SPOOF_DUTY / 100) < 1e-6 and abs(c.apply[1] - SPOOF_DUTY / 100) < 1e-6


SPOOF_DUTY = 77.7
C = load_contract()
E2E = Profile2()
CMD = C.message("VALVE_CMD")


def forged_command(rng, counter, apply=SPOOF_DUTY):  # noqa: ANN001
    """Apply at SPOOF_DUTY on both wheels (a value the controller never sends on both at
    once), with a valid E2E CRC and the given alive counter."""
    sig = {"Mode_F": 1, "Mode_R": 1, "ApplyDuty_F": apply, "ReleaseDuty_F": 0, "ApplyDuty_R": apply, "ReleaseDuty_R": 0, "TriggerCounter": 0}
    raw = bytearray(CMD.cantools_message.encode({"CRC": 0, "AliveCounter": counter, **sig}))
    E2E.protect(raw, CMD.data_ids)
    return can.Message(arbitration_id=CMD.frame_id, data=bytes(raw), is_extended_id=False)


def test_spoofed_frames_without_valid_protection_are_rejected_every_time():
    def spoof(k, rng, genuine):  # noqa: ANN001
        out = []
        if k % 2 == 0:  # a command with a random CRC
            m = forged_command(rng, int(rng.integers(16)))
            m.data[0] ^= 0xA5
            out.append(m)
        return out

    plant, node, applied, spoofed = loop(spoof=spoof)
    assert len(spoofed) > 400
    assert plant.stats.rejected_commands == len(spoofed)  # each one, counted
    assert not any(is_spoofed(c) for c in applied)  # none applied


def test_spoofed_sensor_frames_are_rejected_and_counted():
    ws = C.message("WHEEL_SPEEDS")

    scen, spath, plant_raw, abs_raw = resolved_configs("fig5_dry_slip010", None, None, None)
    abs_raw["clock"] = "sim"
    plant = PlantNode(cfgmod.build(PlantConfig, plant_raw, "plant"), scen, lockstep=True)
    node = AbsNode(cfgmod.build(AbsConfig, abs_raw, "abs"), plant.contract)
    rng = np.random.default_rng(1)
    n_spoof = 0

    def third_node(k):  # noqa: ANN001 - wheel speeds with a random payload, so a wrong CRC
        nonlocal n_spoof
        n_spoof += 1
        return [can.Message(arbitration_id=ws.frame_id, data=bytes(rng.bytes(ws.dlc)), is_extended_id=False)]

    Lockstep(plant, node, extra_to_node=third_node).run()
    st = node.parser.state("WHEEL_SPEEDS").stats
    assert st.crc_errors + st.counter_jumps + st.counter_repeats >= n_spoof - n_spoof // 16 - 2
    assert node.parser.rejected() >= n_spoof * 0.9


def knows_the_crc(k, rng, genuine):  # noqa: ANN001
    """A spoofer that knows E2E Profile 2: after each genuine command it sends full apply
    with the next alive counter (and, against authentication, a made-up authenticator)."""
    out = []
    for g in genuine:
        if g.arbitration_id == CMD.frame_id and k > 300:
            out.append(forged_command(rng, ((g.data[1] & 0x0F) + 1) & 0x0F))
            auth = C.message("VALVE_CMD_AUTH")
            buf = bytearray(8)
            buf[1] = int(rng.integers(16))
            buf[2:8] = rng.bytes(6)
            E2E.protect(buf, auth.data_ids)
            out.append(can.Message(arbitration_id=auth.frame_id, data=bytes(buf), is_extended_id=False))
    return out


def test_without_authentication_a_sender_that_knows_the_crc_commands_the_valves():
    """The threat SecOC answers: E2E alone lets a spoofer that knows the scheme in."""
    plant, node, applied, spoofed = loop(spoof=knows_the_crc)
    full = [c for c in applied if is_spoofed(c)]
    assert len(spoofed) > 100 and len(full) > 50


def test_with_authentication_no_spoofed_command_is_applied(key_file):
    plant, node, applied, spoofed = loop(auth_key=key_file, spoof=knows_the_crc)
    assert len(spoofed) > 100
    assert not any(is_spoofed(c) for c in applied)
    ex = plant.stats.extra
    assert ex.get("authentication_failures", 0) + ex.get("rejected_authenticators", 0) + ex.get("unauthenticated_commands", 0) >= len(spoofed)
    # (the genuine command of a cycle the spoofer hit is lost too: the plant falls back to base braking)


def test_authenticated_loop_applies_every_genuine_command(key_file):
    plant, node, applied, _ = loop(auth_key=key_file)
    assert plant.stats.commands == len(applied) > 900
    assert plant.stats.rejected_commands == 0 and not plant.stats.extra
    assert plant.auth.counts() == {"accepted": plant.stats.commands, "bad_mac": 0, "stale": 0}


def test_replayed_and_tampered_authenticated_commands_are_rejected(key_file, tmp_path):
    key = load_key(key_file)
    s = Signer(key, CMD.data_id, FreshnessStore(tmp_path / "fv"))
    v = Verifier(key, CMD.data_id)
    frames = [(bytes([i] * 8), *s.sign(bytes([i] * 8))) for i in range(20)]
    assert all(v.verify(p, fv, t) for p, fv, t in frames[:10])
    assert not v.verify(*frames[5])  # replayed: behind the last accepted
    p, fv, t = frames[10]
    assert not v.verify(b"\xff" * 8, fv, t)  # payload changed, MAC kept
    assert not v.verify(p, fv, bytes(4))  # MAC guessed
    assert v.verify(p, fv, t)
    assert v.counts() == {"accepted": 11, "bad_mac": 2, "stale": 1}
    # a restarted sender continues ahead of every value it used (freshness file)
    s2 = Signer(key, CMD.data_id, FreshnessStore(tmp_path / "fv"))
    p2 = b"\x01" * 8
    fv2, t2 = s2.sign(p2)
    assert v.verify(p2, fv2, t2)
    # a restarted receiver finds the full freshness value again
    v2 = Verifier(key, CMD.data_id)
    assert v2.verify(p2, fv2, t2) and v2.last == s2.freshness.fv
    assert mac(key, CMD.data_id, p2, s2.freshness.fv) == t2


@pytest.mark.parametrize("text,why", [(None, "No such file"), ("abc", "not hex"), ("00" * 8, "at least 16")])
def test_bad_key_files_are_one_line_errors(tmp_path, text, why):
    p = tmp_path / "k"
    if text is not None:
        p.write_text(text)
    with pytest.raises(SecOCError, match=why):
        load_key(p)
    cfg = tmp_path / "abs.yaml"
    cfg.write_text(f"security: {{authenticate_commands: true, key_file: {p}}}\n")
    r = run_py(["-m", "abs_node.cli", "run", "--config", str(cfg), "-i", "udp_multicast", "--bus-kwargs", "port=47001"], timeout=60)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and r.stderr.startswith("error: "), r.stderr


def _spoofer(args, seconds, mode):  # noqa: ANN001
    return subprocess.Popen([sys.executable, str(ROOT / "tests" / "peers" / "spoofer.py"), *args, "--seconds", str(seconds), "--mode", mode],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_foreign_sender_of_the_command_id_is_a_fault_on_a_bus(tmp_path, udp_port, contract):
    """A third process sends VALVE_CMD (bad protection) while the controller runs: the
    controller notices its own ID from someone else and faults FOREIGN_SENDER."""
    bus = ["-i", "udp_multicast", "--bus-kwargs", f"port={udp_port}"]
    out = tmp_path / "run"
    run = subprocess.Popen([sys.executable, "-m", "abs_testcell.cli", "run", "realtime_10s", "--realtime", "--sched-fifo", "--out", str(out), "--no-plot", *bus],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6)  # both nodes up and the stop under way
    sp = _spoofer(bus, 1.0, "bad_crc")
    so, se = sp.communicate(timeout=60)
    assert sp.returncode == 0, se
    sent = int(so.split()[0])
    o, e = run.communicate(timeout=120)
    # the run fails and says why: frames of a second sender, and a fault it does not expect
    assert run.returncode == 1 and "second sender (VALVE_CMD" in e and "incomplete log" not in e, e[-2000:]
    # FOREIGN_SENDER trips (the latched code is the first fault: on a loaded machine that
    # can be an input timeout before the spoofer starts, so the summary's count is checked)
    summary = json.loads((out / "abs_node.summary.json").read_text())
    assert summary["faults_seen"].get("FOREIGN_SENDER", 0) > 0, summary
    plant_says = (out / "plant_node.stderr").read_text()
    m = re.search(r"(\d+) rejected", plant_says)
    assert m and int(m.group(1)) >= sent, plant_says[-1500:]  # the plant rejected every spoofed command
    assert sent > 100
