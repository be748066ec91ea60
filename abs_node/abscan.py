"""The controller's frames, built from what it decided (opendbc's ``*can.py`` style):
ABS_STATUS, ABS_DIAG, ABS_TIMING, VALVE_CMD and, with authentication, VALVE_CMD_AUTH
(and ABS_SLIP where the contract carries the slips in a frame of their own, as the
car's four channels do). Values go in by name, value-table labels as labels (the DBC
holds the numbers); each frame takes the signals its DBC message has, so the same
builder serves the test cell's two channels and the car's four."""

from __future__ import annotations

import can

from abs_common.channels import Channel
from abs_common.dbc import Contract
from abs_common.secoc import Signer
from abs_common.wire import Encoder

from .control import duties

TX_STATUS = "ABS_STATUS"
TX_SLIP = "ABS_SLIP"
TX_DIAG = "ABS_DIAG"
TX_TIMING = "ABS_TIMING"
TX_CMD = "VALVE_CMD"
TX_AUTH = "VALVE_CMD_AUTH"
TX = (TX_STATUS, TX_DIAG, TX_TIMING, TX_CMD, TX_AUTH)
STATES = ("INIT", "READY", "ACTIVE", "FAULT", "SHUTDOWN", "DEGRADED")
STATUS_STEMS = ("Active", "Slip")
DIAG_STEMS = ("TargetSlip",)


def tx_messages(contract: Contract) -> tuple[str, ...]:
    """What this node sends on ``contract``."""
    return TX + ((TX_SLIP,) if TX_SLIP in contract.messages else ())


def signed_duty(contract: Contract) -> bool:
    """The contract's valve command carries one signed duty per wheel (Duty_*: + apply,
    - release) rather than an apply and a release duty."""
    return contract.channels[0].sig("Duty") in contract.message(TX_CMD).signals


def reads(contract: Contract) -> dict[str, tuple[str, ...]]:
    """What the node reads from the contract's messages (checked when a DBC loads)."""
    ch = contract.channels
    return {
        "WHEEL_SPEEDS": ("AliveCounter", *(c.sig("WheelSpeed") for c in ch), *(c.sig("WheelQual") for c in ch)),
        "VEHICLE_MOTION": ("AccelX", "AccelQual", "DrumQual", "DrumSpeed"),
        "BRAKE_STATUS": ("PedalSwitch", "MasterCylPressure", *(c.sig("CaliperPressure") for c in ch)),
        "SIM_TIME": ("SimTimeUs",),
    }


