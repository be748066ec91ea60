"""The four-wheel car (plant kind: vehicle): loads, proportioning, locked stops, split-mu
yaw, energy, the oracle, the config checks and the node's frames on abs_vehicle.dbc."""

from __future__ import annotations

import math

import pytest

from abs_common import config as cfgmod
from abs_common.config import ConfigError
from abs_common.dbc import load_contract
from abs_common.e2e import Profile2
from abs_common.errors import UserError
from abs_common.wire import OK, Encoder, Parser
from plant_node import vehicle_core as vc
from plant_node.config import (
    PlantConfig,
    Scenario,
    load_plant,
    load_scenario,
    plant_preset,
)
from plant_node.node import PlantNode
from plant_node.tyre import PRESETS
from plant_node.vehicle import PASSIVE4, VehicleCell, VehicleValveCommand, command
from plant_node.vehicle_oracle import ideal_stop, peak_deceleration

G = 9.80665
V0 = 15.65  # 35 mph
MU_LOCK_WET = PRESETS["wet_concrete"].mu(1.0)  # 0.3353


def sedan(over: dict | None = None) -> PlantConfig:
    return cfgmod.build(PlantConfig, cfgmod.deep_merge(plant_preset("sedan"), over or {}), "sedan")


def scen(over: dict | None = None) -> Scenario:
    base = {"initial_speed_mps": V0, "pedal": {"apply_at_s": 0.2, "ramp_s": 0.05}, "duration_s": 10.0,
            "surfaces": {"front": "wet_concrete", "rear": "wet_concrete"}}
    if over and "surfaces" in over:
        base.pop("surfaces")  # the scenario's own surfaces replace the default ones
    return cfgmod.build(Scenario, cfgmod.deep_merge(base, over or {}), "scenario")


def passive_stop(cell: VehicleCell, until: float | None = None, every=None) -> None:
    while not cell.finished() and (until is None or cell.cycle_time < until - 1e-9):
        cell.set_command(PASSIVE4)
        cell.step()
        if every:
            every(cell)


def energy_residual(c: VehicleCell, e0: float) -> float:
    S = c.S
    out = c.kinetic_energy() + S[vc.E_BRAKE] + S[vc.E_SLIP] + S[vc.E_VISC] + S[vc.E_DRAG] + S[vc.E_LAT]
    return e0 - (out - S[vc.E_DRIVE] - S[vc.E_ENGINE])


def test_surface_presets_of_the_car():
    slip, mu = PRESETS["wet_concrete"].peak
    assert slip == pytest.approx(0.10, abs=0.005) and mu == pytest.approx(0.50, abs=0.005)
    assert MU_LOCK_WET == pytest.approx(0.335, abs=0.005)
    assert PRESETS["dry_asphalt"].peak[1] == pytest.approx(1.17, abs=0.01)  # the existing Burckhardt preset


def test_static_axle_loads_and_their_shift_under_deceleration():
    car = sedan().vehicle
    assert car.axle_loads_n(0.0) == pytest.approx((0.6 * 1500 * G, 0.4 * 1500 * G))  # 8826, 5884 N
    f, r = car.axle_loads_n(-5.0)  # braking at 5 m/s^2: m a h / L = 1473.2 N to the front
    assert f == pytest.approx(8825.985 + 1473.214, abs=0.01) and r == pytest.approx(5883.99 - 1473.214, abs=0.01)
    assert f + r == pytest.approx(1500 * G)
    # in the core: locked on wet concrete (a = -mu_lock g - drag), per wheel half the axle's
    c = VehicleCell(sedan(), scen())
    passive_stop(c, until=1.0)
    a = c.accel
    assert a == pytest.approx(-MU_LOCK_WET * G, rel=0.03)
    dz = 1500 * a * 0.55 / 2.8 / 2
    for i in range(2):
        assert c.S[vc.FZ + i] == pytest.approx(8825.985 / 2 - dz, rel=1e-3)
        assert c.S[vc.FZ + 2 + i] == pytest.approx(5883.99 / 2 + dz, rel=1e-3)
    assert sum(c.axle_loads()) == pytest.approx(1500 * G, rel=1e-9)


def test_proportioning_valve():
    prop = sedan().vehicle.proportioning
    assert prop.knee_bar == 40.0 and prop.slope == 0.4
    assert prop.rear_bar(30.0) == 30.0
    assert prop.rear_bar(100.0) == pytest.approx(64.0)
    assert prop.rear_bar(200.0) == pytest.approx(104.0)
    # passive valves at the full pedal (200 bar): the calipers reach their supplies
    c = VehicleCell(sedan(), scen())
    passive_stop(c, until=0.6)
    assert c.S[vc.PMC] == pytest.approx(200.0)
    assert [round(float(c.S[vc.P + i]), 1) for i in range(4)] == [200.0, 200.0, 104.0, 104.0]
    c2 = VehicleCell(sedan({"vehicle": {"proportioning": {"knee_bar": 60.0, "slope": 0.25}}}), scen())
    passive_stop(c2, until=0.6)
    assert c2.S[vc.P + 3] == pytest.approx(60.0 + 0.25 * 140.0, abs=0.1)


