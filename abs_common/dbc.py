"""The DBC file as data: where it is, what it holds, and what every message of
the contract must carry (E2E CRC and counter, Data ID, cycle time).

``Contract`` is the parsed database plus, per message, the facts the wire
code needs at run time, computed once at load.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Iterable

import cantools
import cantools.database

from .e2e import data_id_list
from .errors import UserError

DBC_NAME = "abs_testcell.dbc"

CRC_SIGNAL = "CRC"
COUNTER_SIGNAL = "AliveCounter"
CLOCK_MESSAGE = "SIM_TIME"  # the lock-step clock, sent by the plant only in lock-step


def data_dir(kind: str) -> Path:
    """Directory of shipped data (``dbc`` or ``configs``): package data of ``abs_common``
    (``abs_common/data/``, which in a checkout links to the repository's ``dbc/`` and
    ``configs/``), so it is found from any install: a checkout, a venv, ``--user``, a
    system or ``--target`` install of the wheel."""
    base = Path(os.fspath(resources.files("abs_common"))) / "data" / kind
    if base.is_dir():
        return base
    raise UserError(f"cannot find the shipped {kind}/ directory (looked in {base}); reinstall abs-testcell", 1)


def shipped_path(path: str | os.PathLike[str]) -> Path:
    """``path`` as given when it exists or is absolute; else a relative ``dbc/...`` or
    ``configs/...`` path, or a bare DBC name (``abs_vehicle.dbc``), is looked up among the shipped data (so a config written for the
    checkout, e.g. ``key_file: configs/keys/demo_cmd.key``, works from any install)."""
    p = Path(os.path.expandvars(str(path)))
    if len(p.parts) == 1 and p.suffix == ".dbc" and not p.exists():  # a shipped DBC by its name
        cand = data_dir("dbc") / p.name
        return cand if cand.exists() else p
    if p.is_absolute() or p.exists() or not p.parts or p.parts[0] not in ("dbc", "configs"):
        return p
    cand = data_dir(p.parts[0]).joinpath(*p.parts[1:])
    return cand if cand.exists() else p


def default_dbc_path() -> Path:
    env = os.environ.get("ABS_DBC")
    if env:
        return Path(env)
    return data_dir("dbc") / DBC_NAME


@dataclass(frozen=True)
class SignalSpec:
    name: str
    minimum: float
    maximum: float
    scale: float
    offset: float
    is_float_raw: bool
    unit: str
    choices: dict[int, str]


@dataclass(frozen=True)
class MessageSpec:
    """One message of the contract, with everything the hot path needs."""

    name: str
    frame_id: int
    dlc: int
    cycle_time_ms: int
    data_id: int
    data_ids: bytes
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    signals: dict[str, SignalSpec]
    payload_signals: tuple[str, ...]
    cantools_message: cantools.database.Message = field(repr=False, compare=False)

    def effective_cycle_ms(self, period_ms: float) -> float:
        """Cycle time when the sender runs on a control period of ``period_ms``:
        the DBC cycle time rounded to a whole number of periods, at least one."""
        return period_ms * max(1, round(self.cycle_time_ms / period_ms))

    def every_n_periods(self, period_ms: float) -> int:
        return max(1, round(self.cycle_time_ms / period_ms))


class Contract:
    """The loaded DBC, checked against the rules of the wire contract."""

    def __init__(self, path: str | os.PathLike[str] | None = None) -> None:
        self.path = Path(path) if path is not None else default_dbc_path()
        try:
            self.db = cantools.database.load_file(str(self.path), strict=True)
        except FileNotFoundError:
            raise UserError(f"{self.path}: DBC file not found", 2) from None
        except Exception as exc:  # cantools raises several error types for bad files
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise UserError(f"{self.path}: cannot load DBC: {first}", 2) from None
        if not isinstance(self.db, cantools.database.can.Database):
            raise UserError(f"{self.path}: not a CAN database", 2)
        attrs = self.db.dbc.attributes if self.db.dbc else {}
        self.bitrate = int(attrs["Baudrate"].value) if "Baudrate" in attrs else 500_000
        self.messages: dict[str, MessageSpec] = {}
        self.by_id: dict[int, MessageSpec] = {}
        seen_ids: dict[int, str] = {}
        for msg in self.db.messages:
            spec = self._spec(msg)
            if spec.data_id in seen_ids:
                raise UserError(
                    f"{self.path}: {msg.name}: E2EDataID {spec.data_id} already used by "
                    f"{seen_ids[spec.data_id]}",
                    2,
                )
            seen_ids[spec.data_id] = msg.name
            self.messages[msg.name] = spec
            self.by_id[msg.frame_id] = spec

    def _spec(self, msg: cantools.database.Message) -> MessageSpec:
        where = f"{self.path}: {msg.name}"
        if msg.is_extended_frame or msg.is_fd:
            raise UserError(f"{where}: only classic CAN with 11-bit identifiers is allowed", 2)
        sigs = {s.name: s for s in msg.signals}
        crc, ctr = sigs.get(CRC_SIGNAL), sigs.get(COUNTER_SIGNAL)
        if crc is None or crc.start != 0 or crc.length != 8 or crc.byte_order != "little_endian":
            raise UserError(f"{where}: needs signal {CRC_SIGNAL} at bit 0, 8 bits (E2E Profile 2)", 2)
        if ctr is None or ctr.start != 8 or ctr.length != 4 or ctr.byte_order != "little_endian":
            raise UserError(
                f"{where}: needs signal {COUNTER_SIGNAL} at bit 8, 4 bits (E2E Profile 2)", 2
            )
        attrs = msg.dbc.attributes if msg.dbc else {}
        if "E2EDataID" not in attrs:
            raise UserError(f"{where}: attribute E2EDataID missing", 2)
        cycle = msg.cycle_time or 0
        if cycle <= 0:
            raise UserError(f"{where}: GenMsgCycleTime missing or zero", 2)
        data_id = int(attrs["E2EDataID"].value)
        signals = {}
        for s in msg.signals:
            lo = s.minimum if s.minimum is not None else -math.inf
            hi = s.maximum if s.maximum is not None else math.inf
            signals[s.name] = SignalSpec(
                name=s.name,
                minimum=float(lo),
                maximum=float(hi),
                scale=float(s.scale),
                offset=float(s.offset),
                is_float_raw=bool(s.is_float),
                unit=s.unit or "",
                choices={int(k): str(v) for k, v in (s.choices or {}).items()},
            )
        return MessageSpec(
            name=msg.name,
            frame_id=msg.frame_id,
            dlc=msg.length,
            cycle_time_ms=int(cycle),
            data_id=data_id,
            data_ids=data_id_list(data_id),
            senders=tuple(msg.senders),
            receivers=tuple(sorted({r for s in msg.signals for r in s.receivers})),
            signals=signals,
            payload_signals=tuple(
                s.name for s in msg.signals if s.name not in (CRC_SIGNAL, COUNTER_SIGNAL)
            ),
            cantools_message=msg,
        )

    @property
    def channels(self) -> tuple:
        """The braked wheels this contract carries (``abs_common.channels``), from the
        WHEEL_SPEEDS message's WheelSpeed_* signals: 2 on the test cell, 4 on the car."""
        ch = getattr(self, "_channels", None)
        if ch is None:
            from .channels import channels_of

            ws = self.messages.get("WHEEL_SPEEDS")
            if ws is None:
                raise UserError(f"{self.path}: no message WHEEL_SPEEDS (the wheels' speeds name the channels)", 2)
            try:
                ch = channels_of([s.name for s in ws.cantools_message.signals])
            except ValueError as exc:
                raise UserError(f"{self.path}: {exc}", 2) from None
            self._channels = ch
        return ch

    def signal_message(self, signal: str, senders: str | None = None) -> str | None:
        """The message that carries ``signal`` (of a node ``senders``, if given), or None."""
        for m in self.messages.values():
            if signal in m.signals and (senders is None or senders in m.senders):
                return m.name
        return None

    def message(self, name: str) -> MessageSpec:
        try:
            return self.messages[name]
        except KeyError:
            raise UserError(f"{self.path}: no message named {name!r}", 2) from None

    def require(
        self,
        who: str,
        reads: dict[str, tuple[str, ...]] | None = None,
        writes: dict[str, tuple[str, ...]] | None = None,
        labels: dict[tuple[str, str], tuple[str, ...]] | None = None,
    ) -> None:
        """Check that this DBC holds what a node needs, when the node loads it: every
        message it reads with the signals it reads; every message it writes with exactly
        the payload signals it writes; the value-table entries it writes. One line
        (``UserError``, exit 2) names the first thing missing."""
        where = str(self.path)
        def present(name: str, sigs: Iterable[str], verb: str) -> MessageSpec:
            spec = self.messages.get(name)
            if spec is None:
                raise UserError(f"{where}: no message {name}, which {who} {verb}", 2)
            for sig in sigs:
                if sig not in spec.signals:
                    raise UserError(f"{where}: message {name} has no signal {sig}, which {who} {verb}", 2)
            return spec

        for name, sigs in (reads or {}).items():
            present(name, sigs, "reads")
        for name, sigs in (writes or {}).items():
            spec = present(name, sigs, "sends")
            extra = [x for x in spec.payload_signals if x not in sigs]
            if extra:
                raise UserError(f"{where}: message {name} has signal {extra[0]}, which {who} does not know how to fill", 2)
        for (name, sig), values in (labels or {}).items():
            table = set(self.message(name).signals[sig].choices.values())
            for v in values:
                if v not in table:
                    raise UserError(f"{where}: {name}.{sig} has no value {v!r} in its value table, which {who} sends", 2)

    def sensor_messages(self) -> tuple[str, ...]:
        """The sensor frames: what the plant sends and the controller receives, but for the
        lock-step clock (SIM_TIME), in the DBC's order."""
        return tuple(m.name for m in self.received_by("ABS") if "PLANT" in m.senders and m.name != CLOCK_MESSAGE)

    def by_name(self, per_id: dict[int, int]) -> dict[str, int]:
        """Counts per frame ID (frames sent, say) as counts per message name, in ID order
        (an ID the DBC does not name stays as hex)."""
        return {(self.by_id[i].name if i in self.by_id else hex(i)): n for i, n in sorted(per_id.items())}

    def sent_by(self, node: str) -> list[MessageSpec]:
        return [m for m in self.messages.values() if node in m.senders]

    def received_by(self, node: str) -> list[MessageSpec]:
        return [m for m in self.messages.values() if node in m.receivers]

    def choices(self, message: str, signal: str) -> dict[str, int]:
        """Value table of a signal as ``{name: value}``."""
        spec = self.message(message).signals[signal]
        return {v: k for k, v in spec.choices.items()}

    def choice_name(self, message: str, signal: str, value: int) -> str:
        return self.message(message).signals[signal].choices.get(int(value), str(value))


@lru_cache(maxsize=8)
def _load(path: str) -> Contract:
    return Contract(path)


def load_contract(path: str | os.PathLike[str] | None = None) -> Contract:
    """The contract of ``path`` (default: the project's DBC), parsed once per process."""
    return _load(str(shipped_path(path) if path is not None else default_dbc_path()))