def writes(contract: Contract) -> dict[str, tuple[str, ...]]:
    """What the node fills in, per message it sends (checked when a DBC loads): the
    signals each must have, and those of the other status group it may carry (the car's
    four channels move ABS_DIAG's confidence, fault wheel and rejected count into
    ABS_STATUS and the slips into ABS_SLIP); each message must be filled completely."""
    ch = contract.channels
    status = ("State", "FaultCode", "VehSpeedEst", *(c.sig("Active") for c in ch))
    diag = ("SpeedSource", "BusState", "ControllerType", *(c.sig("TargetSlip") for c in ch))
    either = ("EstConfidence", "FaultWheel", "RejectedFrames", *(c.sig("Slip") for c in ch))
    duty = tuple(c.sig("Duty") for c in ch) if signed_duty(contract) else tuple(
        c.sig(s) for c in ch for s in ("ApplyDuty", "ReleaseDuty"))

    def present(name: str, sigs: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(s for s in sigs if s in contract.messages[name].signals) if name in contract.messages else ()

    out = {
        TX_STATUS: status + present(TX_STATUS, either),
        TX_DIAG: diag + present(TX_DIAG, either),
        TX_TIMING: ("LateCycles", "WorstLateness", "MaxCycleTime"),
        TX_CMD: ("TriggerCounter", *(c.sig("Mode") for c in ch), *duty),
        TX_AUTH: ("FreshnessLow", "Mac"),
    }
    if TX_SLIP in contract.messages:
        out[TX_SLIP] = present(TX_SLIP, either)
    return out


class AbsFrames:
    def __init__(self, contract: Contract, encoder: Encoder, signer: Signer | None) -> None:
        self.encoder = encoder
        self.signer = signer
        self.ch: tuple[Channel, ...] = contract.channels
        self.ids = {contract.message(n).frame_id for n in tx_messages(contract)}
        self.signed = signed_duty(contract)
        self.slip_frame = TX_SLIP in contract.messages
        # where ABS_DIAG's values live on this contract (the car moves some into ABS_STATUS)
        status_sigs = contract.message(TX_STATUS).signals
        self.in_status = {s for s in ("EstConfidence", "FaultWheel", "RejectedFrames") if s in status_sigs}
        self.rejected_max = {n: contract.message(n).signals["RejectedFrames"].maximum
                             for n in (TX_STATUS, TX_DIAG) if "RejectedFrames" in contract.message(n).signals}
        self.own = {n: frozenset(contract.message(n).payload_signals) for n in tx_messages(contract)}

    def _enc(self, name: str, sig: dict) -> can.Message:
        """Encode ``name`` from the values of ``sig`` its message has (the car spreads a
        group's values over more frames)."""
        own = self.own[name]
        if len(sig) != len(own) or not own.issuperset(sig):
            sig = {k: v for k, v in sig.items() if k in own}
        return self.encoder.encode(name, sig)

    def status(self, state: str, active: tuple[bool, ...], fault: str, v_est: float, slip: list[float], *,
               confidence: float = 0.0, fault_wheel: int = 0, rejected: int = 0) -> list[can.Message]:
        """ABS_STATUS (and ABS_SLIP where the contract has it); ``confidence``,
        ``fault_wheel`` and ``rejected`` go in where the contract carries them there."""
        sig: dict[str, object] = {"State": state, "FaultCode": fault, "VehSpeedEst": v_est}
        for c in self.ch:
            sig[c.sig("Active")] = int(active[c.index])
            sig[c.sig("Slip")] = slip[c.index]
        if self.in_status:
            sig["EstConfidence"] = confidence
            sig["FaultWheel"] = fault_wheel
            sig["RejectedFrames"] = min(self.rejected_max.get(TX_STATUS, 255), rejected)
        out = [self._enc(TX_STATUS, sig)]
        if self.slip_frame:
            out.append(self._enc(TX_SLIP, sig))
        return out

    def diag(self, *, drum: bool, bus_state: int, law: str, targets: tuple[float, ...], confidence: float,
             fault_wheel: int, rejected: int) -> can.Message:
        sig: dict[str, object] = {
            "SpeedSource": "DRUM" if drum else "ESTIMATOR",
            "BusState": bus_state,
            "ControllerType": law.upper(),
            "EstConfidence": confidence,
            "FaultWheel": fault_wheel,
            "RejectedFrames": min(self.rejected_max.get(TX_DIAG, 8191), rejected),
        }
        for c in self.ch:
            sig[c.sig("TargetSlip")] = targets[c.index]
        return self._enc(TX_DIAG, sig)

    def timing(self, late_cycles: int, worst_lateness_us: float, max_cycle_us: float) -> can.Message:
        return self.encoder.encode(TX_TIMING, {
            "LateCycles": min(65535, late_cycles),
            "WorstLateness": min(65535.0, worst_lateness_us),
            "MaxCycleTime": min(65535.0, max_cycle_us),
        })

    def command(self, trigger_counter: int, active: tuple[bool, ...], u: list[float]) -> list[can.Message]:
        """VALVE_CMD (a passive wheel: mode PASSIVE, duties 0), then with authentication
        on its VALVE_CMD_AUTH."""
        sig: dict[str, float] = {"TriggerCounter": trigger_counter}
        for c in self.ch:
            i = c.index
            sig[c.sig("Mode")] = 1 if active[i] else 0
            if self.signed:
                sig[c.sig("Duty")] = max(-1.0, min(1.0, u[i])) * 100.0 if active[i] else 0.0
            else:
                a, r = duties(u[i]) if active[i] else (0.0, 0.0)
                sig[c.sig("ApplyDuty")] = a * 100.0
                sig[c.sig("ReleaseDuty")] = r * 100.0
        cmd = self.encoder.encode(TX_CMD, sig)
        if self.signer is None:
            return [cmd]
        fv, tag = self.signer.sign(bytes(cmd.data))
        return [cmd, self.encoder.encode(TX_AUTH, {"FreshnessLow": fv, "Mac": int.from_bytes(tag, "little")})]
