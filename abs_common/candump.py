"""Error frames in can-utils' candump log format, kept whole.

candump writes an error frame as its CAN ID with the error flag (``20000040#...`` for
bus-off) and its eight data bytes. python-can's writer (4.x) replaces every error
class with ``20000080`` and drops the data, and its reader turns an error frame
without the bus-error bit into an extended data frame: the record of what the CAN
controller reported would be lost. ``CandumpWriter`` writes error frames as candump
does (data frames exactly as python-can's writer, so logs stay byte-identical);
``error_line`` reads one back, for the log reader to substitute.
"""

from __future__ import annotations

import can
from can.io.canutils import CanutilsLogWriter

CAN_ERR_FLAG = 0x20000000
CAN_ERR_MASK = 0x1FFFFFFF


class CandumpWriter(CanutilsLogWriter):
    def on_message_received(self, msg: can.Message) -> None:
        if not msg.is_error_frame:
            super().on_message_received(msg)
            return
        if self.last_timestamp is None:
            self.last_timestamp = msg.timestamp or 0.0
        ts = msg.timestamp if msg.timestamp is not None and msg.timestamp >= self.last_timestamp else self.last_timestamp
        channel = msg.channel if msg.channel is not None else self.channel
        if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
            channel = f"can{channel}"
        data = bytes(msg.data).ljust(8, b"\0")[:8]
        self.file.write(f"({ts:f}) {channel} {CAN_ERR_FLAG | (msg.arbitration_id & CAN_ERR_MASK):08X}#{data.hex().upper()}\n")


def error_line(line: str) -> can.Message | None:
    """The error frame on a candump log line, or None if the line holds none."""
    parts = line.split()
    if len(parts) < 3 or "#" not in parts[2]:
        return None
    ident, _, data = parts[2].partition("#")
    try:
        can_id = int(ident, 16)
        if len(ident) != 8 or not can_id & CAN_ERR_FLAG:
            return None
        payload = bytes.fromhex(data) if data else b""
        ts = float(parts[0].strip("()"))
    except ValueError:
        return None
    return can.Message(
        timestamp=ts,
        arbitration_id=can_id & CAN_ERR_MASK,
        is_error_frame=True,
        is_extended_id=False,
        dlc=len(payload),
        data=payload,
        channel=parts[1],
    )
