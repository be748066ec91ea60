"""Signal maps for real buses (abs_node.signalmap): every feature of the map on a small
synthetic foreign DBC, and the vehicle profile's defaults."""

from __future__ import annotations

import math

import can
import cantools
import pytest

from abs_common.config import ConfigError
from abs_common.dbc import load_contract
from abs_common.wire import Codec
from abs_node.config import AbsConfig, load_abs
from abs_node.signalmap import CHECKSUMS, ForeignMap, converter, register_checksum

DBC = """VERSION ""
NS_ :
BS_:
BU_: CAR
BO_ 100 WHEELS: 8 CAR
 SG_ FL : 0|12@1+ (0.1,0) [0|409.5] "km/h" CAR
 SG_ FR : 12|12@1+ (0.1,0) [0|409.5] "km/h" CAR
 SG_ RL : 24|12@1+ (0.1,0) [0|409.5] "km/h" CAR
 SG_ RR : 36|12@1+ (0.1,0) [0|409.5] "km/h" CAR
 SG_ CNT : 48|4@1+ (1,0) [0|15] "" CAR
 SG_ CHK : 56|8@1+ (1,0) [0|255] "" CAR
BO_ 200 ACC: 4 CAR
 SG_ AX : 0|16@1- (0.001,0) [-32|32] "m/s^2" CAR
BO_ 300 MUXED: 8 CAR
 SG_ PAGE M : 0|8@1+ (1,0) [0|255] "" CAR
 SG_ BRK m0 : 8|1@1+ (1,0) [0|1] "" CAR
 SG_ PRESS m0 : 16|16@1+ (0.1,0) [0|6553] "bar" CAR
 SG_ VREF m1 : 8|16@1+ (0.01,0) [0|655] "km/h" CAR
BO_ 400 GEAR: 2 CAR
 SG_ G : 0|4@1+ (1,0) [0|15] "" CAR
BO_ 1280 SIMLIKE: 8 CAR
 SG_ X : 0|8@1+ (1,0) [0|255] "" CAR
BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_ "GenMsgCycleTime" BO_ 200 20;
VAL_ 400 G 0 "P" 1 "R" 2 "N" 3 "D" ;
"""

MAP = """dbc: car.dbc
channel: can0
reference: {source: MUXED.VREF, unit: km/h}
sources:
  WHEELS: {checksum: {kind: toyota, signal: CHK}, counter: {signal: CNT}, timeout_ms: 50}
  GEAR: {cycle_ms: 100, timeout_ms: 1000}
messages:
  WHEEL_SPEEDS:
    trigger: WHEELS
    signals:
      WheelSpeed_FL: {source: WHEELS.FL, unit: km/h}
      WheelSpeed_FR: {mean: [WHEELS.FL, WHEELS.FR], unit: km/h}
      WheelSpeed_RL: {min: [WHEELS.RL, WHEELS.RR], unit: km/h}
      WheelSpeed_RR: {max: [WHEELS.RL, WHEELS.RR], unit: km/h}
      WheelQual_FL: {value: 0}
      WheelQual_FR: {value: 0}
      WheelQual_RL: {value: 0}
      WheelQual_RR: {value: 0}
  VEHICLE_MOTION:
    signals:
      AccelX: {source: ACC.AX, unit: m/s^2}
      AccelQual: {source: GEAR.G, enum: [R]}
      DrumQual: {source: GEAR.G, enum: [0, 2]}
      DrumSpeed: {select: [MUXED.VREF], unit: km/h}
  BRAKE_STATUS:
    signals:
      PedalSwitch: {source: MUXED.BRK}
      MasterCylPressure: {source: MUXED.PRESS, scale: 2.0, offset: 1.0, unit: bar}
      CaliperPressure_FL: {value: 0}
      CaliperPressure_FR: {value: 0}
      CaliperPressure_RL: {value: 0}
      CaliperPressure_RR: {value: 0}
"""

CAR = load_contract("dbc/abs_vehicle.dbc")


@pytest.fixture
def car(tmp_path):
    (tmp_path / "car.dbc").write_text(DBC)
    (tmp_path / "map.yaml").write_text(MAP)
    return tmp_path


def fmap(d, text=None, cfg=None):
    if text is not None:
        (d / "map.yaml").write_text(text)
    return ForeignMap(d / "map.yaml", CAR, cfg or load_abs(None, {"dbc": "dbc/abs_vehicle.dbc"}))


