"""The controller node's logic, without I/O: frames in, frames out.

As in openpilot's car ports, parsing (the wire contract's ``Parser``), the
estimate and control, and frame building are separate; ``step(now_ns)``
returns the frames of the cycle instead of sending them, so the same code
runs in real time, in lock-step and in replay. Time is always passed in.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from dataclasses import dataclass, field

import can

from abs_common import errframes
from abs_common.dbc import Contract, load_contract
from abs_common.e2e import Profile2
from abs_common.secoc import CommandAuth
from abs_common.wire import BAD_DLC, OK, RESYNC, Codec, Encoder, Parser

from .config import AbsConfig
from .control import BRAKE, SPIN, RuleBasedAbs, SlipLaw, WheelControlState, duties, slip_braking
from .estimator import EstimatorState, SpeedEstimator
from .supervisor import FAULT_CODES, Supervisor, SupervisorState

log = logging.getLogger(__name__)

G = 9.80665
RX = ("WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS")
TX_STATUS = "ABS_STATUS"
TX_DIAG = ("ABS_DIAG", "ABS_TIMING")
TX_CMD = "VALVE_CMD"
TX_AUTH = "VALVE_CMD_AUTH"
OWN_ECHO_DEPTH = 64  # frames sent recently, to tell our own echo (udp_multicast) from a foreign sender
SUFFIX = ("_F", "_R")
BUS_STATES = errframes.STATES
TX_FAILURE_CYCLES = 3  # consecutive cycles whose command could not be sent
MAX_HOLD = 3  # periods a stale wheel speed may hold the valves before the law steps anyway
# what the node reads from the DBC's messages and what it fills in (checked when a DBC loads)
READS = {
    "WHEEL_SPEEDS": ("AliveCounter", "WheelSpeed_F", "WheelSpeed_R", "WheelQual_F", "WheelQual_R"),
    "VEHICLE_MOTION": ("AccelX", "AccelQual", "DrumSpeed"),
    "BRAKE_STATUS": ("PedalSwitch", "MasterCylPressure", "CaliperPressure_F", "CaliperPressure_R"),
    "SIM_TIME": ("SimTimeUs",),
}
WRITES = {
    TX_STATUS: ("State", "Active_F", "Active_R", "FaultCode", "VehSpeedEst", "Slip_F", "Slip_R"),
    "ABS_DIAG": ("SpeedSource", "BusState", "ControllerType", "TargetSlip_F", "TargetSlip_R", "EstConfidence", "FaultWheel", "RejectedFrames"),
    "ABS_TIMING": ("LateCycles", "WorstLateness", "MaxCycleTime"),
    TX_CMD: ("TriggerCounter", "Mode_F", "Mode_R", "ApplyDuty_F", "ReleaseDuty_F", "ApplyDuty_R", "ReleaseDuty_R"),
    TX_AUTH: ("FreshnessLow", "Mac"),
}
STATES = ("INIT", "READY", "ACTIVE", "FAULT", "SHUTDOWN")
CONTROLLER_TYPE = {
    "robust": 0,
    "smc": 1,
    "smc_minor_loop": 2,
    "smc_boundary_layer": 3,
    "rule_based": 4,
    "none": 5,
}


def require_contract(contract: Contract) -> None:
    """A one-line error unless ``contract`` (a DBC) holds what this node reads and sends."""
    contract.require(
        "abs-node", READS, WRITES,
        {(TX_STATUS, "State"): STATES, (TX_STATUS, "FaultCode"): ("NONE", *FAULT_CODES)},
    )


@dataclass
class Timing:
    """Deadline statistics the process loop reports into ABS_TIMING."""

    cycles: int = 0
    late_cycles: int = 0
    worst_lateness_us: float = 0.0
    max_cycle_us: float = 0.0
    last_late: bool = False

    def record(self, compute_us: float, lateness_us: float) -> None:
        self.cycles += 1
        self.max_cycle_us = max(self.max_cycle_us, compute_us)
        self.last_late = lateness_us > 0
        if lateness_us > 0:
            self.late_cycles += 1
            self.worst_lateness_us = max(self.worst_lateness_us, lateness_us)


@dataclass
class CycleView:
    """What the controller saw and did in the last cycle (for status, logs and tests)."""

    v_est: float = 0.0
    slip: list[float] = field(default_factory=lambda: [0.0, 0.0])
    u: list[float] = field(default_factory=lambda: [0.0, 0.0])
    active: list[bool] = field(default_factory=lambda: [False, False])
    passive: bool = True


class AbsNode:
    """Estimator, slip controllers and supervisor behind the wire contract."""

    def __init__(self, cfg: AbsConfig, contract: Contract | None = None, e2e: Profile2 | None = None) -> None:
        self.cfg = cfg
        self.contract = contract or load_contract(cfg.dbc)
        require_contract(self.contract)
        self.e2e = e2e or Profile2(cfg.wire.e2e_backend)
        rx = list(RX) + (["SIM_TIME"] if cfg.clock == "sim" else [])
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
        self.encoder = Encoder(self.contract, [TX_STATUS, *TX_DIAG, TX_CMD, TX_AUTH], self.e2e)
        self.tx_ids = {self.contract.message(n).frame_id for n in (TX_STATUS, *TX_DIAG, TX_CMD, TX_AUTH)}
        self.signer = CommandAuth(cfg.security, self.contract).signer() if cfg.security.authenticate_commands else None
        self.trigger_id = self.contract.message(cfg.trigger).frame_id
        self.sim_spec = self.contract.message("SIM_TIME")
        self._sim_codec = Codec(self.sim_spec.cantools_message)
        self.sim_time_id = self.sim_spec.frame_id
        self.diag_every = self.contract.message("ABS_DIAG").every_n_periods(cfg.period_ms)
        self.law = SlipLaw(cfg)
        self.rule = RuleBasedAbs(cfg)
        self.estimator = SpeedEstimator(cfg)
        self.supervisor = Supervisor(cfg)
        self.wheels = (cfg.front, cfg.rear)
        self.reset()

    def reset(self) -> None:
        self.est = EstimatorState()
        self.sup = SupervisorState()
        self.ctl = [WheelControlState(), WheelControlState()]
        self.view = CycleView()
        self.timing = Timing()
        self.cycle = 0
        self.bus_state = 0  # index into BUS_STATES
        self.bus_errors = {name: 0 for name in BUS_STATES}
        self.restarts = 0
        self.tx_fail_streak = 0
        self.status_frames = True  # False: only VALVE_CMD (a replay that needs no report)
        self.last_trigger_updates = 0
        self.sim_now_ns: int | None = None
        self.foreign_frames = 0  # frames with our own IDs that we did not send
        self._sent: deque[tuple[int, bytes]] = deque()
        self._sent_count: Counter = Counter()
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
        cfg = self.cfg
        dt = cfg.dt
        p = self.parser
        trig = p.state(cfg.trigger)
        fresh = trig.updates != self.last_trigger_updates
        self.last_trigger_updates = trig.updates
        ws, vm, bs = p.values("WHEEL_SPEEDS"), p.values("VEHICLE_MOTION"), p.values("BRAKE_STATUS")
        view = self.view
        ctl = self.ctl
        sup = self.sup
        pressure = self._pressures(bs)
        braking = (ctl[0].active or pressure[0] > 2.0, ctl[1].active or pressure[1] > 2.0)
        released = (ctl[0].active and ctl[0].u < -0.5, ctl[1].active and ctl[1].u < -0.5)
        if self.bus_state == 3:
            self.supervisor.trip(sup, "BUS_OFF", now_ns)
        elif self.foreign_frames and cfg.supervisor.foreign_sender == "fault":
            self.supervisor.trip(sup, "FOREIGN_SENDER", now_ns)
        elif self.tx_fail_streak >= TX_FAILURE_CYCLES:
            self.supervisor.trip(sup, "TX_FAILURE", now_ns)
        self.supervisor.check(sup, p, now_ns, fresh, view.v_est, braking, released, self.timing.last_late, dt)
        if sup.state in ("INIT", "FAULT") or not (ws and vm and bs):
            for c in ctl:
                c.active = False
            view.active = [False, False]
            view.u = [0.0, 0.0]
            view.passive = True
            return self._frames(ws)
        omega = (ws["WheelSpeed_F"], ws["WheelSpeed_R"])
        radii = (self.wheels[0].radius_m, self.wheels[1].radius_m)
        rim = (omega[0] * radii[0], omega[1] * radii[1])
        pedal = bool(bs["PedalSwitch"])
        if fresh:
            if cfg.estimator.source == "drum":
                view.v_est = vm["DrumSpeed"]
                self.est.v = view.v_est
                self.est.confidence = 100.0
            else:
                view.v_est = self.estimator.update(
                    self.est, rim, vm["AccelX"] * G, pressure, (ctl[0].active, ctl[1].active), pedal, dt
                )
        v = view.v_est
        # a bit-identical wheel speed means the sensor saw no new tooth edge (it holds its value)
        # (checked only where fewer than ~1.5 edges per period are expected; at speed a repeat is chance)
        epr = cfg.controller.wheel_edges_per_rev
        new_edge = [
            omega[i] != ctl[i].omega_seen
            or epr * omega[i] * dt > 1.5 * 6.283185307179586
            or not cfg.controller.hold_stale
            for i in range(2)
        ] if fresh else [False, False]
        if fresh:
            for i in range(2):
                ctl[i].omega_seen = omega[i]
        act = cfg.activation
        alpha = cfg.controller.slip_filter
        pmc = bs["MasterCylPressure"]
        for i in range(2):
            c = ctl[i]
            wp = self.wheels[i]
            x1 = v / radii[i]
            x2 = omega[i]
            lam = slip_braking(x1, x2)
            if fresh and alpha < 1.0:
                lam = c.lam_f = c.lam_f + alpha * (lam - c.lam_f) if c.active else lam
            view.slip[i] = lam
            if cfg.controller.law == "none":
                view.u[i] = 0.0
                continue
            if not fresh:  # no new sample: hold what the valves do (or stay passive)
                view.u[i] = 0.0
                continue
            if c.active:
                if c.mode == BRAKE and (not pedal or v < act.min_speed_mps):
                    c.active = False
                elif c.mode == SPIN and (pedal or lam < 0.2 * wp.spin_target_slip and c.tbc <= 0.0):
                    c.active = False
            if not c.active:
                if pedal and v > act.min_speed_mps:
                    wheel_acc = (rim[i] - c.omega_prev * radii[i]) / dt if c.omega_prev else 0.0
                    if lam <= act.slip_fraction * wp.target_slip or wheel_acc < -act.wheel_decel_g * G:
                        self._enter(c, BRAKE, lam, x1, x2, wp.brake_gain_nm_per_bar * pressure[i], omega[i])
                elif not pedal and act.antispin and cfg.controller.supply_bar > 0 and v >= 0.0:
                    if lam >= act.slip_fraction * wp.spin_target_slip:
                        self._enter(c, SPIN, lam, x1, x2, 0.0, omega[i])
            if c.active:
                if cfg.controller.law == "rule_based":
                    u = self.rule.step(c, lam, omega[i], radii[i], dt)
                elif new_edge[i] or c.held >= MAX_HOLD:
                    if c.mode == BRAKE:
                        tb_max = wp.brake_gain_nm_per_bar * pmc
                        target = wp.target_slip
                    else:
                        tb_max = wp.brake_gain_nm_per_bar * cfg.controller.supply_bar
                        target = wp.spin_target_slip
                    x = self.law.gain_x(c, x1, x2, lam)
                    d = self.law.measurement_delay(omega[i], dt)
                    u = self.law.step(c, lam, target, x, tb_max, dt, d, (c.held + 1) * dt)
                    c.held = 0
                else:  # the wheel speed did not change: no tooth edge since the last frame
                    u = self.law.hold(c)
                    c.held += 1
                view.u[i] = u
            else:
                view.u[i] = 0.0
            if cfg.controller.law != "rule_based" or not c.active:
                c.omega_prev = omega[i]
        view.active = [ctl[0].active, ctl[1].active]
        view.passive = not (view.active[0] or view.active[1])
        if sup.state != "FAULT":
            sup.state = "ACTIVE" if not view.passive else "READY"
        return self._frames(ws)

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
            self._sent_count[key] -= 1
            return
        self.foreign_frames += 1

    def _remember(self, frames: list[can.Message]) -> list[can.Message]:
        for m in frames:
            key = (m.arbitration_id, bytes(m.data))
            self._sent.append(key)
            self._sent_count[key] += 1
            if len(self._sent) > OWN_ECHO_DEPTH:
                old = self._sent.popleft()
                if self._sent_count[old] > 0:
                    self._sent_count[old] -= 1
                if not self._sent_count[old]:
                    del self._sent_count[old]
        return frames

    def sent(self, ok: bool) -> None:
        """The loop reports whether the cycle's command went out (ENOBUFS, bus-off...)."""
        self.tx_fail_streak = 0 if ok else self.tx_fail_streak + 1

    def _pressures(self, bs: dict[str, float]) -> tuple[float, float]:
        """Brake pressure per wheel: the caliper sensors, or the master cylinder's."""
        if not bs:
            return (0.0, 0.0)
        if self.cfg.estimator.pressure_source == "caliper":
            return (bs["CaliperPressure_F"], bs["CaliperPressure_R"])
        return (bs["MasterCylPressure"], bs["MasterCylPressure"])

    def _enter(self, c: WheelControlState, mode: int, lam: float, x1: float, x2: float, tb_now: float, omega: float) -> None:
        if self.cfg.controller.law == "rule_based":
            self.rule.enter(c, omega)
            c.mode = mode
        else:
            x = x1 if mode == BRAKE else x2 / max(1e-3, 1.0 - lam)
            self.law.enter(c, mode, lam, x, tb_now)

    # -- output --------------------------------------------------------------
    def _frames(self, ws: dict[str, float]) -> list[can.Message]:
        cfg = self.cfg
        view = self.view
        sup = self.sup
        enc = self.encoder
        if not self.status_frames:
            self.cycle += 1
            return self._remember(self._with_auth(self.command_frame(ws)))
        out = [self._status_frame(sup.state)]
        if self.cycle % self.diag_every == 0:
            tm = self.timing
            out.append(
                enc.encode(
                    "ABS_DIAG",
                    {
                        "SpeedSource": 1 if cfg.estimator.source == "drum" else 0,
                        "BusState": self.bus_state,
                        "ControllerType": CONTROLLER_TYPE[cfg.controller.law],
                        "TargetSlip_F": cfg.front.target_slip if not self.ctl[0].mode == SPIN else cfg.front.spin_target_slip,
                        "TargetSlip_R": cfg.rear.target_slip if not self.ctl[1].mode == SPIN else cfg.rear.spin_target_slip,
                        "EstConfidence": self.est.confidence,
                        "FaultWheel": sup.fault_wheel if sup.state == "FAULT" else 0,
                        "RejectedFrames": min(8191, self.parser.rejected() + self.foreign_frames),
                    },
                )
            )
            wall = cfg.clock == "wall"  # in lock-step wall-clock timing would make the log depend on the machine
            out.append(
                enc.encode(
                    "ABS_TIMING",
                    {
                        "LateCycles": min(65535, tm.late_cycles) if wall else 0,
                        "WorstLateness": min(65535.0, tm.worst_lateness_us) if wall else 0,
                        "MaxCycleTime": min(65535.0, tm.max_cycle_us) if wall else 0,
                    },
                )
            )
        out += self._with_auth(self.command_frame(ws))
        self.cycle += 1
        return self._remember(out)

    def _status_frame(self, state: str) -> can.Message:
        view, sup = self.view, self.sup
        active = state != "SHUTDOWN"  # the goodbye: no wheel is controlled any more
        return self.encoder.encode(
            TX_STATUS,
            {
                "State": state,
                "Active_F": int(view.active[0] and active),
                "Active_R": int(view.active[1] and active),
                "FaultCode": sup.fault if sup.state == "FAULT" else "NONE",
                "VehSpeedEst": view.v_est,
                "Slip_F": view.slip[0],
                "Slip_R": view.slip[1],
            },
        )

    def _with_auth(self, cmd: can.Message) -> list[can.Message]:
        """The command, and with authentication on its VALVE_CMD_AUTH frame right after it."""
        if self.signer is None:
            return [cmd]
        fv, tag = self.signer.sign(bytes(cmd.data))
        return [cmd, self.encoder.encode(TX_AUTH, {"FreshnessLow": fv, "Mac": int.from_bytes(tag, "little")})]

    def command_frame(self, ws: dict[str, float] | None, passive: bool = False) -> can.Message:
        view = self.view
        sig: dict[str, float] = {"TriggerCounter": int((ws or {}).get("AliveCounter", 0))}
        for i, sfx in enumerate(SUFFIX):
            active = view.active[i] and not passive and self.sup.state != "FAULT"
            a, r = duties(view.u[i]) if active else (0.0, 0.0)
            sig["Mode" + sfx] = 1 if active else 0
            sig["ApplyDuty" + sfx] = a * 100.0
            sig["ReleaseDuty" + sfx] = r * 100.0
        return self.encoder.encode(TX_CMD, sig)

    def passive_command(self) -> can.Message:
        """The de-energise command (shutdown, fault): base braking."""
        return self.command_frame(self.parser.values("WHEEL_SPEEDS"), passive=True)

    def passive_frames(self) -> list[can.Message]:
        """What the node sends when it stops: ABS_STATUS in state SHUTDOWN (so a log tells
        the goodbye from a cycle's answer), then the de-energise command, with its
        authenticator when authentication is on."""
        return self._remember([self._status_frame("SHUTDOWN"), *self._with_auth(self.passive_command())])
