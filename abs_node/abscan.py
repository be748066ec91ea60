"""The controller's frames, built from what it decided (opendbc's ``*can.py`` style):
ABS_STATUS, ABS_DIAG, ABS_TIMING, VALVE_CMD and, with authentication, VALVE_CMD_AUTH.
Values go in by name, value-table labels as labels (the DBC holds the numbers)."""

from __future__ import annotations

import can

from abs_common.dbc import Contract
from abs_common.secoc import Signer
from abs_common.wire import Encoder

from .control import duties

TX_STATUS = "ABS_STATUS"
TX_DIAG = "ABS_DIAG"
TX_TIMING = "ABS_TIMING"
TX_CMD = "VALVE_CMD"
TX_AUTH = "VALVE_CMD_AUTH"
TX = (TX_STATUS, TX_DIAG, TX_TIMING, TX_CMD, TX_AUTH)
SUFFIX = ("_F", "_R")  # front, rear: the DBC's per-wheel signal names
STATES = ("INIT", "READY", "ACTIVE", "FAULT", "SHUTDOWN", "DEGRADED")
# what the node reads from the DBC's messages and what it fills in (checked when a DBC loads)
READS = {
    "WHEEL_SPEEDS": ("AliveCounter", "WheelSpeed_F", "WheelSpeed_R", "WheelQual_F", "WheelQual_R"),
    "VEHICLE_MOTION": ("AccelX", "AccelQual", "DrumQual", "DrumSpeed"),
    "BRAKE_STATUS": ("PedalSwitch", "MasterCylPressure", "CaliperPressure_F", "CaliperPressure_R"),
    "SIM_TIME": ("SimTimeUs",),
}
WRITES = {
    TX_STATUS: ("State", "Active_F", "Active_R", "FaultCode", "VehSpeedEst", "Slip_F", "Slip_R"),
    TX_DIAG: ("SpeedSource", "BusState", "ControllerType", "TargetSlip_F", "TargetSlip_R", "EstConfidence", "FaultWheel", "RejectedFrames"),
    TX_TIMING: ("LateCycles", "WorstLateness", "MaxCycleTime"),
    TX_CMD: ("TriggerCounter", "Mode_F", "Mode_R", "ApplyDuty_F", "ReleaseDuty_F", "ApplyDuty_R", "ReleaseDuty_R"),
    TX_AUTH: ("FreshnessLow", "Mac"),
}


class AbsFrames:
    def __init__(self, contract: Contract, encoder: Encoder, signer: Signer | None) -> None:
        self.encoder = encoder
        self.signer = signer
        self.ids = {contract.message(n).frame_id for n in TX}

    def status(self, state: str, active: tuple[bool, bool], fault: str, v_est: float, slip: list[float]) -> can.Message:
        return self.encoder.encode(TX_STATUS, {
            "State": state,
            "Active_F": int(active[0]),
            "Active_R": int(active[1]),
            "FaultCode": fault,
            "VehSpeedEst": v_est,
            "Slip_F": slip[0],
            "Slip_R": slip[1],
        })

    def diag(self, *, drum: bool, bus_state: int, law: str, targets: tuple[float, float], confidence: float,
             fault_wheel: int, rejected: int) -> can.Message:
        return self.encoder.encode(TX_DIAG, {
            "SpeedSource": "DRUM" if drum else "ESTIMATOR",
            "BusState": bus_state,
            "ControllerType": law.upper(),
            "TargetSlip_F": targets[0],
            "TargetSlip_R": targets[1],
            "EstConfidence": confidence,
            "FaultWheel": fault_wheel,
            "RejectedFrames": min(8191, rejected),
        })

    def timing(self, late_cycles: int, worst_lateness_us: float, max_cycle_us: float) -> can.Message:
        return self.encoder.encode(TX_TIMING, {
            "LateCycles": min(65535, late_cycles),
            "WorstLateness": min(65535.0, worst_lateness_us),
            "MaxCycleTime": min(65535.0, max_cycle_us),
        })

    def command(self, trigger_counter: int, active: tuple[bool, bool], u: list[float]) -> list[can.Message]:
        """VALVE_CMD (a passive wheel: mode PASSIVE, duties 0), then with authentication
        on its VALVE_CMD_AUTH."""
        sig: dict[str, float] = {"TriggerCounter": trigger_counter}
        for i, sfx in enumerate(SUFFIX):
            a, r = duties(u[i]) if active[i] else (0.0, 0.0)
            sig["Mode" + sfx] = 1 if active[i] else 0
            sig["ApplyDuty" + sfx] = a * 100.0
            sig["ReleaseDuty" + sfx] = r * 100.0
        cmd = self.encoder.encode(TX_CMD, sig)
        if self.signer is None:
            return [cmd]
        fv, tag = self.signer.sign(bytes(cmd.data))
        return [cmd, self.encoder.encode(TX_AUTH, {"FreshnessLow": fv, "Mac": int.from_bytes(tag, "little")})]
