"""Bus load of the contract's cyclic frames on classic CAN with 11-bit IDs.

A data frame with n data bytes has 47 + 8n bits including the 3-bit
interframe space; bit stuffing adds at most floor((34 + 8n - 1) / 4) bits
(the stuffed region runs from SOF to the end of the CRC field).
"""

from __future__ import annotations

from dataclasses import dataclass

from .dbc import Contract

LOCKSTEP_ONLY = ("SIM_TIME",)
AUTH_ONLY = ("VALVE_CMD_AUTH",)  # sent only with command authentication on


def frame_bits(dlc: int, worst_case_stuffing: bool = True) -> int:
    bits = 47 + 8 * dlc
    if worst_case_stuffing:
        bits += (34 + 8 * dlc - 1) // 4
    return bits


@dataclass(frozen=True)
class BusLoad:
    period_ms: float
    bitrate: int
    nominal: float  # fraction of the bitrate, no stuff bits
    worst_case: float  # fraction, worst-case stuffing
    frames_per_s: float
    rows: tuple[tuple[str, int, float, float], ...]  # name, dlc, cycle ms, worst-case share


def bus_load(contract: Contract, period_ms: float = 5.0, include_lockstep: bool = False, include_auth: bool = False) -> BusLoad:
    """Load of every cyclic message, each sent on its cycle time rounded to the
    control period (``MessageSpec.effective_cycle_ms``)."""
    nominal = worst = fps = 0.0
    rows = []
    for spec in contract.messages.values():
        if spec.name in LOCKSTEP_ONLY and not include_lockstep:
            continue
        if spec.name in AUTH_ONLY and not include_auth:
            continue
        cycle_s = spec.effective_cycle_ms(period_ms) / 1000.0
        rate = 1.0 / cycle_s
        fps += rate
        nominal += frame_bits(spec.dlc, False) * rate
        w = frame_bits(spec.dlc, True) * rate
        worst += w
        rows.append((spec.name, spec.dlc, cycle_s * 1000.0, w / contract.bitrate))
    return BusLoad(
        period_ms=period_ms,
        bitrate=contract.bitrate,
        nominal=nominal / contract.bitrate,
        worst_case=worst / contract.bitrate,
        frames_per_s=fps,
        rows=tuple(rows),
    )
