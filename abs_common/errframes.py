"""SocketCAN error frames (linux/can/error.h), built and read by one implementation.

A CAN controller reports its state to SocketCAN readers as error frames: the error
class in the ID bits, the controller status in data[1], the error counters in
data[6..7]. The node reads them (``controller_state``); the emulator and
``abs-testcell errsim`` build them (``error_frame``, with can-utils' canerrsim
names for the conditions).
"""

from __future__ import annotations

import can

# error classes (can_id bits)
ERR_TX_TIMEOUT, ERR_LOSTARB, ERR_CRTL, ERR_PROT = 0x001, 0x002, 0x004, 0x008
ERR_TRX, ERR_ACK, ERR_BUSOFF, ERR_BUSERROR = 0x010, 0x020, 0x040, 0x080
ERR_RESTARTED, ERR_CNT = 0x100, 0x200
# controller status (data[1])
CRTL = {
    "RxOverflow": 0x01,
    "TxOverflow": 0x02,
    "RxWarning": 0x04,
    "TxWarning": 0x08,
    "RxPassive": 0x10,
    "TxPassive": 0x20,
    "Active": 0x40,
}
CRTL_WARNING = CRTL["RxWarning"] | CRTL["TxWarning"]  # an error counter reached 96
CRTL_PASSIVE = CRTL["RxPassive"] | CRTL["TxPassive"]  # an error counter reached 128
CRTL_ACTIVE = CRTL["Active"]
CLASSES = {
    "TxTimeout": ERR_TX_TIMEOUT,
    "NoAck": ERR_ACK,
    "BusOff": ERR_BUSOFF,
    "BusError": ERR_BUSERROR,
    "Restarted": ERR_RESTARTED,
}
NUMBERED = ("LostArBit", "TxErrorCount", "RxErrorCount")
CONDITIONS = tuple(sorted([*CRTL, *CLASSES, *(f"{k}=N" for k in NUMBERED)]))
# the controller's fault confinement states, in the order of the DBC's ABS_DIAG.BusState
STATES = ("ERROR_ACTIVE", "ERROR_WARNING", "ERROR_PASSIVE", "BUS_OFF")


class ConditionError(ValueError):
    """An error condition that canerrsim's vocabulary does not have."""


def check_condition(cond: str) -> str:
    key, eq, val = cond.partition("=")
    if key in CRTL or key in CLASSES:
        if eq:
            raise ConditionError(f"{key} takes no value")
        return cond
    if key in NUMBERED:
        try:
            n = int(val, 0)
        except ValueError:
            raise ConditionError(f"{key} needs a number, as in {key}=12") from None
        if not 0 <= n <= 255:
            raise ConditionError(f"{key}={n} is out of 0..255")
        return cond
    raise ConditionError(f"unknown error condition {cond!r}; known: {', '.join(CONDITIONS)}")


def error_frame(conditions: list[str] | tuple[str, ...], timestamp: float = 0.0) -> can.Message:
    """One error frame carrying every condition named (canerrsim's spelling)."""
    can_id, data = 0, bytearray(8)
    for cond in conditions:
        check_condition(cond)
        key, _, val = cond.partition("=")
        if key in CRTL:
            can_id |= ERR_CRTL
            data[1] |= CRTL[key]
        elif key in CLASSES:
            can_id |= CLASSES[key]
        elif key == "LostArBit":
            can_id |= ERR_LOSTARB
            data[0] = int(val, 0)
        else:
            can_id |= ERR_CNT
            data[6 if key == "TxErrorCount" else 7] = int(val, 0)
    if not can_id:
        raise ConditionError("name at least one error condition, e.g. BusOff")
    return can.Message(
        timestamp=timestamp, arbitration_id=can_id, data=bytes(data), is_error_frame=True, is_extended_id=False
    )


def controller_state(msg: can.Message, state: int) -> tuple[int, bool]:
    """The controller state (index into ``STATES``) after error frame ``msg``, from
    ``state`` before it, and whether the frame reports a restart. Bus-off holds until
    a restart; a restart returns to error-active."""
    cls = msg.arbitration_id
    status = msg.data[1] if len(msg.data) > 1 else 0
    if cls & ERR_RESTARTED:
        return 0, True
    if cls & ERR_BUSOFF:
        return 3, False
    if cls & ERR_CRTL and state != 3:
        if status & CRTL_PASSIVE:
            return 2, False
        if status & CRTL_WARNING:
            return 1, False
        if status & CRTL_ACTIVE:
            return 0, False
    return state, False
