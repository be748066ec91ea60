"""The supervisor alone: its rules on a real parser fed with encoded frames."""

from __future__ import annotations

import pytest

from abs_common.wire import Encoder, Parser
from abs_node.config import load_abs
from abs_node.inputs import Inputs
from abs_node.supervisor import FAULT_CODES, Link, Supervisor, SupervisorState

P = 5_000_000  # ns, one period
SENSORS = ("WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS")


class Rig:
    """A parser fed like the node's, a supervisor, and frames from an encoder."""

    def __init__(self, contract, **cfg_over):
        self.cfg = load_abs(None, cfg_over, "test") if cfg_over else load_abs()
        self.parser = Parser(contract, SENSORS)
        self.enc = Encoder(contract, SENSORS)
        self.sup = Supervisor(self.cfg, SENSORS)
        self.st = SupervisorState()
        self.inputs = Inputs(self.cfg)
        self.k = 0
        self.omega = 50.0

    def cycle(self, *, omega=None, accel=-0.3, pedal=1, pressure=None, noise=True, skip=(), link=Link(), at=None, **flags):
        """One period. ``omega`` None: a healthy noisy reading about self.omega; ``noise``
        False: ``accel`` exactly as given (a noise-free accelerometer); ``at``: the frames'
        arrival time in ns (default: k periods)."""
        now = self.k * P if at is None else at
        w = self.omega + 0.01 * (self.k % 5) if omega is None else omega  # a healthy sensor's readings differ
        p = 50.0 * pedal if pressure is None else pressure
        a = accel + 0.0001 * (self.k % 7) if noise else accel
        frames = {
            "WHEEL_SPEEDS": {"WheelQual_F": flags.get("wq", 0), "WheelQual_R": 0, "WheelSpeed_F": w, "WheelSpeed_R": w},
            "VEHICLE_MOTION": {"AccelQual": flags.get("aq", 0), "DrumQual": 0, "AccelX": a, "DrumSpeed": 15.0},
            "BRAKE_STATUS": {"PedalSwitch": pedal, "MasterCylPressure": p, "CaliperPressure_F": p, "CaliperPressure_R": p},
        }
        for name, sig in frames.items():
            if name not in skip:
                self.parser.feed(self.enc.encode(name, sig), now)
        m = self.inputs.read(self.parser)
        braking = (p > 2.0, p > 2.0)
        self.sup.check(self.st, self.parser, now, m, max(w, self.omega) * 0.3, braking, (False, False), False, link)
        self.k += 1
        return self.st


def test_init_until_every_input_was_seen_then_ready(contract):
    r = Rig(contract)
    assert r.cycle(skip=("BRAKE_STATUS",)).state == "INIT"
    assert r.cycle().state == "READY"


@pytest.mark.parametrize("missing,code", [("WHEEL_SPEEDS", "WHEEL_SPEED_TIMEOUT"), ("VEHICLE_MOTION", "MOTION_TIMEOUT"), ("BRAKE_STATUS", "BRAKE_STATUS_TIMEOUT")])
def test_timeout_after_three_cycle_times_degrades_then_latches(contract, missing, code):
    r = Rig(contract)
    for _ in range(5):
        r.cycle()
    for k in range(3):  # 15 ms without the message: still within 3 cycle times
        assert r.cycle(skip=(missing,)).state == "READY", k
    st = r.cycle(skip=(missing,))  # the valves go passive now, the cause shown
    assert (st.state, st.fault) == ("DEGRADED", code)
    for _ in range(19):  # up to timeout_latch_ms (100 ms) of DEGRADED
        assert r.cycle(skip=(missing,)).state == "DEGRADED"
    st = r.cycle(skip=(missing,))
    assert (st.state, st.fault) == ("FAULT", code)


def test_a_short_gap_degrades_and_control_resumes(contract):
    r = Rig(contract)
    for _ in range(5):
        r.cycle()
    for _ in range(4):
        r.cycle(skip=("WHEEL_SPEEDS",))
    assert (r.st.state, r.st.fault) == ("DEGRADED", "WHEEL_SPEED_TIMEOUT")
    states = [r.cycle().state for _ in range(3)]  # the frames are back (two in sequence to sync)
    assert states[-1] == "READY" and r.st.fault == "NONE"
    assert r.st.degraded_seen == {"WHEEL_SPEED_TIMEOUT": 1} and not r.st.faults_seen


