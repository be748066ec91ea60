"""The node's cycle without a bus: frames in through ``feed``, ``step(now_ns)`` returns
the cycle's frames; nothing is sent and no clock is read."""

from __future__ import annotations

from abs_common.wire import Encoder
from abs_node.config import load_abs
from abs_node.node import AbsNode

P = 5_000_000


def frames(enc, k, omega=50.0, pedal=0):
    w = omega + 0.01 * (k % 5)
    return [
        enc.encode("BRAKE_STATUS", {"PedalSwitch": pedal, "MasterCylPressure": 60.0 * pedal, "CaliperPressure_F": 60.0 * pedal, "CaliperPressure_R": 60.0 * pedal}),
        enc.encode("VEHICLE_MOTION", {"AccelQual": 0, "DrumQual": 0, "AccelX": -0.3 * pedal + 0.0001 * (k % 7), "DrumSpeed": 15.0}),
        enc.encode("WHEEL_SPEEDS", {"WheelQual_F": 0, "WheelQual_R": 0, "WheelSpeed_F": w, "WheelSpeed_R": w}),
    ]


def decode(contract, msgs):
    return {contract.by_id[m.arbitration_id].name: contract.db.decode_message(m.arbitration_id, m.data) for m in msgs}


def test_without_inputs_the_node_is_init_and_passive(contract):
    node = AbsNode(load_abs(), contract)
    out = decode(contract, node.step(0))
    assert out["ABS_STATUS"]["State"] == "INIT"
    assert out["VALVE_CMD"]["Mode_F"] == "PASSIVE" and out["VALVE_CMD"]["Mode_R"] == "PASSIVE"
    assert set(out) == {"ABS_STATUS", "ABS_DIAG", "ABS_TIMING", "VALVE_CMD"}  # diag and timing on cycle 0


def test_a_trigger_frame_makes_a_step_due_and_the_node_ready(contract):
    node = AbsNode(load_abs(), contract)
    enc = Encoder(contract, ["WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS"])
    due = [node.feed(m, 0) for m in frames(enc, 0)]
    assert due == [False, False, True]  # WHEEL_SPEEDS is the trigger
    out = decode(contract, node.step(0))
    assert out["ABS_STATUS"]["State"] == "READY" and out["ABS_STATUS"]["VehSpeedEst"] > 14.0
    assert out["VALVE_CMD"]["TriggerCounter"] == 0  # it names the trigger frame it answers


def test_braking_at_high_slip_activates_the_controller(contract):
    node = AbsNode(load_abs(), contract)
    enc = Encoder(contract, ["WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS"])
    for k in range(200):  # rolling free at 15 m/s (50 rad/s): the estimate settles
        for m in frames(enc, k):
            node.feed(m, k * P)
        node.step(k * P)
    for k in range(200, 208):  # the pedal, the wheels slowing to 30 % slip (240 m/s^2 at the rim)
        for m in frames(enc, k, omega=max(35.0, 50.0 - 4.0 * (k - 199)), pedal=1):
            node.feed(m, k * P)
        out = decode(contract, node.step(k * P))
    assert out["ABS_STATUS"]["State"] == "ACTIVE" and out["VALVE_CMD"]["Mode_F"] == "ACTIVE"
    assert out["VALVE_CMD"]["ReleaseDuty_F"] > 0  # beyond the 10 % target: release


def test_the_goodbye_is_shutdown_then_passive(contract):
    node = AbsNode(load_abs(), contract)
    out = node.passive_frames()
    d = decode(contract, out)
    assert [contract.by_id[m.arbitration_id].name for m in out] == ["ABS_STATUS", "VALVE_CMD"]
    assert d["ABS_STATUS"]["State"] == "SHUTDOWN" and d["VALVE_CMD"]["Mode_F"] == "PASSIVE"
