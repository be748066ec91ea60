"""Fail-safe supervisor: message validity, plausibility, latched FAULT.

States (the DBC's ABS_STATUS.State): INIT until every needed input has been
valid once; READY while inputs are valid and no wheel is controlled; ACTIVE
while a wheel is under slip control; FAULT, latched, with a fault code: the
valves are commanded PASSIVE (de-energised: plain base braking).

Checks, every control cycle:
- per message (wire contract): timeout, CRC, alive counter, DLC. The code
  names the cause: the last rejection reason while a message is invalid
  (E2E_CRC, E2E_COUNTER, WRONG_DLC), else the timeout code of the message;
- sensor self-diagnosis bits (WheelQual, AccelQual);
- plausibility: a wheel-speed step beyond physical acceleration; a wheel far
  from the other while neither is braked; a wheel that stays near zero while
  the vehicle moves and its brake is released; a wheel reading repeated where
  several tooth edges per period are expected while the vehicle decelerates
  (stuck); the accelerometer out of range, or repeating its (noisy) reading
  ``accel_stuck_cycles`` times (stuck);
- loop overrun: several consecutive late cycles (reported by the loop).

Every check acts on the cycle it sees the problem in, and message timeouts
trip after ``timeout_cycles`` cycle times, so each fault that makes an input
invalid or implausible reaches the passive command within three control
periods. Stuck-at faults are the exception by nature: a frozen value looks
like a steady one until it repeats more often than the sensor's noise allows
(accelerometer: ``accel_stuck_cycles``) or contradicts the vehicle's motion.

Recovery: with ``recovery: latched`` (default) FAULT holds until the node is
restarted, or until the vehicle is at standstill with the pedal released and
every input has been good for ``recovery_s``: then the node returns to READY.
With ``recovery: auto`` the standstill condition is dropped (inputs good and
the pedal released for ``recovery_s``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from abs_common.wire import Parser, Reject

from .config import AbsConfig

G = 9.80665


@dataclass
class SupervisorState:
    state: str = "INIT"
    fault: str = "NONE"
    fault_wheel: int = 0  # 0 none, 1 front, 2 rear, 3 both
    fault_time_ns: int | None = None
    good_since_ns: int | None = None
    late_streak: int = 0
    accel_last: float | None = None
    wheel_last: list[float] = field(default_factory=lambda: [0.0, 0.0])
    wheel_seen: bool = False
    mismatch_cycles: int = 0
    low_wheel_s: list[float] = field(default_factory=lambda: [0.0, 0.0])
    wheel_same: list[int] = field(default_factory=lambda: [0, 0])
    accel_same: int = 0
    faults_seen: dict[str, int] = field(default_factory=dict)


TIMEOUT_CODE = {
    "WHEEL_SPEEDS": "WHEEL_SPEED_TIMEOUT",
    "VEHICLE_MOTION": "MOTION_TIMEOUT",
    "BRAKE_STATUS": "BRAKE_STATUS_TIMEOUT",
}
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
    def __init__(self, cfg: AbsConfig, required: tuple[str, ...]) -> None:
        """``required``: the sensor messages (``Contract.sensor_messages()``)."""
        self.cfg = cfg
        s = cfg.supervisor
        self.max_acc = s.max_wheel_accel_mps2
        self.spread = s.max_wheel_spread
        self.acc_range = s.accel_range_g
        self.overrun = s.overrun_cycles
        self.recovery = s.recovery
        self.recovery_ns = int(s.recovery_s * 1e9)
        self.required = required
        self.radii = (cfg.front.radius_m, cfg.rear.radius_m)
        self.edges_per_rev = cfg.controller.wheel_edges_per_rev
        self.stuck_cycles = s.wheel_stuck_cycles
        self.stuck_steady_cycles = s.wheel_stuck_steady_cycles
        self.accel_stuck_cycles = s.accel_stuck_cycles
        self.foreign_sender = s.foreign_sender
        self.commissioning = cfg.controller.law == "commission"
        self.drum_source = cfg.estimator.source == "drum"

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
        fresh: bool,
        v_est: float,
        braking: tuple[bool, bool],
        released: tuple[bool, bool],
        late: bool,
        dt: float,
        link: Link | None = None,
    ) -> None:
        """Run the checks of one cycle; trips FAULT or recovers per the rules."""
        if link is None:
            pass
        elif link.bus_off:
            self.trip(st, "BUS_OFF", now_ns)
        elif link.foreign_frames and self.foreign_sender == "fault":
            self.trip(st, "FOREIGN_SENDER", now_ns)
        elif link.tx_fail_streak >= TX_FAILURE_CYCLES:
            self.trip(st, "TX_FAILURE", now_ns)
        if late:
            st.late_streak += 1
            if st.late_streak >= self.overrun:
                self.trip(st, "LOOP_OVERRUN", now_ns)
        else:
            st.late_streak = 0
        if st.state == "INIT":
            if not self.all_seen(parser):
                return
            st.state = "READY"
        code = self.message_fault(parser, now_ns)
        if code is not None:
            self.trip(st, code, now_ns, 3 if code.startswith("WHEEL") or code.startswith("E2E") else 0)
        ws = parser.values("WHEEL_SPEEDS")
        vm = parser.values("VEHICLE_MOTION")
        # (a commissioning run lifts, stops and spins up the wheels on purpose: only the
        # wire and link checks apply there)
        if code is None and ws and vm and not self.commissioning:
            self._plausibility(st, ws, vm, now_ns, fresh, v_est, braking, released, dt)
        if st.state == "FAULT":
            self._recover(st, parser, now_ns, v_est, code is None)

    def _plausibility(self, st, ws, vm, now_ns, fresh, v_est, braking, released, dt) -> None:  # noqa: ANN001
        if ws.get("WheelQual_F") or ws.get("WheelQual_R"):
            wheel = (1 if ws.get("WheelQual_F") else 0) | (2 if ws.get("WheelQual_R") else 0)
            self.trip(st, "WHEEL_SPEED_QUALITY", now_ns, wheel)
        if vm.get("AccelQual"):
            self.trip(st, "ACCEL_QUALITY", now_ns)
        if self.drum_source and vm.get("DrumQual"):  # the speed reference itself says it is bad
            self.trip(st, "DRUM_QUALITY", now_ns)
        omega = (ws["WheelSpeed_F"], ws["WheelSpeed_R"])
        rim = (omega[0] * self.radii[0], omega[1] * self.radii[1])
        if fresh:
            a_g = vm["AccelX"]
            if st.wheel_seen:
                for i in range(2):
                    step = abs(rim[i] - st.wheel_last[i]) / dt
                    if step > self.max_acc:
                        self.trip(st, "WHEEL_SPEED_IMPLAUSIBLE", now_ns, i + 1)
                    # stuck: a repeated reading where several edges per period are expected:
                    # soon while the vehicle is known to change speed (accelerometer), later
                    # at a steady speed, where only the sensor's noise changes the reading
                    # at low speed (under two edges per period) a reading normally holds until
                    # the next edge: it takes proportionally more repeats (two edge intervals
                    # per counted repeat), and a wheel at rest (reading 0) never counts
                    edges = self.edges_per_rev * omega[i] * dt / 6.283185307179586
                    if rim[i] == st.wheel_last[i] and edges >= 0.2:
                        st.wheel_same[i] += 1
                        limit = self.stuck_cycles if abs(a_g) > 0.1 else self.stuck_steady_cycles
                        if edges < 2.0:
                            limit = int(limit * 2.0 / edges) + 1
                        if st.wheel_same[i] >= limit:
                            self.trip(st, "WHEEL_SPEED_STUCK", now_ns, i + 1)
                    else:
                        st.wheel_same[i] = 0
            st.wheel_last = [rim[0], rim[1]]
            st.wheel_seen = True
        if not braking[0] and not braking[1]:
            hi = max(rim)
            if hi > 3.0 and (hi - min(rim)) > self.spread * hi:
                st.mismatch_cycles += 1
                if st.mismatch_cycles >= 3:
                    self.trip(st, "WHEEL_MISMATCH", now_ns, 1 if rim[0] < rim[1] else 2)
            else:
                st.mismatch_cycles = 0
        for i in range(2):
            if released[i] and v_est > 3.0 and rim[i] < 0.05 * v_est:
                st.low_wheel_s[i] += dt
                if st.low_wheel_s[i] > 0.3:
                    self.trip(st, "WHEEL_SPEED_IMPLAUSIBLE", now_ns, i + 1)
            else:
                st.low_wheel_s[i] = 0.0
        a = vm["AccelX"]
        if abs(a) > self.acc_range:
            self.trip(st, "ACCEL_OUT_OF_RANGE", now_ns)
        if fresh:
            # stuck: a noisy sensor does not repeat its reading many times in a row
            if st.accel_last is not None and a == st.accel_last:
                st.accel_same += 1
                if st.accel_same >= self.accel_stuck_cycles:
                    self.trip(st, "ACCEL_STUCK", now_ns)
            else:
                st.accel_same = 0
            st.accel_last = a

    def _recover(self, st: SupervisorState, parser: Parser, now_ns: int, v_est: float, inputs_ok: bool) -> None:
        bs = parser.values("BRAKE_STATUS")
        ws = parser.values("WHEEL_SPEEDS")
        pedal_off = bool(bs) and not bs.get("PedalSwitch")
        standstill = bool(ws) and ws["WheelSpeed_F"] < 0.5 and ws["WheelSpeed_R"] < 0.5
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
