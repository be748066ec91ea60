"""Analytic checks of the emulator's physics core and sensors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from abs_common import config as cfgmod
from plant_node import core
from plant_node.config import PlantConfig, Scenario
from plant_node.batch import simulate
from plant_node.cell import PASSIVE, TestCell, ValveCommand
from plant_node.oracle import ideal_stop
from plant_node.sensors import Sensors
from plant_node.tyre import PRESETS, dmu_of, mu_of


def cell(plant=None, scen=None) -> TestCell:
    p = cfgmod.build(PlantConfig, plant or {}, "test")
    s = cfgmod.build(Scenario, scen or {}, "test")
    return TestCell(p, s)


def test_free_rolling_keeps_slip_zero_and_speed_constant():
    c = cell(
        {"drum": {"spin_up_s": 0.0}, "front": {"viscous_nms": 0.0}, "rear": {"viscous_nms": 0.0}},
        {"pedal": {"apply_at_s": 100.0}, "duration_s": 2.0, "end": "duration"},
    )
    v0 = c.S[core.V]
    while not c.finished():
        c.set_command(PASSIVE)
        c.step()
        assert abs(c.true_slip(0)) < 1e-9 and abs(c.true_slip(1)) < 1e-9
    assert c.S[core.V] == pytest.approx(v0, abs=1e-9)


def test_locked_wheel_stop_matches_v2_over_2_mu_g():
    p = cfgmod.build(PlantConfig, {"drum": {"spin_up_s": 0.0}}, "t")
    s = cfgmod.build(Scenario, {"pedal": {"apply_at_s": 0.0, "ramp_s": 0.0}, "duration_s": 20}, "t")
    c = TestCell(p, s)
    c.S[core.W] = c.S[core.W + 1] = 0.0  # wheels locked from the start
    c.S[core.P] = c.S[core.P + 1] = p.hydraulics.master_max_bar
    v0 = float(c.S[core.V])
    while not c.finished():
        c.set_command(PASSIVE)
        c.step()
        assert c.S[core.W] == 0.0 and c.S[core.W + 1] == 0.0  # stiction: no chatter, never negative
    mu_lock = PRESETS["dry_drum"].mu(1.0)
    g_eq = (p.front.normal_load_n + p.rear.normal_load_n) / p.drum.equivalent_mass_kg
    expected = v0**2 / (2 * mu_lock * g_eq)
    err = abs(c.S[core.X] - expected) / expected
    assert err < 0.01, err
    assert c.S[core.V] == 0.0 and c.stopped_at is not None


def test_energy_balance_closes():
    p = cfgmod.build(PlantConfig, {"drum": {"drag_constant_n": 20.0, "drag_quadratic_n_per_mps2": 0.5, "spin_up_s": 0.0}}, "t")
    s = cfgmod.build(Scenario, {"pedal": {"apply_at_s": 0.2}, "duration_s": 1.5, "end": "duration"}, "t")
    c = TestCell(p, s)
    e0 = core.kinetic_energy(c.S, c.Q)
    k = 0
    while not c.finished():  # alternate apply and release to exercise every path
        u = 0.6 if (k // 20) % 2 == 0 else -0.6
        c.set_command(ValveCommand((False, False), (max(u, 0),) * 2, (max(-u, 0),) * 2) if k > 60 else PASSIVE)
        c.step()
        k += 1
    e1 = core.kinetic_energy(c.S, c.Q)
    S = c.S
    lost = S[core.E_BRAKE] + S[core.E_SLIP] + S[core.E_VISC] + S[core.E_DRAG]
    balance = e0 + S[core.E_DRIVE] + S[core.E_DYNO] - lost - e1
    assert abs(balance) / e0 < 0.005, balance / e0


@pytest.mark.parametrize("wheel", [0, 1])
def test_valve_torque_rate_within_paper_range(wheel):
    """Full-duty apply and release rates for caliper pressures 10..100 bar, pedal full (120 bar)."""
    p = cfgmod.build(PlantConfig, {}, "t")
    kb = (p.front, p.rear)[wheel].brake_gain_nm_per_bar
    rates = []
    for mode in ("apply", "release"):
        for pres in np.linspace(10, 100, 10):
            c = TestCell(p, cfgmod.build(Scenario, {"pedal": {"apply_at_s": 0.0, "ramp_s": 0.0}}, "t"))
            c.S[core.P + wheel] = pres
            c.S[core.SI + wheel] = 1.0 if mode == "apply" else 0.0
            c.S[core.SO + wheel] = 1.0 if mode == "release" else 0.0
            c.C[3 * wheel + core.C_PASSIVE] = 0.0
            c.C[3 * wheel + core.C_APPLY] = 1.0 if mode == "apply" else 0.0
            c.C[3 * wheel + core.C_RELEASE] = 1.0 if mode == "release" else 0.0
            core.advance(c.S, c.Q, c.C, c.pitch, 1, c.h)
            rates.append(abs(c.S[core.P + wheel] - pres) / c.h * kb / 1000.0)  # N m/ms
    assert min(rates) >= 4.0 and max(rates) <= 24.0, (min(rates), max(rates))
    assert max(rates) / min(rates) > 3  # the rate depends on valve and pressure


def test_solenoid_step_response_has_configured_lag():
    p = cfgmod.build(PlantConfig, {"hydraulics": {"valve_bandwidth_hz": 40.0}}, "t")
    c = TestCell(p, cfgmod.build(Scenario, {"pedal": {"apply_at_s": 0.0, "ramp_s": 0.0}}, "t"))
    c.S[core.SO] = 0.0
    c.C[:] = [0, 0, 1.0, 1, 0, 0]  # front: active, release duty 100 %
    tau = 1.0 / (2 * math.pi * 40.0)
    n = int(round(tau / c.h))
    core.advance(c.S, c.Q, c.C, c.pitch, n, c.h)
    assert c.S[core.SO] == pytest.approx(1 - math.exp(-n * c.h / tau), abs=1e-6)
    assert c.S[core.SO] == pytest.approx(0.632, abs=0.01)


def test_tooth_timing_quantisation():
    """Constant wheel speed, perfect teeth: every report is exact; at low speed a report
    is refreshed only when an edge arrived (edges per period < 1), else held."""
    for omega in (60.0, 5.0):
        c = cell(
            {"drum": {"spin_up_s": 100.0}, "sensors": {"wheel_speed": {"tooth_error_rms": 0.0, "jitter_us": 0.0}}},
            {"initial_speed_mps": omega * 0.3, "pedal": {"apply_at_s": 100.0}, "duration_s": 1.0, "end": "duration"},
        )
        values, fresh = [], 0
        sens = Sensors(c)
        while not c.finished():
            c.set_command(PASSIVE)
            c.step()
            n_before = int(c.S[core.N_EDGES])
            values.append(sens.wheel_speeds()["WheelSpeed_F"])
            fresh += n_before > 0
        w_true = float(c.S[core.W])
        assert np.allclose(values[20:], w_true, rtol=1e-6)
        edges_per_period = 96 * w_true * c.period / (2 * math.pi)
        assert fresh / len(values) == pytest.approx(min(1.0, edges_per_period), abs=0.05)


def test_locked_wheel_reading_decays_to_zero():
    c = cell({"drum": {"spin_up_s": 100.0}}, {"pedal": {"apply_at_s": 100.0}, "duration_s": 1.0})
    sens = Sensors(c)
    c.step()
    sens.wheel_speeds()
    c.S[core.W] = 0.0
    c.Q[core.QW + core.QW_N_LOAD] = 0.0  # no tyre force: the wheel stays still
    readings = []
    for _ in range(30):
        c.step()
        readings.append(sens.wheel_speeds()["WheelSpeed_F"])
    assert all(b <= a for a, b in zip(readings, readings[1:]))
    assert readings[-1] == 0.0  # no edge for 0.1 s reads as standstill


def test_command_loss_fail_safe_after_three_cycles():
    c = cell({}, {"pedal": {"apply_at_s": 0.0}})
    hold = ValveCommand((False, False), (0.0, 0.0), (0.0, 0.0))
    c.set_command(hold)
    c.step()
    assert c.C[core.C_PASSIVE] == 0.0
    for k in range(3):
        assert not c.failsafe
        c.step()  # no command this cycle
    assert c.failsafe and c.C[core.C_PASSIVE] == 1.0 and c.C[3 + core.C_PASSIVE] == 1.0
    assert c.truth()["ValveFailsafe_F"] == 1
    c.set_command(hold)  # a valid command ends the fail-safe
    assert not c.failsafe and c.C[core.C_PASSIVE] == 0.0


def test_stop_ends_cleanly_without_abs():
    p = cfgmod.build(PlantConfig, {}, "t")
    s = cfgmod.build(Scenario, {"pedal": {"apply_at_s": 0.3}}, "t")
    rec = simulate(p, s)
    om = np.asarray(rec.omega)
    assert om.min() >= 0.0
    assert rec.stopped_at is not None and rec.v[-1] == 0.0
    k_lock = np.argmax(om[:, 0] == 0.0)
    assert np.all(om[k_lock:, 0] == 0.0)  # once locked it stays locked: no sign chatter


def test_tyre_models_derivatives_and_presets():
    for s in PRESETS.values():
        for x in np.linspace(0.01, 0.99, 25):
            num = (s.mu(x + 1e-6) - s.mu(x - 1e-6)) / 2e-6
            assert s.dmu(x) == pytest.approx(num, rel=1e-4, abs=1e-4)
    assert PRESETS["dry_drum"].peak[1] == pytest.approx(0.6, abs=0.01)
    assert PRESETS["dry_drum"].peak[0] == pytest.approx(0.1, abs=0.01)
    assert PRESETS["wet_drum"].peak[1] == pytest.approx(0.1, abs=0.01)
    assert PRESETS["dry_asphalt"].peak[1] == pytest.approx(1.17, abs=0.01)
    assert {"dry_asphalt", "wet_asphalt", "dry_concrete", "cobblestones", "snow", "ice"} <= PRESETS.keys()
    assert mu_of(0, 1, 2, 0, 0, 0.0) == 0.0 and dmu_of(1, 10, 1.9, 1, 0.97, 0.0) > 0


def test_ideal_stop_constant_mu_closed_form():
    p = cfgmod.build(PlantConfig, {}, "t")
    s = cfgmod.build(Scenario, {}, "t")
    a = 0.6 * (p.front.normal_load_n + p.rear.normal_load_n) / p.drum.equivalent_mass_kg
    assert ideal_stop(p, s, 0.0, 17.88) == pytest.approx(17.88**2 / (2 * a), rel=1e-3)


def test_surface_change_by_distance_applies():
    p = cfgmod.build(PlantConfig, {}, "t")
    s = cfgmod.build(Scenario, {"surface_changes": [{"at_m": 5.0, "front": "ice"}]}, "t")
    c = TestCell(p, s)
    assert c.current_surfaces[0].name == "dry_drum"
    while c.S[core.X] < 5.1:
        c.step()
    assert c.current_surfaces[0].name == "ice" and c.current_surfaces[1].name == "dry_drum"


def test_same_seed_same_run_other_seed_other_noise():
    p = cfgmod.build(PlantConfig, {}, "t")
    a = simulate(p, cfgmod.build(Scenario, {"seed": 3, "duration_s": 1.0, "end": "duration"}, "t"))
    b = simulate(p, cfgmod.build(Scenario, {"seed": 3, "duration_s": 1.0, "end": "duration"}, "t"))
    c = TestCell(p, cfgmod.build(Scenario, {"seed": 4}, "t"))
    d = TestCell(p, cfgmod.build(Scenario, {"seed": 3}, "t"))
    assert a.x == b.x and a.omega == b.omega
    assert not np.array_equal(c.pitch, d.pitch)
