"""Fail-safe supervisor: message validity, plausibility, latched FAULT.

States (the DBC's ABS_STATUS.State): INIT until every needed input has been
valid once; READY while inputs are valid and no wheel is controlled; ACTIVE
while a wheel is under slip control; DEGRADED while a message is missing (its
timeout code shown), for at most ``timeout_latch_ms``; FAULT, latched, with a
fault code. In INIT, DEGRADED and FAULT the valves are commanded PASSIVE
(de-energised: plain base braking).

Checks, every control cycle:
- per message (wire contract): timeout, CRC, alive counter, DLC. The code
  names the cause: the last rejection reason while a message is invalid
  (E2E_CRC, E2E_COUNTER, WRONG_DLC), else the timeout code of the message.
  A timeout makes the valves passive at once, in state DEGRADED with its code
  (a lossy bus loses three frames in a row now and then: the node takes up
  control again when the frames are back); one that lasts ``timeout_latch_ms``
  latches FAULT. CRC, counter and DLC errors latch at once;
- sensor self-diagnosis bits (WheelQual, AccelQual);
- plausibility: a wheel-speed step beyond physical acceleration; a wheel far
  from the other while neither is braked; a wheel that stays near zero while
  the vehicle moves and its brake is released; the accelerometer out of range;
- stuck sensors (``Frozen``): a reading repeated bit for bit while other
  sources say it must have changed: for a wheel, the vehicle's speed (the
  accelerometer) or that wheel's brake pressure; for the accelerometer, any
  wheel's brake pressure. A toothed-wheel sensor holds its reading between
  edges (``controller.hold_stale``), so a wheel's repeat counts only beyond
  two edge intervals. At a steady speed nothing says a reading must change: a
  run of repeats is stuck only where the sensor's own noise makes it
  improbable (the repeat rate each sensor shows at steady speeds, learned as
  the node runs); a noise-free sensor at a steady speed is healthy;
- loop overrun: several consecutive late cycles (reported by the loop).

Every check acts on the cycle it sees the problem in, and message timeouts
act after ``timeout_cycles`` cycle times, so each fault that makes an input
invalid or implausible reaches the passive command within three control
periods; a stuck sensor within the time its evidence takes (a few periods
while the vehicle decelerates or the brakes move).

Recovery: with ``recovery: latched`` (default) FAULT holds until the node is
restarted, or until the vehicle is at standstill with the pedal released and
every input has been good for ``recovery_s``: then the node returns to READY.
With ``recovery: auto`` the standstill condition is dropped (inputs good and
the pedal released for ``recovery_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from abs_common.wire import Parser, Reject

from .config import AbsConfig
from .inputs import Measurements

G = 9.80665


@dataclass
class SupervisorState:
    state: str = "INIT"
    fault: str = "NONE"
    fault_wheel: int = 0  # bit i for channel i: the test cell's 0 none, 1 front, 2 rear, 3 both
    fault_time_ns: int | None = None
    good_since_ns: int | None = None
    late_streak: int = 0
    wheel_last: list[float] = field(default_factory=lambda: [0.0, 0.0])
    wheel_seen: bool = False
    mismatch_cycles: int = 0
    low_wheel_s: list[float] = field(default_factory=lambda: [0.0, 0.0])
    wheel_frozen: list["Frozen"] = field(default_factory=lambda: [Frozen(), Frozen()])
    accel_frozen: "Frozen" = field(default_factory=lambda: Frozen())
    degraded_since_ns: int | None = None  # a message timeout made the valves passive (DEGRADED) at this time
    faults_seen: dict[str, int] = field(default_factory=dict)
    degraded_seen: dict[str, int] = field(default_factory=dict)  # DEGRADED episodes per code
    motion_updates: int = -1  # (accel_stuck_on: frames) VEHICLE_MOTION frames taken, ...
    motion_last_ns: int | None = None  # ... and the last one's arrival

    @classmethod
    def of(cls, n: int) -> "SupervisorState":
        """A start state for ``n`` channels."""
        return cls(wheel_last=[0.0] * n, low_wheel_s=[0.0] * n, wheel_frozen=[Frozen() for _ in range(n)])


@dataclass
class Frozen:
    """One sensor's reading repeated bit for bit: how often and how long, the evidence
    gathered since it froze, and the sensor's repeat rate at steady speeds (learned)."""

    last: float | None = None
    n: int = 0  # repeats in a row (0: the last reading was new)
    t_s: float = 0.0  # time the reading has been frozen
    dv_mps: float = 0.0  # the vehicle's speed change since (accelerometer, bias removed)
    p0: tuple[float, float] = (0.0, 0.0)  # the brake pressures as it froze
    dw_brake: float = 0.0  # the wheel speed change the brake torque's change since implies, rad/s
    steady: bool = True  # every sample of the run was at a steady speed
    step: float = 0.0  # the typical change between differing readings (running mean), in the reading's unit
    pairs: float = 0.0  # steady-speed samples seen (forgetting), ...
    repeats: float = 0.0  # ... of which were repeats

    def limit(self, alpha: float, min_repeats: int) -> int | None:
        """Repeats in a row the sensor's noise makes rarer than ``alpha`` per cycle; None
        while too little is known or the sensor repeats often (noise-free, quantised)."""
        if self.pairs < LEARN_SAMPLES:
            return None
        p = (self.repeats + 1.0) / (self.pairs + 2.0)
        if p > MAX_REPEAT_RATE:
            return None
        return max(min_repeats, math.ceil(math.log(alpha) / math.log(p)))


