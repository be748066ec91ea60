"""The wheels a contract (DBC) carries: its brake channels.

The DBC is the single source of truth for how many wheels there are: the test cell's
``abs_testcell.dbc`` has two (``WheelSpeed_F``, ``WheelSpeed_R``), the car's
``abs_vehicle.dbc`` four (``_FL``, ``_FR``, ``_RL``, ``_RR``). Every per-wheel signal of
a contract is the signal's stem plus the channel's suffix (``CaliperPressure_RL``).
The nodes and the tools take the channel list from here, in the DBC's order.
"""

from __future__ import annotations

from dataclasses import dataclass

WHEEL_SPEED_STEM = "WheelSpeed"
_NAMES = {"F": "front", "R": "rear", "FL": "front_left", "FR": "front_right", "RL": "rear_left", "RR": "rear_right"}


@dataclass(frozen=True)
class Channel:
    """One braked wheel: its DBC suffix (``_FL``), its name (``front_left``), its axle
    (``front``/``rear``: the wheel parameters of a config are per axle) and its side
    (``left``/``right``; ``""`` on the test cell, one wheel per axle)."""

    index: int
    suffix: str
    name: str
    axle: str
    side: str

    def sig(self, stem: str) -> str:
        return stem + self.suffix


LAYOUTS = (("F", "R"), ("FL", "FR", "RL", "RR"))  # the test cell's two wheels, the car's four


def channels_of(signal_names: list[str] | tuple[str, ...]) -> tuple[Channel, ...]:
    """The channels of the layout the wheel-speed message's ``WheelSpeed_*`` signals
    belong to: the test cell's (``_F``, ``_R``) or the car's (``_FL``.. ``_RR``), in that
    layout's order. A message that lacks one of its layout's wheels still names the
    layout: the node's DBC check then says which signal is missing."""
    codes = [n[len(WHEEL_SPEED_STEM) + 1:] for n in signal_names if n.startswith(WHEEL_SPEED_STEM + "_")]
    layout = next((lay for lay in LAYOUTS if codes and set(codes) <= set(lay)), None)
    if layout is None:
        found = ", ".join(f"{WHEEL_SPEED_STEM}_{c}" for c in codes) or "none"
        raise ValueError(f"the wheel-speed signals ({found}) are neither the test cell's two (_F, _R) nor a car's four (_FL, _FR, _RL, _RR)")
    out = []
    for i, code in enumerate(layout):
        axle = "front" if code[0] == "F" else "rear"
        side = {"L": "left", "R": "right"}.get(code[1:], "")
        out.append(Channel(i, "_" + code, _NAMES[code], axle, side))
    return tuple(out)


def wheel_mask(indices: list[int] | tuple[int, ...]) -> int:
    """ABS_STATUS/ABS_DIAG FaultWheel: bit i for channel i (the test cell's 1 front, 2 rear, 3 both)."""
    m = 0
    for i in indices:
        m |= 1 << i
    return m