def wheels_frame(db, t, kph, cnt, chk_ok=True, channel="can0"):
    m = db.get_message_by_name("WHEELS")
    data = bytearray(m.encode({"FL": kph[0], "FR": kph[1], "RL": kph[2], "RR": kph[3], "CNT": cnt % 16, "CHK": 0}))
    data[7] = CHECKSUMS["toyota"](100, bytes(data)) ^ (0 if chk_ok else 0x55)
    return can.Message(timestamp=t, arbitration_id=100, data=bytes(data), is_extended_id=False, channel=channel)


def frame(db, name, t, sig, channel="can0"):
    m = db.get_message_by_name(name)
    return can.Message(timestamp=t, arbitration_id=m.frame_id, data=m.encode(sig), is_extended_id=False, channel=channel)


def drive(d, n=100, bad=(), jump_at=None, silent=None, other_channel=False):
    """n cycles of 10 ms: wheels (FL 36, FR 38, RL 40, RR 44 km/h), ACC every 20 ms,
    MUXED pages alternating, GEAR every 100 ms (R for the first 50 cycles)."""
    db = cantools.database.load_file(str(d / "car.dbc"))
    out = []
    cnt = 0
    for k in range(n):
        t = 1000.0 + k * 0.01
        cnt += 3 if k == jump_at else 1
        if silent is None or not silent[0] <= k < silent[1]:
            out.append(wheels_frame(db, t, (36.0, 38.0, 40.0, 44.0), cnt, k not in bad))
        if k % 2 == 0:
            out.append(frame(db, "ACC", t + 0.001, {"AX": -4.903325}))
        out.append(frame(db, "MUXED", t + 0.002, {"PAGE": 0, "BRK": 1, "PRESS": 20.0} if k % 2 else {"PAGE": 1, "VREF": 36.0}))
        if k % 10 == 0:
            out.append(frame(db, "GEAR", t + 0.003, {"G": 1 if k < 50 else 3}))
        if other_channel:
            out.append(wheels_frame(db, t + 0.004, (0.0, 0.0, 0.0, 0.0), 0, True, channel="can1"))
    return out


def ours(frames, name):
    spec = CAR.message(name)
    c = Codec(spec.cantools_message)
    return [(f.timestamp, c.decode(f.data)) for f in frames if f.arbitration_id == spec.frame_id]


def test_four_wheels_functions_units_enum_linear_mux(car):
    fm = fmap(car)
    tr = fm.read(drive(car))
    fm.plan(tr)
    fr = fm.frames(tr, bridge=True)
    ws = ours(fr, "WHEEL_SPEEDS")
    assert len(ws) == 98  # one per trigger frame (from the third: the node needs every message, both multiplexed pages, first)
    r = 0.30
    last = ws[-1][1]
    assert last["WheelSpeed_FL"] == pytest.approx(36 / 3.6 / r, abs=0.025)  # km/h -> rad/s at the config's radius
    assert last["WheelSpeed_FR"] == pytest.approx(37 / 3.6 / r, abs=0.025)  # mean
    assert last["WheelSpeed_RL"] == pytest.approx(40 / 3.6 / r, abs=0.025)  # min
    assert last["WheelSpeed_RR"] == pytest.approx(44 / 3.6 / r, abs=0.025)  # max
    vm = ours(fr, "VEHICLE_MOTION")
    assert vm[-1][1]["AccelX"] == pytest.approx(-0.5, abs=1e-3)  # m/s^2 -> g
    assert vm[0][1]["AccelQual"] == 1 and vm[-1][1]["AccelQual"] == 0  # enum by name: gear R -> 1, D -> 0
    assert vm[-1][1]["DrumQual"] == 0
    assert vm[-1][1]["DrumSpeed"] == pytest.approx(10.0, abs=0.01)  # a multiplexed page's signal, km/h -> m/s
    bs = ours(fr, "BRAKE_STATUS")
    assert bs[-1][1]["PedalSwitch"] == 1  # the other multiplexed page
    assert bs[-1][1]["MasterCylPressure"] == pytest.approx(41.0, abs=0.25)  # linear: 20 * 2 + 1
    assert tr.ref_v and tr.ref_v[-1] == pytest.approx(10.0, abs=0.01)  # the reference speed


def test_a_message_follows_its_sources_frames_not_the_trigger(car):
    fm = fmap(car, MAP.replace("DrumSpeed: {select: [MUXED.VREF], unit: km/h}", "DrumSpeed: {value: 0}"))
    tr = fm.read(drive(car))
    fm.plan(tr)
    fr = fm.frames(tr, bridge=True)
    assert len(ours(fr, "WHEEL_SPEEDS")) == 98 and len(ours(fr, "VEHICLE_MOTION")) == 50  # ACC's 20 ms, not the 10 ms trigger