def test_passive_valves_on_wet_concrete_lock_all_four_and_stop_at_mu_locked_g():
    c = VehicleCell(sedan(), scen())
    v_at, lock_t = {}, {}

    def watch(cell: VehicleCell) -> None:
        for i in range(4):
            if cell.S[vc.LOCKED + i] > 0.5:
                lock_t.setdefault(i, cell.cycle_time)
        for frac in (0.8, 0.2):
            if cell.speed <= frac * V0:
                v_at.setdefault(frac, (cell.cycle_time, cell.speed))

    passive_stop(c, every=watch)
    assert sorted(lock_t) == [0, 1, 2, 3] and max(lock_t.values()) < 0.2 + 0.3  # all locked within 0.3 s
    (t1, v1), (t2, v2) = v_at[0.8], v_at[0.2]
    decel = (v1 - v2) / (t2 - t1)
    assert decel == pytest.approx(MU_LOCK_WET * G, rel=0.02)  # 3.29 m/s^2 (drag adds < 1 %)
    assert c.stopped_at is not None and c.speed == 0.0
    locked_distance = V0**2 / (2 * MU_LOCK_WET * G)  # 37.2 m
    assert c.distance - V0 * 0.2 == pytest.approx(locked_distance, rel=0.03)
    assert abs(c.yaw_rate) < 1e-12 and abs(c.lateral_offset) < 1e-12  # symmetric: straight
    # the oracle (each wheel at its peak, 0.5): 24.97 m; braking efficiency about 0.67
    ideal = ideal_stop(sedan({"vehicle": {"drag_quadratic_n_per_mps2": 0.0}}), scen(), 0.2, V0)
    assert ideal == pytest.approx(V0**2 / (2 * 0.5 * G), rel=1e-3)
    assert 0.62 < ideal / (c.distance - V0 * 0.2) < 0.72


@pytest.mark.parametrize("high,sign", [("left", 1.0), ("right", -1.0)])
def test_split_mu_with_locked_wheels_yaws_toward_the_high_mu_side(high, sign):
    low = "right" if high == "left" else "left"
    c = VehicleCell(sedan(), scen({"surfaces": {high: "dry_asphalt", low: "wet_concrete"}}))
    passive_stop(c, until=0.7)  # 0.5 s after the pedal
    assert all(c.S[vc.LOCKED + i] > 0.5 for i in range(4))
    r = c.yaw_rate
    assert sign * r > 0.15  # rad/s, toward the high-mu side (positive: to the left)
    assert c.truth()["YawRateTrue"] == pytest.approx(math.degrees(r))
    # the moment: half the track times the left/right force difference
    fl = c.S[vc.FX + 0] + c.S[vc.FX + 2]
    fr = c.S[vc.FX + 1] + c.S[vc.FX + 3]
    assert sign * 0.75 * (fr - fl) > 2000.0  # N m: (0.76 - 0.335) * about 7350 N * 0.75
    # the same car on one surface does not yaw
    c2 = VehicleCell(sedan(), scen({"surfaces": {"left": "dry_asphalt", "right": "dry_asphalt"}}))
    passive_stop(c2, until=0.7)
    assert abs(c2.yaw_rate) < 1e-12


def test_energy_balance_closes_and_split_mu_stop_is_plausible():
    for surfaces in ({"front": "wet_concrete", "rear": "wet_concrete"}, {"left": "dry_asphalt", "right": "wet_concrete"}):
        c = VehicleCell(sedan(), scen({"surfaces": surfaces}))
        e0 = c.kinetic_energy()
        assert e0 == pytest.approx(0.5 * 1500 * V0**2 + 4 * 0.5 * 0.714 * (V0 / 0.3) ** 2)
        passive_stop(c)
        assert abs(energy_residual(c, e0)) < 1e-3 * e0, surfaces
    # split mu, locked: between the dry and the wet locked stops (0.76 g and 0.335 g)
    d = c.distance - V0 * 0.2
    assert V0**2 / (2 * 0.76 * G) < d < V0**2 / (2 * MU_LOCK_WET * G)


