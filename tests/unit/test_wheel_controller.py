"""One wheel's controller alone: activation, deactivation, the hold on repeated
readings and the law behind one interface, on typed measurements."""

from __future__ import annotations

import pytest

from abs_node.config import load_abs
from abs_node.control import BRAKE, LawInput, RuleBasedAbs, SlipLaw
from abs_node.controller import WheelController, make_law
from abs_node.inputs import Measurements

V = 15.0  # m/s


def meas(omega_f, pedal=True, pressure=60.0, fresh=True):
    r = 0.30
    return Measurements(fresh=fresh, complete=True, omega=(omega_f, V / r), rim=(omega_f * r, V), accel_mps2=-5.0,
                        pedal=pedal, pressure_bar=(pressure, pressure), master_bar=pressure)


def wheel(law="robust", **over):
    cfg = load_abs(None, {"controller": {"law": law}, **over}, "test")
    lw, _ = make_law(cfg)
    return WheelController(cfg, cfg.front, 0, lw)


def test_activation_on_slip_and_bumpless_entry():
    w = wheel()
    lam, u = w.update(meas(V / 0.3 * 0.97), V, True)  # 3 % slip: below half the 10 % target
    assert not w.active and u == 0.0 and lam == pytest.approx(-0.03)
    lam, u = w.update(meas(V / 0.3 * 0.90), V, True)  # 10 % slip: control starts
    assert w.active and w.st.mode == BRAKE
    assert w.st.tbc > 0  # the torque model started from the torque of the pressure now (bumpless)


def test_deactivation_on_pedal_release_and_low_speed():
    w = wheel()
    w.update(meas(V / 0.3 * 0.88), V, True)
    assert w.active
    w.update(meas(V / 0.3 * 0.88, pedal=False), V, True)
    assert not w.active
    w.update(meas(V / 0.3 * 0.88), V, True)
    assert w.active
    w.update(meas(1.5 / 0.3 * 0.88), 1.5, True)  # below min_speed_mps (2 m/s)
    assert not w.active


def test_a_repeated_reading_holds_the_valves_then_steps_over_the_elapsed_time():
    w = wheel()
    w.update(meas(V / 0.3 * 0.85), V, True)
    w.update(meas(V / 0.3 * 0.85), V, True)
    held = [w.update(meas(V / 0.3 * 0.85), V, False)[1] for _ in range(3)]
    assert held == [0.0, 0.0, 0.0] and w.st.held == 3
    _, u = w.update(meas(V / 0.3 * 0.85), V, False)  # MAX_HOLD reached: the law steps
    assert w.st.held == 0 and u != 0.0


def test_a_release_goes_on_between_tooth_edges_while_the_wheel_slips_beyond_its_target():
    # a collapsing wheel (a mu drop): the law releases; its next readings repeat (no edge
    # within a period at that speed) and the release must go on, not hold, or it locks
    w = wheel()
    w.update(meas(V / 0.3 * 0.88), V, True)
    _, u = w.update(meas(V / 0.3 * 0.60), V, True)
    assert u == -1.0
    tb = w.st.tbc
    held = [w.update(meas(V / 0.3 * 0.60), V, False)[1] for _ in range(2)]
    assert held == [-1.0, -1.0] and w.st.held == 2
    assert w.st.tbc < tb  # the torque model follows the release
    # a wheel back within its target on a repeated reading holds as before
    w = wheel()
    w.update(meas(V / 0.3 * 0.88), V, True)
    w.update(meas(V / 0.3 * 0.60), V, True)
    w.update(meas(V / 0.3 * 0.95), V, True)  # slip now 5 %, within the 10 % target
    assert w.update(meas(V / 0.3 * 0.95), V, False)[1] == 0.0 and w.st.held == 1


def test_no_law_and_stale_cycles_give_no_duty():
    w = wheel("none")
    assert w.update(meas(V / 0.3 * 0.5), V, True) == (pytest.approx(-0.5), 0.0) and not w.active
    w = wheel()
    w.update(meas(V / 0.3 * 0.85), V, True)
    assert w.update(meas(V / 0.3 * 0.85, fresh=False), V, False)[1] == 0.0