def test_cycles_from_map_dbc_or_measured(car):
    fm = fmap(car)
    tr = fm.read(drive(car))
    fm.plan(tr)
    s = fm.summary()
    assert (s["GEAR"]["cycle_ms"], s["GEAR"]["cycle_from"]) == (100.0, "map")
    assert (s["ACC"]["cycle_ms"], s["ACC"]["cycle_from"]) == (20.0, "dbc")  # GenMsgCycleTime
    assert (s["WHEELS"]["cycle_ms"], s["WHEELS"]["cycle_from"]) == (10.0, "measured")
    assert s["ACC"]["timeout_ms"] == 100.0 and s["WHEELS"]["timeout_ms"] == 50  # default 5 cycles; the map's


def test_timeout_stops_the_messages_that_need_the_source(car):
    fm = fmap(car)
    msgs = [m for m in drive(car) if not (m.arbitration_id == 200 and m.timestamp > 1000.5)]  # ACC silent after 0.5 s
    tr = fm.read(msgs)
    fm.plan(tr)
    fr = fm.frames(tr, bridge=True)
    vm_t = [t for t, _ in ours(fr, "VEHICLE_MOTION")]
    assert max(vm_t) < 1000.5 + 0.1 + 0.011 and len(ours(fr, "WHEEL_SPEEDS")) >= 98  # its timeout: 5 cycles of 20 ms
    assert tr.stale.get("VEHICLE_MOTION", 0) > 0


def test_checksum_and_counter_reject_frames(car):
    fm = fmap(car)
    tr = fm.read(drive(car, bad=(10, 11), jump_at=40))
    fm.plan(tr)
    rej = fm.sources["WHEELS"].rejected
    assert [w.split(":")[0] for _, w, _ in rej[:2]] == ["checksum toyota", "checksum toyota"]
    assert any(w.startswith("counter") for _, w, _ in rej)
    assert len(rej) == 3  # two checksums, one counter jump


def test_checksum_plug_in(car):
    register_checksum("always7", lambda fid, data: 7)
    text = MAP.replace("kind: toyota", "kind: always7")
    fm = fmap(car, text)
    fm.read(drive(car))
    assert len(fm.sources["WHEELS"].rejected) == 100  # every frame carries another checksum


def test_channel_filter(car):
    fm = fmap(car)
    tr = fm.read(drive(car, other_channel=True))
    assert tr.other_channel == 100
    fm.plan(tr)
    ws = ours(fm.frames(tr, True), "WHEEL_SPEEDS")
    assert min(d["WheelSpeed_FL"] for _, d in ws) > 30  # can1's zero speeds never got in


def test_foreign_frame_with_the_sim_time_id_does_not_switch_the_clock(car):
    """A foreign frame with this project's SIM_TIME ID is just an unmapped frame."""
    from abs_node.foreign_report import run_foreign

    sim_id = CAR.message("SIM_TIME").frame_id
    msgs = drive(car, n=300)
    msgs.insert(5, can.Message(timestamp=1000.02, arbitration_id=sim_id, data=bytes(8), is_extended_id=False, channel="can0"))
    p = car / "x.log"
    with can.Logger(str(p)) as w:
        for m in msgs:
            w.on_message_received(m)
    cfg = load_abs(None, {"dbc": "dbc/abs_vehicle.dbc"})
    run = run_foreign(p, cfg, CAR, fmap(car))
    assert run.res.clock == "wall" and run.res.steps >= 290


def test_capture_gap_bridged_or_live(car):
    msgs = []
    # a capture gap: 40 to 70 lose every frame of every ID; a silent sensor: WHEELS alone 120-150
    for m in drive(car, n=200, silent=(120, 150)):
        k = round((m.timestamp - 1000.0) / 0.01 - 0.45)
        if not 40 <= k < 70:
            msgs.append(m)
    fm = fmap(car)
    tr = fm.read(msgs)
    fm.plan(tr)
    kinds = sorted({(g.message, g.kind) for g in tr.gaps if g.message == "WHEELS"})
    assert kinds == [("WHEELS", "capture"), ("WHEELS", "silent")]
    assert len(tr.capture) >= 1 and tr.capture[0][0] == pytest.approx(1000.39, abs=0.01)
    bridged = ours(fm.frames(tr, bridge=True), "WHEEL_SPEEDS")
    live = ours(fm.frames(tr, bridge=False), "WHEEL_SPEEDS")
    assert tr.bridged_cycles >= 25
    t_b = [t for t, _ in bridged]
    assert any(1000.45 < t < 1000.65 for t in t_b)  # the capture gap bridged at the cycle ...
    assert not any(1001.21 < t < 1001.49 for t in t_b)  # ... the silent sensor never
    assert not any(1000.45 < t < 1000.65 for t, _ in live)