def test_oracle_with_load_transfer():
    car = sedan({"vehicle": {"drag_quadratic_n_per_mps2": 0.0}}).vehicle
    assert peak_deceleration(car, [0.5] * 4, 10.0) == pytest.approx(0.5 * G)
    # front 1.0, rear 0.5: m d = 1.0 (Wf/2 + k d) * 2 + 0.5 (Wr/2 - k d) * 2, k = m h / (2 L)
    k = 1500 * 0.55 / 5.6
    d = (8825.985 + 0.5 * 5883.99) / (1500 - (2.0 - 1.0) * k)
    assert peak_deceleration(car, [1.0, 1.0, 0.5, 0.5], 10.0) == pytest.approx(d)


def test_scenario_wheel_keys():
    # a wheel's own key wins over its axle's and its side's
    c = VehicleCell(sedan(), scen({"surfaces": {"front": "wet_concrete", "rear": "wet_concrete", "right": "wet_concrete",
                                                "rear_left": "dry_asphalt"}}))
    assert [s.name for s in c.current_surfaces] == ["wet_concrete", "wet_concrete", "dry_asphalt", "wet_concrete"]
    sc = scen({"surfaces": {"left": "dry_asphalt", "right": "wet_concrete"},
               "surface_changes": [{"at_s": 0.5, "front_right": "dry_asphalt"}]})
    c = VehicleCell(sedan(), sc)
    assert [s.name for s in c.current_surfaces] == ["dry_asphalt", "wet_concrete", "dry_asphalt", "wet_concrete"]
    passive_stop(c, until=0.6)
    assert [s.name for s in c.current_surfaces] == ["dry_asphalt", "dry_asphalt", "dry_asphalt", "wet_concrete"]


@pytest.mark.parametrize("raw,kind,expected", [
    ({"surfaces": {"front_middle": "ice"}}, "scenario", "surfaces: unknown wheel 'front_middle'"),
    ({"surfaces": {"front": "ice", "left": "snow"}}, "scenario", "front_left is named twice"),
    ({"surface_changes": [{"at_s": 1.0, "left": "mud"}]}, "scenario", "unknown surface 'mud'"),
    ({"kind": "vehicle", "vehicle": {"masss_kg": 1}}, "plant", "vehicle.masss_kg: unknown key"),
    ({"kind": "vehicle", "vehicle": {"front_static_share": 1.2}}, "plant", "vehicle.front_static_share: expected a value > 0.05 and < 0.95"),
    ({"kind": "vehicle", "vehicle": {"rear_left": {"surface": "mud"}}}, "plant", "vehicle.rear_left.surface: unknown surface 'mud'"),
    ({"kind": "car"}, "plant", "kind: expected one of 'testcell', 'vehicle'"),
])
def test_config_errors_are_one_line(tmp_path, raw, kind, expected):
    import yaml

    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError) as exc:
        load_scenario(p) if kind == "scenario" else load_plant(p)
    msg = str(exc.value)
    assert "\n" not in msg and expected in msg, msg


def test_plant_kind_and_scenario_must_fit():
    from plant_node.cell import TestCell

    tc = cfgmod.build(PlantConfig, {}, "t")
    with pytest.raises(ConfigError, match="the test cell has a front and a rear wheel"):
        PlantNode(tc, scen({"surfaces": {"left": "dry_drum"}}), lockstep=True)
    with pytest.raises(ConfigError, match="lift: the car's wheels stay on the road"):
        VehicleCell(sedan(), scen({"lift": [{"wheel": "front"}]}))
    assert isinstance(TestCell(tc, cfgmod.build(Scenario, {"surfaces": {"front": "wet_drum"}}, "s")), TestCell)


def test_vehicle_plant_needs_the_four_wheel_dbc_and_the_test_cell_the_two_wheel_one():
    with pytest.raises(UserError) as exc:
        PlantNode(sedan(), scen(), lockstep=True, contract=load_contract("dbc/abs_testcell.dbc"))
    assert "needs the four-wheel DBC" in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(UserError) as exc:
        PlantNode(cfgmod.build(PlantConfig, {"dbc": "dbc/abs_vehicle.dbc"}, "t"), cfgmod.build(Scenario, {}, "s"), lockstep=True)
    assert "needs the two-wheel DBC" in str(exc.value)
    assert sedan().dbc == "dbc/abs_vehicle.dbc"
    assert cfgmod.build(PlantConfig, {"kind": "vehicle"}, "t").dbc == "dbc/abs_vehicle.dbc"  # the default for a car


def test_valve_command_parser():
    sig = {"Mode_FL": 1, "Mode_FR": 1, "Mode_RL": 0, "Mode_RR": 1, "Duty_FL": 50.0, "Duty_FR": -30.0, "Duty_RL": 80.0, "Duty_RR": 0.0}
    cmd = command(sig)
    assert cmd == VehicleValveCommand((False, False, True, False), (0.5, 0.0, 0.8, 0.0), (0.0, 0.3, 0.0, 0.0))


