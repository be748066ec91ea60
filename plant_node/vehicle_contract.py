"""What the car (plant kind: vehicle) sends and reads on abs_vehicle.dbc, and the check
that a plant and its DBC are of the same kind (the test cell: abs_testcell.dbc)."""

from __future__ import annotations

from abs_common.dbc import Contract
from abs_common.errors import UserError

SUFFIX = ("FL", "FR", "RL", "RR")  # the DBC's per-wheel signal suffixes

# the cyclic frames in send order within a cycle: truth and oracle first, the trigger last
SCHEDULE = ("PLANT_INFO", "PLANT_STATE", "PLANT_TRUTH", "PLANT_SLIP", "BRAKE_STATUS", "VEHICLE_MOTION", "WHEEL_SPEEDS")
TX = (*SCHEDULE, "SIM_TIME")


def _per_wheel(*names: str) -> tuple[str, ...]:
    return tuple(f"{n}_{s}" for n in names for s in SUFFIX)


WRITES = {
    "WHEEL_SPEEDS": _per_wheel("WheelQual", "WheelSpeed"),
    "VEHICLE_MOTION": ("AccelQual", "DrumQual", "AccelX", "DrumSpeed"),
    "BRAKE_STATUS": ("PedalSwitch", "MasterCylPressure", *_per_wheel("CaliperPressure")),
    "PLANT_TRUTH": ("Phase", "VehSpeedTrue", *_per_wheel("ValveFailsafe"), "LostCommands", "YawRateTrue"),
    "PLANT_SLIP": _per_wheel("SlipTrue"),
    "PLANT_STATE": ("SimTime", "Distance"),
    "PLANT_INFO": ("IdealValid", "WindowValid", "BrakeStartSpeed", "IdealStopDist", "IdealWindowDist"),
    "SIM_TIME": ("SimTimeUs",),
}
READS = {
    "VALVE_CMD": _per_wheel("Mode", "Duty"),
    "VALVE_CMD_AUTH": ("FreshnessLow", "Mac"),
}


def is_four_wheel(contract: Contract) -> bool:
    """Whether a DBC is the car's (VALVE_CMD with a Duty_FL), not the test cell's."""
    m = contract.messages.get("VALVE_CMD")
    return m is not None and "Duty_FL" in m.signals


def require_vehicle_contract(contract: Contract) -> None:
    """A one-line error unless ``contract`` holds what the car sends and reads."""
    from .cell import PHASES

    contract.require("plant-node (vehicle)", READS, WRITES, {("PLANT_TRUTH", "Phase"): tuple(PHASES)})


def check_pairing(kind: str, contract: Contract) -> None:
    """A vehicle plant needs the four-wheel DBC, a test cell the two-wheel one (UserError, one line)."""
    four = is_four_wheel(contract)
    if kind == "vehicle" and not four:
        raise UserError(
            f"{contract.path}: a vehicle plant (kind: vehicle) needs the four-wheel DBC (VALVE_CMD.Duty_FL ..., "
            "dbc/abs_vehicle.dbc); this one has the test cell's two-wheel signals", 2)
    if kind != "vehicle" and four:
        raise UserError(
            f"{contract.path}: a test-cell plant needs the two-wheel DBC (VALVE_CMD.ApplyDuty_F ..., "
            "dbc/abs_testcell.dbc); this one has the car's four-wheel signals (set kind: vehicle)", 2)