@pytest.mark.parametrize("law,cls", [("robust", SlipLaw), ("smc", SlipLaw), ("smc_boundary_layer", SlipLaw), ("rule_based", RuleBasedAbs)])
def test_every_law_behind_one_interface(law, cls):
    cfg = load_abs(None, {"controller": {"law": law}}, "test")
    lw, kv_dt = make_law(cfg)
    assert isinstance(lw, cls) and (kv_dt is None) == (law == "rule_based")
    w = WheelController(cfg, cfg.front, 0, lw)
    w.update(meas(V / 0.3 * 0.80), V, True)  # 20 % slip, beyond the target: release
    assert w.active
    _, u = w.update(meas(V / 0.3 * 0.75), V, True)
    assert -1.0 <= u <= 0.0
    inp = LawInput(lam=-0.25, target=-0.1, x1=V / 0.3, x2=V / 0.3 * 0.75, tb_max=1000.0, radius_m=0.3, dt=0.005, new_edge=True)
    assert -1.0 <= lw.update(w.st, inp) <= 1.0


def test_the_resolved_gain_is_the_designs():
    from abs_node.design import resolve_kv_dt

    cfg = load_abs()
    lw, kv_dt = make_law(cfg)
    assert kv_dt == resolve_kv_dt(cfg) and lw.kv == pytest.approx(kv_dt / cfg.dt)
    assert 0.05 < kv_dt < 0.5  # 'optimal' for the modelled loop (0.113 with the shipped settings)


def test_bang_bang_applies_holds_and_releases_around_its_deadband():
    from abs_node.control import BangBang, WheelControlState

    cfg = load_abs(None, {"controller": {"law": "bang_bang"}}, "test")
    band = cfg.bang_bang.deadband
    lw = BangBang(cfg)
    st = WheelControlState()

    def u(lam: float) -> float:
        return lw.update(st, LawInput(lam=lam, target=-0.1, x1=V / 0.3, x2=V / 0.3 * (1 + lam), tb_max=1000.0,
                                      radius_m=0.3, dt=0.005, new_edge=True))

    assert u(-0.1 + 1.5 * band) == 1.0  # too little slip: apply
    assert u(-0.1 + 0.5 * band) == 0.0 and u(-0.1 - 0.5 * band) == 0.0  # inside the band: hold
    assert u(-0.1 - 1.5 * band) == -1.0 and st.u == -1.0  # too much slip: release


def test_the_slip_filter_strengthens_above_the_speed_it_was_sized_at():
    """controller.slip_filter_speed_mps: a toothed wheel's speed noise grows with the speed,
    so above that speed the filter's factor falls as that speed over the vehicle's (seen: a
    1 N m/ms valve's duty at a limit in 12 % of the cycles at 26 m/s, 9.5 % so)."""
    def first_filtered_step(v_mps, **ctl):
        w = wheel(controller={"law": "robust", "slip_filter": 0.4, **ctl})
        r = 0.30
        m = lambda lam: Measurements(fresh=True, complete=True, omega=(v_mps / r * (1 + lam), v_mps / r), rim=(v_mps * (1 + lam), v_mps),  # noqa: E731
                                     accel_mps2=-5.0, pedal=True, pressure_bar=(60.0, 60.0), master_bar=60.0)
        w.update(m(-0.12), v_mps, True)  # control starts at slip -0.12
        assert w.active
        lam, _ = w.update(m(-0.02), v_mps, True)  # the reading jumps by 0.1
        return lam + 0.12  # the filtered slip's move

    assert first_filtered_step(15.0) == pytest.approx(0.04)  # 0.4 of the jump
    assert first_filtered_step(15.0, slip_filter_speed_mps=20.0) == pytest.approx(0.04)  # below it: unchanged
    assert first_filtered_step(30.0, slip_filter_speed_mps=15.0) == pytest.approx(0.02)  # twice that speed: half
