"""The DBC: readable without warnings, complete, and within the bus-load budget."""

from __future__ import annotations

import math
import subprocess
import sys

import cantools
import pytest

from abs_common.busload import bus_load, frame_bits
from abs_common.wire import Encoder, Parser

from ..conftest import ROOT

DBC = ROOT / "dbc" / "abs_testcell.dbc"


def test_cantools_dump_is_clean():
    p = subprocess.run([sys.executable, "-m", "cantools", "dump", str(DBC)], capture_output=True, text=True)
    assert p.returncode == 0
    assert p.stderr.strip() == ""
    assert "VALVE_CMD" in p.stdout and "Cycle time:     5 ms" in p.stdout


def test_strict_load_and_contract_rules(contract):
    db = cantools.database.load_file(str(DBC), strict=True)
    assert len(db.messages) == len(contract.messages) >= 10
    for spec in contract.messages.values():
        assert spec.frame_id < 0x800  # 11-bit
        assert spec.cycle_time_ms > 0
        assert spec.signals["CRC"].minimum == 0 and spec.signals["AliveCounter"].maximum == 15
        for sig in spec.cantools_message.signals:
            assert sig.comment, f"{spec.name}.{sig.name} has no comment"
            assert sig.minimum is not None and sig.maximum is not None
        assert spec.cantools_message.comment
    ids = [s.data_id for s in contract.messages.values()]
    assert len(set(ids)) == len(ids)
    assert contract.bitrate == 500_000


def test_required_signals_and_resolutions(contract):
    ws = contract.message("WHEEL_SPEEDS").signals
    assert ws["WheelSpeed_F"].scale <= 0.01 and ws["WheelSpeed_R"].unit == "rad/s"
    assert {"WheelQual_F", "WheelQual_R"} <= ws.keys()
    ax = contract.message("VEHICLE_MOTION").signals["AccelX"]
    assert ax.scale <= 0.001 and ax.minimum <= -2 and ax.maximum >= 2
    cmd = contract.message("VALVE_CMD").signals
    assert cmd["ApplyDuty_F"].scale <= 0.5 and cmd["Mode_R"].choices == {0: "PASSIVE", 1: "ACTIVE"}
    st = contract.message("ABS_STATUS").signals
    assert {"State", "Active_F", "Active_R", "VehSpeedEst", "Slip_F", "Slip_R", "FaultCode"} <= st.keys()
    assert {"TargetSlip_F", "TargetSlip_R"} <= contract.message("ABS_DIAG").signals.keys()
    assert {"VehSpeedTrue", "SlipTrue_F", "SlipTrue_R"} <= contract.message("PLANT_TRUTH").signals.keys()
    assert {"SimTime", "Distance"} <= contract.message("PLANT_STATE").signals.keys()
    assert {"PedalSwitch", "MasterCylPressure", "CaliperPressure_F", "CaliperPressure_R"} <= contract.message("BRAKE_STATUS").signals.keys()


@pytest.mark.parametrize("edge", ["minimum", "maximum"])
def test_round_trip_every_message_at_signal_limits(contract, edge):
    names = list(contract.messages)
    enc = Encoder(contract, names)
    par = Parser(contract, names)
    for name in names:
        spec = contract.message(name)
        sig = {s: getattr(spec.signals[s], edge) for s in spec.payload_signals}
        msg = enc.encode(name, sig)
        assert msg.dlc == spec.dlc and len(msg.data) == spec.dlc
        assert par.feed(msg, 0) == "ok", name
        got = par.values(name)
        for s, want in sig.items():
            assert math.isclose(got[s], want, abs_tol=spec.signals[s].scale / 2 + 1e-9), (name, s, got[s], want)


def test_bus_load_under_30_percent_at_5_ms(contract):
    load = bus_load(contract, 5.0)
    assert load.worst_case < 0.30
    assert 0.20 < load.nominal < load.worst_case
    assert frame_bits(8, True) == 135 and frame_bits(8, False) == 111


def test_the_dbc_names_the_wheels():
    from abs_common.dbc import load_contract

    tc, car = load_contract(), load_contract("abs_vehicle.dbc")
    assert [(c.suffix, c.name, c.axle) for c in tc.channels] == [("_F", "front", "front"), ("_R", "rear", "rear")]
    assert [(c.suffix, c.axle, c.side) for c in car.channels] == [
        ("_FL", "front", "left"), ("_FR", "front", "right"), ("_RL", "rear", "left"), ("_RR", "rear", "right")]
    # the messages both DBCs share unchanged keep their IDs; those that changed have their own
    for name in ("VEHICLE_MOTION", "VALVE_CMD_AUTH", "ABS_TIMING", "PLANT_STATE", "PLANT_INFO", "SIM_TIME"):
        assert tc.message(name).frame_id == car.message(name).frame_id
    for name in ("WHEEL_SPEEDS", "VALVE_CMD", "BRAKE_STATUS", "ABS_STATUS", "ABS_DIAG", "PLANT_TRUTH"):
        assert tc.message(name).frame_id != car.message(name).frame_id


def test_the_controller_fills_every_frame_of_either_dbc():
    from abs_common.dbc import load_contract
    from abs_node.node import require_contract

    for c in (load_contract(), load_contract("abs_vehicle.dbc")):
        require_contract(c)  # every message it sends completely, every signal it reads present


def test_a_log_tells_its_dbc(tmp_path):
    import can

    from abs_common.dbc import load_contract
    from abs_common.logs import guess_contract

    for dbc in (None, "abs_vehicle.dbc"):
        c = load_contract(dbc)
        ws = c.message("WHEEL_SPEEDS")
        path = tmp_path / f"{ws.frame_id}.log"
        with can.Logger(str(path)) as w:
            for k in range(3):
                w.on_message_received(can.Message(timestamp=k * 0.005, arbitration_id=ws.frame_id, data=bytes(ws.dlc), is_extended_id=False))
        assert guess_contract(path).path == c.path