LEARN_SAMPLES = 100  # steady-speed samples before the repetition rule is armed (0.5 s at 5 ms)
MAX_REPEAT_RATE = 0.2  # a sensor repeating more often than this is not noisy enough for the rule
STUCK_SLIP_BAND = 0.08  # a braked wheel's slip may swing this much while its reading holds (seen: 0.04 at 2.4 m/s), ...
STUCK_SLIP_FLOOR_MPS = 0.1  # ... and at least this much of speed (a slow wheel's slip swings wide)
MIN_DW_BRAKE = 0.1  # rad/s: a brake torque change below this speed effect is no evidence
FORGET = 1.0 / 4000.0  # the repeat statistics' forgetting per sample (20 s at 5 ms)


TIMEOUT_CODE = {
    "WHEEL_SPEEDS": "WHEEL_SPEED_TIMEOUT",
    "VEHICLE_MOTION": "MOTION_TIMEOUT",
    "BRAKE_STATUS": "BRAKE_STATUS_TIMEOUT",
}
TIMEOUT_CODES = frozenset(TIMEOUT_CODE.values())
PASSIVE_STATES = ("INIT", "DEGRADED", "FAULT")  # the valves are not controlled
REJECT_CODE = {Reject.CRC: "E2E_CRC", Reject.COUNTER: "E2E_COUNTER", Reject.DLC: "WRONG_DLC"}
# every code this node can latch (the DBC's ABS_STATUS.FaultCode value table must hold them)
FAULT_CODES = (
    *TIMEOUT_CODE.values(), *REJECT_CODE.values(), "LOOP_OVERRUN", "WHEEL_SPEED_QUALITY", "ACCEL_QUALITY",
    "WHEEL_SPEED_IMPLAUSIBLE", "WHEEL_SPEED_STUCK", "WHEEL_MISMATCH", "ACCEL_OUT_OF_RANGE", "ACCEL_STUCK",
    "BUS_OFF", "FOREIGN_SENDER", "TX_FAILURE", "DRUM_QUALITY",
)


@dataclass(slots=True)
class Link:
    """What the node knows of its own link this cycle (the node keeps one and updates it)."""

    bus_off: bool = False  # the CAN controller reported bus-off
    foreign_frames: int = 0  # frames with this node's own IDs that it did not send
    tx_fail_streak: int = 0  # consecutive cycles whose command could not be sent


TX_FAILURE_CYCLES = 3  # consecutive cycles without a command sent that are a TX_FAILURE