def test_timeout_latches_at_once_with_no_latch_time(contract):
    r = Rig(contract, supervisor={"timeout_latch_ms": 0})
    for _ in range(5):
        r.cycle()
    for _ in range(4):
        st = r.cycle(skip=("BRAKE_STATUS",))
    assert (st.state, st.fault) == ("FAULT", "BRAKE_STATUS_TIMEOUT")


@pytest.mark.parametrize("link,code", [(Link(bus_off=True), "BUS_OFF"), (Link(foreign_frames=1), "FOREIGN_SENDER"), (Link(tx_fail_streak=3), "TX_FAILURE")])
def test_link_faults_are_the_supervisors(contract, link, code):
    r = Rig(contract)
    r.cycle()
    st = r.cycle(link=link)
    assert (st.state, st.fault) == ("FAULT", code)


def test_foreign_frames_only_counted_when_configured(contract):
    r = Rig(contract, supervisor={"foreign_sender": "count"})
    r.cycle()
    assert r.cycle(link=Link(foreign_frames=5)).state == "READY"


def test_quality_bits_trip_in_the_same_cycle(contract):
    r = Rig(contract)
    r.cycle()
    st = r.cycle(wq=1)
    assert (st.fault, st.fault_wheel) == ("WHEEL_SPEED_QUALITY", 1)


def test_implausible_wheel_step(contract):
    r = Rig(contract)
    r.cycle()
    r.cycle()
    st = r.cycle(omega=80.0)  # +30 rad/s in 5 ms: 1800 m/s^2 at the rim
    assert (st.fault, st.fault_wheel) == ("WHEEL_SPEED_IMPLAUSIBLE", 1)


def test_a_burst_of_a_locking_wheels_readings_is_not_implausible(contract):
    """Readings a period apart in the sender's time that arrive back to back (a sender
    catching up, a serial adapter): a wheel falling at 420 m/s^2 at the rim (the emulator's
    wheel locking on the wet drum) is plausible however close its frames come; a step of
    1800 m/s^2 over a period still trips."""
    r = Rig(contract)
    r.cycle()
    r.cycle()
    t0 = r.k * P
    for j in range(4):  # 7 rad/s (2.1 m/s at the rim) per period, 0.1 ms apart
        st = r.cycle(omega=50.0 - 7.0 * (j + 1), at=t0 + j * 100_000)
        assert st.state == "READY", (j, st.fault)
    st = r.cycle(omega=22.0 + 30.0, at=t0 + 4 * 100_000)
    assert (st.fault, st.fault_wheel) == ("WHEEL_SPEED_IMPLAUSIBLE", 1)


def test_frozen_wheel_while_the_vehicle_decelerates_is_stuck_within_50_ms(contract):
    r = Rig(contract)
    for k in range(20):  # rolling free (pedal up) while the vehicle decelerates at 0.3 g
        r.cycle(omega=50.0 - 0.05 * k, accel=-0.3, pedal=0)
    states = [r.cycle(omega=49.0, accel=-0.3, pedal=0).state for _ in range(10)]  # 10 periods: 50 ms
    assert "FAULT" in states and r.st.fault == "WHEEL_SPEED_STUCK"
    # 3 repeats and 4 of the sensor's steps (0.06 m/s) of speed change: 25-30 ms at 0.3 g
    assert states.index("FAULT") <= 6


def test_braked_wheel_holding_its_speed_briefly_is_no_stuck_sensor(contract):
    """Under ABS control a wheel may hold its speed for a moment while the vehicle slows
    (its slip drifts): that takes a speed change beyond 2 % of the speed to be evidence."""
    r = Rig(contract)
    r.omega = 9.3
    for k in range(20):
        r.cycle(omega=9.3 - 0.01 * (k % 3), accel=-0.08)
    states = [r.cycle(omega=9.3, accel=-0.08).state for _ in range(10)]  # 50 ms, 0.04 m/s at 2.8 m/s
    assert "FAULT" not in states


def test_frozen_wheel_while_its_brake_pressure_rises_is_stuck(contract):
    r = Rig(contract)
    for _ in range(5):
        r.cycle(omega=50.0, accel=0.0, noise=False, pedal=0)
    states = [r.cycle(omega=50.0, accel=0.0, noise=False, pedal=1, pressure=2.0 * k).state for k in range(10)]
    assert r.st.fault == "WHEEL_SPEED_STUCK" and states.index("FAULT") <= 4