def test_command_loss_fail_safe_after_three_cycles():
    c = VehicleCell(sedan(), scen({"pedal": {"apply_at_s": 0.0}}))
    hold = VehicleValveCommand((False,) * 4, (0.0,) * 4, (0.0,) * 4)
    c.set_command(hold)
    c.step()
    assert c.C[vc.C_PASSIVE] == 0.0
    for _ in range(3):
        assert not c.failsafe
        c.step()
    assert c.failsafe and all(c.C[3 * i + vc.C_PASSIVE] == 1.0 for i in range(4))
    assert all(c.truth()[f"ValveFailsafe_{s}"] == 1 for s in ("FL", "FR", "RL", "RR"))
    c.set_command(hold)
    assert not c.failsafe


def test_vehicle_node_frames_decode_and_a_release_drops_one_caliper():
    sc, path = load_scenario("fig8_wet_concrete_35mph")
    plant = load_plant(None, sc, str(path))
    assert plant.kind == "vehicle"
    node = PlantNode(plant, sc, lockstep=True)
    contract = node.contract
    names = [m.name for m in contract.sent_by("PLANT")]
    assert set(names) == {"WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS", "PLANT_TRUTH", "PLANT_SLIP", "PLANT_STATE", "PLANT_INFO", "SIM_TIME"}
    e2e = Profile2(plant.wire.e2e_backend)
    parser = Parser(contract, names, e2e=e2e)
    enc = Encoder(contract, ["VALVE_CMD"], e2e)
    results: dict[str, set] = {n: set() for n in names}
    order = []
    release_at = 1.3  # s, 0.3 s after the pedal
    p_before = None
    for _ in range(int(1.6 / 0.005)):
        frames = node.cycle_frames()
        order = [contract.by_id[f.arbitration_id].name for f in frames]
        for f in frames:
            results[contract.by_id[f.arbitration_id].name].add(parser.feed(f, int(node.cell.cycle_time * 1e9)))
        t = node.cell.cycle_time
        if abs(t - release_at) < 1e-9:
            p_before = [parser.values("BRAKE_STATUS")[f"CaliperPressure_{s}"] for s in ("FL", "FR", "RL", "RR")]
        releasing = t >= release_at
        sig = {"TriggerCounter": 0, "Mode_FL": 1 if releasing else 0, "Mode_FR": 0, "Mode_RL": 0, "Mode_RR": 0,
               "Duty_FL": -100.0 if releasing else 0.0, "Duty_FR": 0.0, "Duty_RL": 0.0, "Duty_RR": 0.0}
        assert node.command_received(enc.encode("VALVE_CMD", sig), int(t * 1e9))
        node.close_cycle()
    assert all(r == {OK} for r in results.values()), results  # every PLANT message, E2E checks pass
    assert order[-2:] == ["WHEEL_SPEEDS", "SIM_TIME"]  # the trigger last of the cyclic frames
    assert p_before == pytest.approx([200.0, 200.0, 104.0, 104.0], abs=0.5)
    bs = parser.values("BRAKE_STATUS")
    assert bs["CaliperPressure_FL"] < 5.0  # fully released
    assert bs["CaliperPressure_FR"] == pytest.approx(200.0, abs=0.5)
    assert bs["MasterCylPressure"] == pytest.approx(200.0, abs=0.5) and bs["PedalSwitch"] == 1
    vm = parser.values("VEHICLE_MOTION")
    assert vm["DrumQual"] == 1 and vm["DrumSpeed"] == 0.0 and vm["AccelX"] < -0.2
    ws = parser.values("WHEEL_SPEEDS")
    assert ws["WheelSpeed_FL"] > 20.0 and ws["WheelSpeed_FR"] == 0.0  # the released wheel spins back up
    slip = parser.values("PLANT_SLIP")
    assert slip["SlipTrue_FR"] == pytest.approx(-1.0) and slip["SlipTrue_FL"] > -0.2
    truth = parser.values("PLANT_TRUTH")
    assert truth["Phase"] == 2 and truth["VehSpeedTrue"] == pytest.approx(node.cell.speed, abs=0.05)
    assert truth["YawRateTrue"] < 0.0  # the left front brakes less: the car yaws right
    info = parser.values("PLANT_INFO")
    assert info["IdealValid"] == 1 and info["BrakeStartSpeed"] == pytest.approx(V0, abs=0.01)
    assert info["IdealStopDist"] == pytest.approx(ideal_stop(plant, sc, 1.0, V0), abs=0.01)
    st = parser.values("PLANT_STATE")  # a 100 ms frame, read before the last period was advanced
    assert 0.0 <= node.cell.distance - st["Distance"] <= 0.1 * V0 and node.cell.cycle_time - st["SimTime"] <= 0.1 + 1e-6