class Supervisor:
    def __init__(self, cfg: AbsConfig, required: tuple[str, ...], channels: tuple | None = None) -> None:
        """``required``: the sensor messages (``Contract.sensor_messages()``); ``channels``:
        the contract's wheels (default: the test cell's front and rear)."""
        from abs_common.channels import channels_of

        ch = channels or channels_of(["WheelSpeed_F", "WheelSpeed_R"])
        self.n = len(ch)
        self.all_wheels = (1 << self.n) - 1
        self.qual_sigs = tuple(c.sig("WheelQual") for c in ch)
        self.speed_sigs = tuple(c.sig("WheelSpeed") for c in ch)
        self.cfg = cfg
        s = cfg.supervisor
        self.max_acc = s.max_wheel_accel_mps2
        self.period_s = cfg.dt
        self.spread = s.max_wheel_spread
        self.acc_range = s.accel_range_g
        self.overrun = s.overrun_cycles
        self.recovery = s.recovery
        self.recovery_ns = int(s.recovery_s * 1e9)
        self.required = required
        self.radii = tuple(cfg.axle(c.axle).radius_m for c in ch)
        self.kb = tuple(cfg.axle(c.axle).brake_gain_nm_per_bar for c in ch)
        self.b3 = cfg.controller.b3_hat  # 1/Jw
        self.edges_per_rev = cfg.controller.wheel_edges_per_rev
        self.hold_stale = cfg.controller.hold_stale
        self.min_repeats = s.stuck_min_repeats
        self.stuck_dv = s.stuck_speed_change_mps
        self.stuck_dp = s.stuck_pressure_change_bar
        self.alpha = s.stuck_false_alarm
        self.latch_ns = int(round(s.timeout_latch_ms * 1e6))
        self.min_speed = cfg.activation.min_speed_mps
        self.foreign_sender = s.foreign_sender
        self.commissioning = cfg.controller.law == "commission"
        self.drum_source = cfg.estimator.source == "drum"
        self.accel_on_frames = s.accel_stuck_on == "frames"

    def trip(self, st: SupervisorState, code: str, now_ns: int, wheel: int = 0) -> None:
        if st.state != "FAULT":
            st.state = "FAULT"
            st.fault = code
            st.fault_wheel = wheel
            st.fault_time_ns = now_ns
        st.good_since_ns = None  # a fault seen again restarts the recovery time
        st.faults_seen[code] = st.faults_seen.get(code, 0) + 1

    def message_fault(self, parser: Parser, now_ns: int) -> str | None:
        for name in self.required:
            if not parser.valid(name, now_ns):
                rs = parser.state(name)
                if rs.last_ok_ns is None and rs.last_rx_ns is None:
                    continue  # never seen: the INIT state covers it
                if rs.last_reject is not None and (rs.last_rx_ns or 0) >= (rs.last_ok_ns or 0):
                    return REJECT_CODE[rs.last_reject]
                return TIMEOUT_CODE.get(name, "WHEEL_SPEED_TIMEOUT")
        return None

    def all_seen(self, parser: Parser) -> bool:
        return all(parser.state(n).last_ok_ns is not None for n in self.required)

    def check(
        self,
        st: SupervisorState,
        parser: Parser,
        now_ns: int,
        m: Measurements,
        v_est: float,
        braking: tuple[bool, ...],
        released: tuple[bool, ...],
        late: bool | None,
        link: Link | None = None,
        accel_bias_mps2: float = 0.0,
    ) -> None:
        """Run the checks of one cycle; trips FAULT, enters or leaves DEGRADED, or recovers
        per the rules. ``m``: the cycle's measurements (its ``dt`` the time they cover);
        ``late``: whether the last measured cycle was late (None: none measured since the last
        check); ``accel_bias_mps2``: the estimator's learned accelerometer bias."""
        if link is None:
            pass
        elif link.bus_off:
            self.trip(st, "BUS_OFF", now_ns)
        elif link.foreign_frames and self.foreign_sender == "fault":
            self.trip(st, "FOREIGN_SENDER", now_ns)
        elif link.tx_fail_streak >= TX_FAILURE_CYCLES:
            self.trip(st, "TX_FAILURE", now_ns)
        if late:  # None: no cycle measured since the last check (a watchdog step)
            st.late_streak += 1
            if st.late_streak >= self.overrun:
                self.trip(st, "LOOP_OVERRUN", now_ns)
        elif late is not None:
            st.late_streak = 0
        if st.state == "INIT":
            if not self.all_seen(parser):
                return
            st.state = "READY"
        code = self.message_fault(parser, now_ns)
        if code is not None:
            wheel = self.all_wheels if code.startswith("WHEEL") or code.startswith("E2E") else 0
            if code in TIMEOUT_CODES and st.state != "FAULT" and self.latch_ns > 0:
                self._degrade(st, code, now_ns, wheel)
            else:
                self.trip(st, code, now_ns, wheel)
        elif st.state == "DEGRADED":  # the frames are back: control may resume
            st.state, st.fault, st.fault_wheel, st.degraded_since_ns = "READY", "NONE", 0, None
        ws = parser.values("WHEEL_SPEEDS")
        vm = parser.values("VEHICLE_MOTION")
        # (a commissioning run lifts, stops and spins up the wheels on purpose: only the
        # wire and link checks apply there)
        accel_dt = None  # (accel_stuck_on: cycles) the accelerometer is judged every fresh cycle
        if self.accel_on_frames:  # only on a new VEHICLE_MOTION frame, over the time since the last
            ms = parser.state("VEHICLE_MOTION")
            accel_dt = 0.0
            if ms.updates != st.motion_updates:
                if st.motion_last_ns is not None and ms.last_ok_ns is not None and ms.last_ok_ns > st.motion_last_ns:
                    accel_dt = (ms.last_ok_ns - st.motion_last_ns) / 1e9
                st.motion_updates, st.motion_last_ns = ms.updates, ms.last_ok_ns
        if code is None and ws and vm and m.complete and not self.commissioning:
            self._plausibility(st, ws, vm, now_ns, m, v_est, braking, released, accel_bias_mps2, accel_dt)
        if st.state == "FAULT":
            self._recover(st, parser, now_ns, v_est, code is None)

    def _degrade(self, st: SupervisorState, code: str, now_ns: int, wheel: int) -> None:
        """A message timed out: valves passive now (DEGRADED); FAULT once it lasts."""
        if st.degraded_since_ns is None:
            st.degraded_since_ns = now_ns
            st.degraded_seen[code] = st.degraded_seen.get(code, 0) + 1
        if now_ns - st.degraded_since_ns >= self.latch_ns:
            st.degraded_since_ns = None
            self.trip(st, code, now_ns, wheel)
        else:
            st.state, st.fault, st.fault_wheel = "DEGRADED", code, wheel

    def _plausibility(self, st, ws, vm, now_ns, m, v_est, braking, released, bias, accel_dt=None) -> None:  # noqa: ANN001
        bad = [i for i, q in enumerate(self.qual_sigs) if ws.get(q)]
        if bad:
            self.trip(st, "WHEEL_SPEED_QUALITY", now_ns, sum(1 << i for i in bad))
        if vm.get("AccelQual"):
            self.trip(st, "ACCEL_QUALITY", now_ns)
        if self.drum_source and vm.get("DrumQual"):  # the speed reference itself says it is bad
            self.trip(st, "DRUM_QUALITY", now_ns)
        omega = m.omega
        rim = m.rim
        dt = m.dt
        a_g = vm["AccelX"]
        if m.fresh:
            n = self.n
            if st.wheel_seen:
                # two readings of a periodic sender are at least its period apart in its own
                # time, however close they arrive: a sender catching up (the emulated guest's
                # plant, seconds late), a gateway or a serial adapter delivers frames back to
                # back, and a locking wheel's fall per period at their arrival spacing (down to
                # a quarter period) is over the limit
                dt_read = max(dt, self.period_s)
                for i in range(n):
                    if abs(rim[i] - st.wheel_last[i]) / dt_read > self.max_acc:
                        self.trip(st, "WHEEL_SPEED_IMPLAUSIBLE", now_ns, 1 << i)
            st.wheel_last = list(rim)
            st.wheel_seen = True
            moving = v_est > self.min_speed
            steady = moving and not any(braking) and abs(a_g) < 0.1
            a_true = m.accel_mps2 - bias
            for i in range(n):
                # a wheel at slip lam follows the vehicle's speed change times (1 + lam) = rim / v
                follow = min(1.0, rim[i] / v_est) if v_est > 0.0 else 0.0
                # a braked wheel's slip varies: the speed change must pass STUCK_SLIP_BAND of the speed
                band = max(STUCK_SLIP_BAND * v_est, STUCK_SLIP_FLOOR_MPS) if braking[i] else 0.0
                if self._frozen(st.wheel_frozen[i], omega[i], omega[i] > 0.0 and moving, steady, dt, a_true * follow,
                                m.pressure_bar, (i,), self._hold_s(omega[i]), speed_scale=self.radii[i], speed_band=band):
                    self.trip(st, "WHEEL_SPEED_STUCK", now_ns, 1 << i)
            # (the accelerometer's noise is the same braking or not: its repeat rule applies
            # throughout; a wheel sensor's noise depends on the speed: its rule only at a steady one)
            # (the brake pressure is no evidence for the accelerometer: on the flat top of a
            # tyre's curve a change of brake torque goes into the wheel, not the tyre force)
            if (accel_dt is None or accel_dt > 0.0) and self._frozen(
                    st.accel_frozen, a_g, moving and max(omega) > 0.0, steady, dt if accel_dt is None else accel_dt, a_true,
                    m.pressure_bar, (), 0.0, speed_scale=0.0, noise_always=True):
                self.trip(st, "ACCEL_STUCK", now_ns)
        if not any(braking):
            hi = max(rim)
            lo = min(rim)
            if hi > 3.0 and (hi - lo) > self.spread * hi:
                st.mismatch_cycles += 1
                if st.mismatch_cycles >= 3:
                    self.trip(st, "WHEEL_MISMATCH", now_ns, 1 << rim.index(lo))
            else:
                st.mismatch_cycles = 0
        for i in range(self.n):
            if released[i] and v_est > 3.0 and rim[i] < 0.05 * v_est:
                st.low_wheel_s[i] += dt
                if st.low_wheel_s[i] > 0.3:
                    self.trip(st, "WHEEL_SPEED_IMPLAUSIBLE", now_ns, 1 << i)
            else:
                st.low_wheel_s[i] = 0.0
        if abs(a_g) > self.acc_range:
            self.trip(st, "ACCEL_OUT_OF_RANGE", now_ns)

    def _hold_s(self, omega: float) -> float:
        """How long a toothed-wheel sensor may hold a reading of ``omega`` (rad/s): three edge
        intervals (a reading needs an edge, and edges of a slowing wheel come later); 0 for a
        sensor that does not hold its reading."""
        if not self.hold_stale or self.edges_per_rev <= 0 or omega <= 0.0:
            return 0.0
        return 3.0 * math.tau / (self.edges_per_rev * omega)

    def _frozen(
        self,
        f: Frozen,
        value: float,
        may_change: bool,
        steady: bool,
        dt: float,
        a_true: float,
        pressure: tuple[float, ...],
        wheels: tuple[int, ...],
        hold_s: float,
        *,
        speed_scale: float,
        speed_band: float = 0.0,
        noise_always: bool = False,
    ) -> bool:
        """One fresh reading of a sensor; True when its repeated reading is stuck.

        ``may_change``: the reading is one that must follow the vehicle (a turning wheel of
        a moving vehicle); ``wheels``: whose brake pressure must move the reading;
        ``a_true``: the rate (m/s^2) at which the vehicle's motion must move it;
        ``speed_scale``: m/s per unit of the reading (a wheel: its radius; 0: the vehicle's
        speed change is no evidence, the accelerometer); ``noise_always``: the repetition
        rule applies braking too (a sensor whose noise does not depend on the motion);
        ``speed_band``: the least speed change (m/s) that is evidence (a braked wheel's slip
        varies under control)."""
        if f.last is not None and value == f.last:
            if f.n == 0:
                f.t_s, f.dv_mps, f.p0, f.steady, f.dw_brake = 0.0, 0.0, pressure, True, 0.0
            f.n += 1
            f.t_s += dt
            f.dv_mps += a_true * dt
            # the torque change acts on the wheel's deceleration: its speed moves by the integral
            f.dw_brake += sum(self.kb[i] * (pressure[i] - f.p0[i]) for i in wheels) * self.b3 * dt
            f.steady = f.steady and steady
            if f.n < self.min_repeats or f.t_s <= hold_s or not may_change:
                return False
            need = max(self.stuck_dv, 4.0 * f.step * speed_scale, speed_band)  # well beyond the sensor's own recent steps
            if speed_scale > 0.0 and abs(f.dv_mps) > need and abs(f.dv_mps) > 0.05 * G * f.t_s:
                return True  # the vehicle's speed changed: a wheel rolling with it must have
            if any(abs(pressure[i] - f.p0[i]) > self.stuck_dp for i in wheels) and abs(f.dw_brake) > 4.0 * f.step + MIN_DW_BRAKE:
                return True  # the brake torque changed, and so, beyond the sensor's resolution, must the wheel's speed
            lim = f.limit(self.alpha, self.min_repeats) if (f.steady or noise_always) else None
            return lim is not None and f.n >= lim
        if f.last is not None and f.steady and steady:  # a run ended at a steady speed: learn from it
            k = f.n + 1  # the samples of the run, each one against the one before it
            keep = max(0.0, 1.0 - FORGET * k)
            f.pairs = f.pairs * keep + k
            f.repeats = f.repeats * keep + f.n
        if f.last is not None:  # the sensor's recent step between differing readings (a toothed
            # sensor's resolution coarsens as the wheel slows: the mean follows within a few steps)
            f.step += 0.2 * (min(abs(value - f.last), 10.0 * f.step + 1.0) - f.step)
        f.n = 0
        f.steady = True
        f.last = value
        return False

    def _recover(self, st: SupervisorState, parser: Parser, now_ns: int, v_est: float, inputs_ok: bool) -> None:
        bs = parser.values("BRAKE_STATUS")
        ws = parser.values("WHEEL_SPEEDS")
        pedal_off = bool(bs) and not bs.get("PedalSwitch")
        standstill = bool(ws) and all(ws[s] < 0.5 for s in self.speed_sigs)
        cond = inputs_ok and pedal_off and (standstill or self.recovery == "auto")
        if not cond:
            st.good_since_ns = None
            return
        if st.good_since_ns is None:
            st.good_since_ns = now_ns
        elif now_ns - st.good_since_ns >= self.recovery_ns:
            st.state = "READY"
            st.fault = "NONE"
            st.fault_wheel = 0
            st.good_since_ns = None