def test_wheel_at_its_slip_turning_point_while_the_pressure_falls_is_healthy(contract):
    """Seen in the campaign (rate_3, a 3 N m/ms valve): the wheel at the bottom of a slip
    swing holds its reading for 20 ms while the release lowers the pressure by 6 bar. The
    torque change moves the wheel's deceleration, and so its speed only by the integral
    (here 0.6 rad/s, within four of the sensor's 0.3 rad/s steps): no evidence."""
    r = Rig(contract)
    r.omega = 36.0
    for k in range(20):  # the sensor's steps at this speed: 0.3 rad/s
        r.cycle(omega=36.0 + 0.3 * (k % 2), accel=-0.5, pressure=61.0)
    states = [r.cycle(omega=36.45, accel=-0.5, pressure=61.0 - 2.1 * k).state for k in range(4)]
    assert "FAULT" not in states, r.st.fault


def test_noise_free_sensors_at_a_steady_speed_are_healthy(contract):
    """A wheel sensor and an accelerometer without noise read the same at a steady speed:
    no stuck fault however long (the issue's false WHEEL_SPEED_STUCK after 50 ms)."""
    r = Rig(contract)
    for _ in range(2000):  # 10 s
        r.cycle(omega=50.0, accel=0.0, noise=False, pedal=0)
    assert (r.st.state, r.st.faults_seen) == ("READY", {})


def test_locked_wheel_reading_zero_is_no_stuck_sensor(contract):
    r = Rig(contract)
    for k in range(5):
        r.cycle(omega=30.0 - 5.0 * k, accel=-0.8)
    for _ in range(200):  # 1 s locked, the vehicle decelerating, the pressure held
        r.cycle(omega=0.0, accel=-0.8)
    assert "WHEEL_SPEED_STUCK" not in r.st.faults_seen


def test_noisy_sensor_frozen_at_a_steady_speed_is_stuck_from_its_learned_noise(contract):
    r = Rig(contract)
    for _ in range(300):  # 1.5 s steady: a reading that never repeats
        r.cycle(accel=0.0, pedal=0)
    states = [r.cycle(omega=50.0, accel=0.0, pedal=0).state for _ in range(10)]
    assert r.st.fault == "WHEEL_SPEED_STUCK" and states.index("FAULT") <= 9


def test_noise_free_accelerometer_steady_while_the_brakes_apply_is_healthy(contract):
    """On the flat top of a tyre's curve more brake torque goes into the wheel, not the
    tyre force: a steady deceleration while the pressure rises is no stuck sensor."""
    r = Rig(contract)
    for _ in range(5):
        r.cycle(accel=-0.08, noise=False, pedal=0)
    for k in range(40):
        r.cycle(accel=-0.08, noise=False, pedal=1, pressure=3.0 * k)
    assert "ACCEL_STUCK" not in r.st.faults_seen


def test_noisy_accelerometer_frozen_while_braking_is_stuck(contract):
    r = Rig(contract)
    for _ in range(300):
        r.cycle(accel=0.0, pedal=0)
    states = [r.cycle(accel=-0.5, noise=False).state for _ in range(12)]
    assert r.st.fault == "ACCEL_STUCK" and states.index("FAULT") <= 9


def test_noisy_accelerometer_frozen_at_a_steady_speed_is_stuck(contract):
    r = Rig(contract)
    for _ in range(300):
        r.cycle(accel=0.0, pedal=0)
    states = [r.cycle(accel=0.0123, noise=False, pedal=0).state for _ in range(10)]
    assert r.st.fault == "ACCEL_STUCK" and states.index("FAULT") <= 9


def test_latched_fault_recovers_only_at_standstill_with_the_pedal_released(contract):
    r = Rig(contract)
    r.cycle()
    r.cycle(wq=1)
    for _ in range(300):  # 1.5 s: rolling, pedal released: latched
        r.cycle(pedal=0)
    assert r.st.state == "FAULT"
    for _ in range(199):  # standstill, released: 1 s of good input (recovery_s) is needed
        r.cycle(omega=0.0, pedal=0, accel=0.0)
    assert r.st.state == "FAULT"
    for _ in range(3):
        r.cycle(omega=0.0, pedal=0, accel=0.0)
    assert (r.st.state, r.st.fault) == ("READY", "NONE")


def test_every_dbc_fault_code_can_be_latched(contract):
    """The DBC's value table and the supervisor's codes are the same set."""
    table = set(contract.message("ABS_STATUS").signals["FaultCode"].choices.values()) - {"NONE"}
    assert table == set(FAULT_CODES)