def test_bad_maps_are_one_line(car):
    with pytest.raises(ConfigError, match=r"crc: removed"):
        fmap(car, "crc: true\n" + MAP)
    with pytest.raises(ConfigError, match=r"nosuch: unknown key"):
        fmap(car, "nosuch: 1\n" + MAP)
    with pytest.raises(ConfigError, match=r"no 'XX' in WHEELS"):
        fmap(car, MAP.replace("WHEELS.FL, unit", "WHEELS.XX, unit"))
    with pytest.raises(ConfigError, match=r"unit: 'furlong' unknown"):
        fmap(car, MAP.replace("unit: m/s^2", "unit: furlong"))
    with pytest.raises(ConfigError, match=r"enum: 'Q' is no value of G"):
        fmap(car, MAP.replace("enum: [R]", "enum: [Q]"))
    with pytest.raises(ConfigError, match=r"checksum: expected"):
        fmap(car, MAP.replace("kind: toyota", "kind: md5"))
    with pytest.raises(ConfigError, match=r"WheelQual_RR not mapped"):
        fmap(car, MAP.replace("      WheelQual_RR: {value: 0}\n", ""))


def test_units():
    assert converter("rpm", "rad/s", 0.3, "x")(60.0) == pytest.approx(math.tau)
    assert converter("km/h", "rad/s", 0.3, "x")(108.0) == pytest.approx(100.0)
    assert converter("m/s", "rad/s", 0.5, "x")(10.0) == pytest.approx(20.0)
    assert converter("g", "g", 0.3, "x")(0.5) == 0.5
    assert converter("m/s^2", "g", 0.3, "x")(9.80665) == pytest.approx(1.0)
    assert converter("kPa", "bar", 0.3, "x")(100.0) == pytest.approx(1.0)
    with pytest.raises(ConfigError):
        converter("g", "rad/s", 0.3, "x")


def test_vehicle_profile_and_unchanged_test_cell_defaults(tmp_path):
    assert load_abs(None) == load_abs(None, {"profile": "testcell"})
    assert AbsConfig().profile == "testcell" and AbsConfig().supervisor.accel_stuck_on == "cycles"
    p = tmp_path / "v.yaml"
    p.write_text("profile: vehicle\nsupervisor: {max_wheel_spread: 0.5}\n")
    v = load_abs(p)
    assert v.profile == "vehicle" and v.dbc == "dbc/abs_vehicle.dbc" and v.period_ms == 10.0
    assert v.supervisor.accel_stuck_on == "frames" and v.activation.antispin is False
    assert v.supervisor.max_wheel_spread == 0.5  # a key set next to the profile wins
    assert v.estimator.pressure_source == "master" and v.wire.timeout_cycles == 10.0


def test_two_channels_from_an_axle_mean_or_a_chosen_wheel(car):
    """The test cell's two-channel controller on a car's bus: the front axle's mean, one rear wheel."""
    tc = load_contract()
    text = MAP.split("messages:")[0] + """messages:
  WHEEL_SPEEDS:
    trigger: WHEELS
    signals:
      WheelSpeed_F: {mean: [WHEELS.FL, WHEELS.FR], unit: km/h}
      WheelSpeed_R: {source: WHEELS.RR, unit: km/h}
      WheelQual_F: {value: 0}
      WheelQual_R: {value: 0}
  VEHICLE_MOTION:
    signals: {AccelX: {source: ACC.AX, unit: m/s^2}, AccelQual: {value: 0}, DrumQual: {value: 0}, DrumSpeed: {value: 0}}
  BRAKE_STATUS:
    signals: {PedalSwitch: {value: 0}, MasterCylPressure: {value: 0}, CaliperPressure_F: {value: 0}, CaliperPressure_R: {value: 0}}
"""
    (car / "map.yaml").write_text(text)
    fm = ForeignMap(car / "map.yaml", tc, load_abs(None))
    tr = fm.read(drive(car))
    fm.plan(tr)
    spec = tc.message("WHEEL_SPEEDS")
    c = Codec(spec.cantools_message)
    d = [c.decode(f.data) for f in fm.frames(tr, True) if f.arbitration_id == spec.frame_id][-1]
    assert d["WheelSpeed_F"] == pytest.approx(37 / 3.6 / 0.3, abs=0.03) and d["WheelSpeed_R"] == pytest.approx(44 / 3.6 / 0.3, abs=0.03)
    (car / "map.yaml").write_text(MAP)  # a four-wheel map on the two-channel controller: one line that says so
    with pytest.raises(ConfigError, match=r"has 2 channels"):
        ForeignMap(car / "map.yaml", tc, load_abs(None))
