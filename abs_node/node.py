"""The controller node, without I/O: frames in, frames out.

A thin adapter, as openpilot's car ports are: the wire contract's ``Parser`` checks and
stores the frames (``feed``); each cycle (``step(now_ns)``) the measurements are read
(``inputs``), the supervisor judges them (``supervisor``), the speed is estimated
(``estimator``), each wheel's controller decides its valve duty (``controller``) and the
frames are built (``abscan``) and returned, not sent. Time is always passed in, so the
same code runs in real time, in lock-step and in replay.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass, field

import can

from abs_common import errframes
from abs_common.dbc import Contract, load_contract
from abs_common.e2e import Profile2
from abs_common.secoc import CommandAuth
from abs_common.wire import BAD_DLC, OK, RESYNC, Codec, Encoder, Parser

from .abscan import STATES, TX_STATUS, AbsFrames, reads, tx_messages, writes
from .config import AbsConfig
from .controller import WheelController, make_law
from .estimator import EstimatorState, SpeedEstimator
from .inputs import Inputs, Measurements
from .supervisor import FAULT_CODES, PASSIVE_STATES, Link, Supervisor, SupervisorState

log = logging.getLogger(__name__)

OWN_ECHO_DEPTH = 64  # frames sent recently, to tell our own echo (udp_multicast) from a foreign sender
BUS_STATES = errframes.STATES
BUS_OFF = BUS_STATES.index("BUS_OFF")


def require_contract(contract: Contract) -> None:
    """A one-line error unless ``contract`` (a DBC) holds what this node reads and sends."""
    contract.require(
        "abs-node", reads(contract), writes(contract),
        {(TX_STATUS, "State"): STATES, (TX_STATUS, "FaultCode"): ("NONE", *FAULT_CODES)},
    )


@dataclass
class Timing:
    """Deadline statistics the process loop reports into ABS_TIMING."""

    cycles: int = 0
    late_cycles: int = 0
    worst_lateness_us: float = 0.0
    max_cycle_us: float = 0.0
    last_late: bool | None = None

    def record(self, compute_us: float, lateness_us: float) -> None:
        self.cycles += 1
        self.max_cycle_us = max(self.max_cycle_us, compute_us)
        self.last_late = lateness_us > 0
        if lateness_us > 0:
            self.late_cycles += 1
            self.worst_lateness_us = max(self.worst_lateness_us, lateness_us)

    def take_late(self) -> bool | None:
        """Whether the cycle recorded last was late, once: None until the next record (a
        watchdog step between triggers is no cycle of its own and must not count it again)."""
        late, self.last_late = self.last_late, None
        return late


@dataclass
class CycleView:
    """What the controller saw and did in the last cycle (for status, logs and tests)."""

    v_est: float = 0.0
    slip: list[float] = field(default_factory=lambda: [0.0, 0.0])  # per channel
    u: list[float] = field(default_factory=lambda: [0.0, 0.0])
    active: list[bool] = field(default_factory=lambda: [False, False])
    passive: bool = True

    @classmethod
    def of(cls, n: int) -> "CycleView":
        return cls(0.0, [0.0] * n, [0.0] * n, [False] * n, True)


class AbsNode:
    """Estimator, slip controllers and supervisor behind the wire contract."""

    def __init__(self, cfg: AbsConfig, contract: Contract | None = None, e2e: Profile2 | None = None) -> None:
        self.cfg = cfg
        self.contract = contract or load_contract(cfg.dbc)
        require_contract(self.contract)
        self.e2e = e2e or Profile2(cfg.wire.e2e_backend)
        sensors = self.contract.sensor_messages()
        rx = list(sensors) + (["SIM_TIME"] if cfg.clock == "sim" else [])
        cycles = {n: self.contract.message(n).effective_cycle_ms(cfg.period_ms) for n in rx}
        w = cfg.wire
        self.parser = Parser(
            self.contract,
            rx,
            timeout_cycles=w.timeout_cycles,
            cycle_ms=cycles,
            max_fail=w.max_fail,
            max_delta_counter=w.max_delta_counter,
            e2e=self.e2e,
        )
        self.channels = self.contract.channels
        self.n = len(self.channels)
        cfg.check_channels(self.channels)
        self.encoder = Encoder(self.contract, tx_messages(self.contract), self.e2e)
        signer = CommandAuth(cfg.security, self.contract).signer() if cfg.security.authenticate_commands else None
        self.out = AbsFrames(self.contract, self.encoder, signer)
        self.tx_ids = self.out.ids
        self.trigger_id = self.contract.message(cfg.trigger).frame_id
        self.sim_spec = self.contract.message("SIM_TIME")
        self._sim_codec = Codec(self.sim_spec.cantools_message)
        self.sim_time_id = self.sim_spec.frame_id
        self.diag_every = self.contract.message("ABS_DIAG").every_n_periods(cfg.period_ms)
        self.law, self.kv_dt = make_law(cfg)
        self.estimator = SpeedEstimator(cfg, self.channels)
        self.supervisor = Supervisor(cfg, sensors, self.channels)
        self.reset()

    def reset(self) -> None:
        cfg = self.cfg
        n = self.n
        self.est = EstimatorState.of(n)
        self.sup = SupervisorState.of(n)
        self.inputs = Inputs(cfg, self.channels)
        self.wheels = [WheelController(cfg, cfg.axle(c.axle), c.index, self.law) for c in self.channels]
        self.ctl = [w.st for w in self.wheels]
        self.select_low = self.estimator.rear_pair if cfg.controller.rear_select_low and n == 4 else None
        self.view = CycleView.of(n)
        self.timing = Timing()
        self.cycle = 0
        self.bus_state = 0  # index into BUS_STATES
        self.bus_errors = {name: 0 for name in BUS_STATES}
        self.restarts = 0
        self.tx_fail_streak = 0
        self.status_frames = True  # False: only VALVE_CMD (a replay that needs no report)
        self.sim_now_ns: int | None = None
        self.link = Link()
        self.foreign_frames = 0  # frames with our own IDs that we did not send
        self._sent: deque[tuple[int, bytes]] = deque()
        self._sent_count: dict[tuple[int, bytes], int] = {}
        self._dlc_warned: set[str] = set()

    # -- input -------------------------------------------------------------
    def feed(self, msg: can.Message, now_ns: int) -> bool:
        """Check and store one received frame. True when a control step is due:
        the trigger frame arrived (wall clock) or the cycle's SIM_TIME did (sim clock).

        With the sim clock ``now_ns`` is not used: every check runs on simulation
        time (a SIM_TIME frame on its own time, other frames on the last one's), so
        a slow machine cannot turn lock-step into timeouts."""
        if msg.is_error_frame:
            self._bus_error(msg)
        elif msg.arbitration_id in self.tx_ids and not msg.is_extended_id:
            self._own_id(msg)
            return False
        if self.cfg.clock == "sim":
            if msg.arbitration_id == self.sim_time_id and len(msg.data) == self.sim_spec.dlc:
                t_sim = int(self._sim_codec.decode(msg.data)["SimTimeUs"]) * 1000
                result = self.parser.feed(msg, t_sim)
                # the simulation's clock: a cycle steps also on the first SIM_TIME after a
                # counter resynchronisation (bus-off restart), which carries its own time
                if result == OK or result == RESYNC:
                    self.sim_now_ns = t_sim
                    return True
                return False
            if self.parser.feed(msg, self.sim_now_ns or 0) == BAD_DLC:
                self._wrong_dlc(msg)
            return False
        if self.parser.feed(msg, now_ns) == BAD_DLC:
            self._wrong_dlc(msg)
        return msg.arbitration_id == self.trigger_id and not msg.is_error_frame

    def _wrong_dlc(self, msg: can.Message) -> None:
        """Say once per message that its frames do not have the DBC's length: the sender
        most likely works from another DBC (the frames are rejected, the node fails safe)."""
        spec = self.contract.by_id[msg.arbitration_id]
        if spec.name not in self._dlc_warned:
            self._dlc_warned.add(spec.name)
            log.warning("%s frames are %d bytes long, the DBC (%s) says %d: does the sender use another DBC? (rejected)",
                        spec.name, len(msg.data), self.contract.path, spec.dlc)

    # -- one control cycle ---------------------------------------------------
    def step(self, now_ns: int) -> list[can.Message]:
        """Run one control cycle at ``now_ns`` and return its frames (VALVE_CMD last)."""
        m = self.inputs.read(self.parser)
        ctl, view, sup = self.ctl, self.view, self.sup
        p = m.pressure_bar
        braking = tuple(c.active or p[i] > 2.0 for i, c in enumerate(ctl))
        # released: the valves release and the pressure is down (a slow valve takes a while:
        # until then a locked wheel is the brake's doing, not a broken sensor)
        free = self.cfg.estimator.free_rolling_bar
        released = tuple(c.active and c.u < -0.5 and p[i] <= free for i, c in enumerate(ctl))
        link = self.link
        link.bus_off, link.foreign_frames, link.tx_fail_streak = self.bus_state == BUS_OFF, self.foreign_frames, self.tx_fail_streak
        self.supervisor.check(sup, self.parser, now_ns, m, view.v_est, braking, released, self.timing.take_late(), link, self._bias())
        if sup.state in PASSIVE_STATES or not m.complete:
            for w in self.wheels:
                w.passive()
            view.active, view.u, view.passive = [False] * self.n, [0.0] * self.n, True
            return self._frames()
        if m.fresh:
            view.v_est = self._estimate(m)
        edges = self.inputs.edges(m)
        probe = self.est.probe
        probe_wheel = self.estimator.probe_wheel
        if self.select_low is not None:
            self._select_low(m, edges, probe and probe_wheel in self.select_low)
        else:
            for i, w in enumerate(self.wheels):
                view.slip[i], view.u[i] = w.update(m, view.v_est, edges[i], probe and i == probe_wheel)
        view.active = [c.active for c in ctl]
        view.passive = not any(view.active)
        sup.state = "ACTIVE" if not view.passive else "READY"
        return self._frames()

    def _bias(self) -> float:
        """The accelerometer bias the estimator has learned (m/s^2), for the stuck checks."""
        return self.est.bias

    def _estimate(self, m: Measurements) -> float:
        if self.cfg.estimator.source == "drum":
            self.est.v = m.drum_mps
            self.est.confidence = 100.0
            return m.drum_mps
        active = tuple(w.active and not w.probing for w in self.wheels)
        return self.estimator.update(self.est, m.rim, m.accel_mps2, m.pressure_bar, active, m.pedal, m.dt)

    def _select_low(self, m: Measurements, edges: tuple[bool, ...], probe: bool) -> None:
        """The front wheels each on their own; the rear axle select-low (as production ABS
        for stability): one controller on the rear wheel that slips more (the lower wheel
        speed), its command to both rear valves, so the rear brake forces stay equal and
        the rear keeps its side force on split mu."""
        view = self.view
        a, b = self.select_low
        for i, w in enumerate(self.wheels):
            if i not in (a, b):
                view.slip[i], view.u[i] = w.update(m, view.v_est, edges[i], False)
        low = a if m.omega[a] <= m.omega[b] else b
        w = self.wheels[a]  # the axle's controller (its state follows whichever wheel is low)
        ma = m.select(a, low)
        slip, u = w.update(ma, view.v_est, edges[low], probe)
        other = self.wheels[b]
        other.st.active, other.st.probing, other.st.u = w.st.active, w.st.probing, w.st.u
        view.slip[a] = slip if low == a else w.slip_of(m, view.v_est, a)
        view.slip[b] = slip if low == b else w.slip_of(m, view.v_est, b)
        view.u[a] = view.u[b] = u

    def _bus_error(self, msg: can.Message) -> None:
        """Track the CAN controller's state from error frames. Bus-off is a fault (the
        supervisor trips BUS_OFF); a restart re-synchronises the receive counters."""
        self.bus_state, restarted = errframes.controller_state(msg, self.bus_state)
        if restarted:
            self.restarts += 1
            self.parser.resync()  # the frames that arrive next start a new counter sequence
        self.bus_errors[BUS_STATES[self.bus_state]] += 1

    def _own_id(self, msg: can.Message) -> None:
        """A frame with one of our IDs: our own echo (udp_multicast delivers a sender's
        frames back to it) or someone else sending in our name (counted; a fault)."""
        key = (msg.arbitration_id, bytes(msg.data))
        if self._sent_count.get(key):
            self._sent_count[key] -= 1  # (kept at 0 until the key leaves the window)
            return
        self.foreign_frames += 1

    def _remember(self, frames: list[can.Message]) -> list[can.Message]:
        """Note the frames sent (the last OWN_ECHO_DEPTH), to tell our own echo from a
        foreign sender."""
        sent, count = self._sent, self._sent_count
        for m in frames:
            key = (m.arbitration_id, bytes(m.data))
            sent.append(key)
            count[key] = count.get(key, 0) + 1
        while len(sent) > OWN_ECHO_DEPTH:
            old = sent.popleft()
            n = count.get(old, 0) - 1
            if n > 0:
                count[old] = n
            else:
                count.pop(old, None)
        return frames

    def sent(self, ok: bool) -> None:
        """The loop reports whether the cycle's command went out (ENOBUFS, bus-off...)."""
        self.tx_fail_streak = 0 if ok else self.tx_fail_streak + 1

    # -- output --------------------------------------------------------------
    def _frames(self) -> list[can.Message]:
        """The cycle's frames: ABS_STATUS, every ``diag_every`` cycles ABS_DIAG and
        ABS_TIMING, then VALVE_CMD (and its authenticator)."""
        out, cfg, sup = self.out, self.cfg, self.sup
        frames: list[can.Message] = []
        if self.status_frames:
            frames += self._status(sup.state)
            if self.cycle % self.diag_every == 0:
                frames.append(out.diag(
                    drum=cfg.estimator.source == "drum",
                    bus_state=self.bus_state,
                    law=cfg.controller.law,
                    targets=tuple(w.target() for w in self.wheels),
                    confidence=self.est.confidence,
                    fault_wheel=sup.fault_wheel if sup.state in ("FAULT", "DEGRADED") else 0,
                    rejected=self.parser.rejected() + self.foreign_frames,
                ))
                tm = self.timing
                if cfg.clock == "wall":
                    frames.append(out.timing(tm.late_cycles, tm.worst_lateness_us, tm.max_cycle_us))
                else:  # in lock-step wall-clock timing would make the log depend on the machine
                    frames.append(out.timing(0, 0.0, 0.0))
        frames += self.command()
        self.cycle += 1
        return self._remember(frames)

    def _status(self, state: str) -> can.Message:
        v = self.view
        on = state != "SHUTDOWN"  # the goodbye: no wheel is controlled any more
        fault = self.sup.fault if self.sup.state in ("FAULT", "DEGRADED") else "NONE"
        w = self.wheels  # a wheel released for the estimator's probe is not under slip control
        sup = self.sup
        return self.out.status(state, tuple(v.active[i] and on and not w[i].probing for i in range(self.n)), fault, v.v_est, v.slip,
                               confidence=self.est.confidence, fault_wheel=sup.fault_wheel if sup.state in ("FAULT", "DEGRADED") else 0,
                               rejected=self.parser.rejected() + self.foreign_frames if self.out.in_status else 0)

    def command(self, passive: bool = False) -> list[can.Message]:
        """VALVE_CMD (with its authenticator): the view's duties, or all passive; it names
        the trigger frame it answers (the last WHEEL_SPEEDS received)."""
        v = self.view
        on = not passive and self.sup.state not in PASSIVE_STATES
        ws = self.parser.values("WHEEL_SPEEDS")
        trigger = int(ws.get("AliveCounter", 0)) if ws else 0
        return self.out.command(trigger, tuple(a and on for a in v.active), v.u)

    def passive_command(self) -> can.Message:
        """The de-energise command (shutdown, fault): base braking."""
        return self.command(passive=True)[0]

    def passive_frames(self) -> list[can.Message]:
        """What the node sends when it stops: ABS_STATUS in state SHUTDOWN (so a log tells
        the goodbye from a cycle's answer), then the de-energise command, with its
        authenticator when authentication is on."""
        return self._remember([*self._status("SHUTDOWN"), *self.command(passive=True)])
