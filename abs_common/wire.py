"""The wire contract at run time: protected encoding and checked decoding.

``Encoder`` turns ``{signal: value}`` into a ``can.Message`` with the alive
counter and the E2E CRC filled in; values are clamped to the DBC range (a
NaN is refused), so no frame ever leaves with a value outside its limits.

``Parser`` follows openpilot's CANParser: every received frame goes through
the checks (known ID, DLC, CRC, alive counter); a frame that fails one never
updates the values. Each message keeps its own state: the last good values,
the time they arrived, a leaky fail count for counter and CRC errors and
statistics. Validity is asked with the time passed in (``now_ns``); nothing
here reads a clock.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import can
from cantools.database.utils import create_encode_decode_formats

from .dbc import COUNTER_SIGNAL, CRC_SIGNAL, Contract, MessageSpec
from .e2e import Profile2

DEFAULT_TIMEOUT_CYCLES = 3
DEFAULT_MAX_FAIL = 5  # openpilot's MAX_BAD_COUNTER
DEFAULT_MAX_DELTA_COUNTER = 1  # any skipped counter value is a jump


_MISSING = object()


class EncodeError(ValueError):
    """A signal value cannot be encoded (unknown name, missing, or not a number)."""


class Codec:
    """Encode and decode one message with cantools' own compiled bit layout.

    ``cantools.database.utils.create_encode_decode_formats`` gives the bitstruct
    formats cantools itself packs with; this class calls them directly and does
    the linear scaling (cantools' rounding: ``round((value - offset) / scale)``),
    which skips cantools' per-call bookkeeping: about 1 us instead of 4 to 7 us
    per frame on the control cycle's hot path. A test checks that it gives
    cantools' bytes and values for every message. Big-endian or multiplexed
    messages use cantools' own encode and decode.
    """

    __slots__ = ("msg", "length", "fmt", "signals", "fast")

    def __init__(self, msg) -> None:  # noqa: ANN001 - a cantools Message
        self.msg = msg
        self.length = msg.length
        self.fast = all(s.byte_order == "little_endian" and not s.is_float for s in msg.signals) and not msg.is_multiplexed()
        self.fmt = create_encode_decode_formats(msg.signals, msg.length).little_endian if self.fast else None
        self.signals = tuple((s.name, float(s.scale), float(s.offset), s.scale == 1 and s.offset == 0) for s in msg.signals)

    def encode_raw(self, raw: dict[str, int]) -> bytes:
        if not self.fast:
            return self.msg.encode(raw, scaling=False, padding=False, strict=False)
        return int.from_bytes(self.fmt.pack(raw), "little").to_bytes(self.length, "big")

    def decode(self, data: bytes | bytearray) -> dict[str, float]:
        """Scaled values (choices not applied); ``data`` must have the message's length."""
        if not self.fast:
            return self.msg.decode(bytes(data), decode_choices=False, scaling=True)
        raw = self.fmt.unpack(bytes(data)[::-1])
        return {n: (raw[n] if ident else raw[n] * sc + off) for n, sc, off, ident in self.signals}


class Encoder:
    """Protected encoder for the messages one node sends."""

    def __init__(self, contract: Contract, names: Iterable[str], e2e: Profile2 | None = None) -> None:
        self.contract = contract
        self.e2e = e2e or Profile2()
        self._specs = {n: contract.message(n) for n in names}
        self._counters = {n: 0 for n in self._specs}
        self._codecs = {n: Codec(spec.cantools_message) for n, spec in self._specs.items()}
        self._limits = {
            n: tuple(
                (
                    s,
                    spec.signals[s].minimum,
                    spec.signals[s].maximum,
                    {label: value for value, label in spec.signals[s].choices.items()},
                    spec.signals[s].scale,
                    spec.signals[s].offset,
                )
                for s in spec.payload_signals
            )
            for n, spec in self._specs.items()
        }
        self.sent = {n: 0 for n in self._specs}

    def names(self) -> list[str]:
        return list(self._specs)

    def reset_counters(self) -> None:
        for n in self._counters:
            self._counters[n] = 0

    def payload(self, name: str, signals: Mapping[str, Any], counter: int | None = None) -> bytearray:
        """Encoded and protected payload of ``name``; advances its alive counter.
        ``counter`` forces the alive counter value (fault injection)."""
        spec = self._specs[name]
        values: dict[str, Any] = {}
        for sig, lo, hi, labels, scale, offset in self._limits[name]:
            v = signals.get(sig, _MISSING)
            t = type(v)
            if t is not float and t is not int:
                v = self._coerce(name, sig, v, labels)
            if v != v:
                raise EncodeError(f"{name}.{sig}: NaN")
            if v < lo:
                v = lo
            elif v > hi:
                v = hi
            values[sig] = round((v - offset) / scale)  # cantools' scaled-to-raw rounding
        if len(signals) != len(values):
            unknown = sorted(s for s in signals if s not in values)
            raise EncodeError(f"{name}: unknown signal(s) {', '.join(unknown)}")
        own = self._counters[name]
        counter = own if counter is None else counter & 0x0F
        values[COUNTER_SIGNAL] = counter
        values[CRC_SIGNAL] = 0
        buf = bytearray(self._codecs[name].encode_raw(values))
        self.e2e.protect(buf, spec.data_ids)
        self._counters[name] = (own + 1) & 0x0F
        self.sent[name] += 1
        return buf

    @staticmethod
    def _coerce(name: str, sig: str, v: Any, labels: dict[str, int]) -> float:
        if v is _MISSING:
            raise EncodeError(f"{name}: signal {sig} missing")
        if isinstance(v, str):
            if v not in labels:
                raise EncodeError(f"{name}.{sig}: {v!r} is not in its value table")
            return labels[v]
        try:
            return float(v)
        except (TypeError, ValueError):
            raise EncodeError(f"{name}.{sig}: {v!r} is not a number") from None

    def encode(
        self, name: str, signals: Mapping[str, Any], timestamp: float = 0.0, counter: int | None = None
    ) -> can.Message:
        spec = self._specs[name]
        return can.Message(
            timestamp=timestamp,
            arbitration_id=spec.frame_id,
            is_extended_id=False,
            dlc=spec.dlc,
            data=self.payload(name, signals, counter),
        )

    def counter(self, name: str) -> int:
        """The alive counter the next frame of ``name`` will carry."""
        return self._counters[name]

    def set_counter(self, name: str, value: int) -> None:
        self._counters[name] = value & 0x0F


@dataclass
class RxStats:
    ok: int = 0
    crc_errors: int = 0
    counter_repeats: int = 0
    counter_jumps: int = 0
    dlc_errors: int = 0
    lost_frames: int = 0  # estimated from accepted counter gaps
    timeouts: int = 0  # transitions valid -> timed out, counted by ``valid``

    @property
    def rejected(self) -> int:
        return self.crc_errors + self.counter_repeats + self.counter_jumps + self.dlc_errors


class Reject(enum.Enum):
    """Why the last frame of a message was refused (what a fault code is chosen by)."""

    DLC = "DLC"
    CRC = "CRC"
    COUNTER = "counter"  # a repeat, a jump, or no count-up while resynchronising


@dataclass
class RxState:
    """Per-message state of the parser."""

    spec: MessageSpec
    timeout_ns: int
    codec: Codec | None = None
    values: dict[str, float] = field(default_factory=dict)
    last_ok_ns: int | None = None
    last_rx_ns: int | None = None
    counter: int | None = None
    fail_count: int = 0
    updates: int = 0
    stats: RxStats = field(default_factory=RxStats)
    last_error: str = ""  # what was wrong with the last refused frame, in words
    last_reject: Reject | None = None
    sync_left: int = 0
    _timed_out: bool = True

    def age_ns(self, now_ns: int) -> int | None:
        return None if self.last_ok_ns is None else now_ns - self.last_ok_ns


@dataclass
class BusStats:
    frames: int = 0
    unknown_id: int = 0
    not_subscribed: int = 0
    error_frames: int = 0
    remote_frames: int = 0
    fd_or_extended: int = 0


# Result codes of Parser.feed (strings keep logs and tests readable)
OK = "ok"
IGNORED = "ignored"
UNKNOWN = "unknown_id"
ERROR_FRAME = "error_frame"
REMOTE_FRAME = "remote_frame"
BAD_DLC = "dlc"
BAD_CRC = "crc"
COUNTER_REPEAT = "counter_repeat"
COUNTER_JUMP = "counter_jump"
RESYNC = "resync"
SYNC_FRAMES = 2  # frames counting up by one needed after a timeout before values are used
FOREIGN = "fd_or_extended"


class Parser:
    """Checked decoder and validity tracker for the messages one node receives.

    ``timeout_cycles``: a message is invalid when no good frame came for more
    than this many of its cycle times. ``cycle_ms`` overrides the DBC cycle
    time per message (e.g. for a 15 ms control period). ``max_fail``: the
    leaky fail count (+1 per CRC or counter failure, -1 per good frame) at
    which the message is invalid. ``max_delta_counter``: the largest counter
    step still accepted (AUTOSAR's MaxDeltaCounter; 1 means no frame may be
    lost).
    """

    def __init__(
        self,
        contract: Contract,
        names: Iterable[str],
        *,
        timeout_cycles: float = DEFAULT_TIMEOUT_CYCLES,
        cycle_ms: Mapping[str, float] | None = None,
        max_fail: int = DEFAULT_MAX_FAIL,
        max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER,
        check_crc: bool = True,
        check_counter: bool = True,
        e2e: Profile2 | None = None,
    ) -> None:
        if timeout_cycles <= 0:
            raise ValueError("timeout_cycles must be > 0")
        if not 1 <= max_delta_counter <= 14:
            raise ValueError("max_delta_counter must be within 1..14")
        self.contract = contract
        self.e2e = e2e or Profile2()
        self.max_fail = max_fail
        self.max_delta_counter = max_delta_counter
        self.check_crc = check_crc
        self.check_counter = check_counter
        self.timeout_cycles = timeout_cycles
        cycle_ms = dict(cycle_ms or {})
        self.states: dict[str, RxState] = {}
        self._by_id: dict[int, RxState] = {}
        for n in names:
            spec = contract.message(n)
            cyc = float(cycle_ms.get(n, spec.cycle_time_ms))
            st = RxState(spec=spec, timeout_ns=int(round(timeout_cycles * cyc * 1e6)), codec=Codec(spec.cantools_message))
            self.states[n] = st
            self._by_id[spec.frame_id] = st
        self.known_ids = set(contract.by_id)
        self.bus = BusStats()

    # -- feeding -----------------------------------------------------------
    def feed(self, msg: can.Message, now_ns: int) -> str:
        """Check one received frame; on success store its values. Returns a result code."""
        self.bus.frames += 1
        if msg.is_error_frame:
            self.bus.error_frames += 1
            return ERROR_FRAME
        if msg.is_remote_frame:
            self.bus.remote_frames += 1
            return REMOTE_FRAME
        st = self._by_id.get(msg.arbitration_id)
        if st is None or msg.is_extended_id or msg.is_fd:
            if msg.is_extended_id or msg.is_fd:
                self.bus.fd_or_extended += 1
                return FOREIGN
            if msg.arbitration_id in self.known_ids:
                self.bus.not_subscribed += 1
                return IGNORED
            self.bus.unknown_id += 1
            return UNKNOWN
        return self.feed_data(st, msg.data, now_ns)

    def feed_data(self, st: RxState, data: bytes | bytearray, now_ns: int) -> str:
        st.last_rx_ns = now_ns
        spec = st.spec
        if len(data) != spec.dlc:
            st.stats.dlc_errors += 1
            st.last_error = f"DLC {len(data)} instead of {spec.dlc}"
            st.last_reject = Reject.DLC
            return BAD_DLC
        if self.check_crc and not self.e2e.check(data, spec.data_ids):
            st.stats.crc_errors += 1
            st.fail_count = min(st.fail_count + 1, self.max_fail)
            st.last_error = "CRC"
            st.last_reject = Reject.CRC
            return BAD_CRC
        if self.check_counter:
            c = data[1] & 0x0F
            last = st.counter
            if last is None or st.last_ok_ns is None or now_ns - st.last_ok_ns > st.timeout_ns:
                # (re)synchronisation, as AUTOSAR's SyncCounter: after a timeout the values
                # are used again only once SYNC_FRAMES frames in a row have counted up by one
                if st.sync_left == 0 or last is None:
                    st.sync_left = SYNC_FRAMES if st.last_ok_ns is not None else 0
                    if st.sync_left:
                        st.counter = c
                        return RESYNC
                elif (c - last) & 0x0F == 1:
                    st.counter = c
                    st.sync_left -= 1
                    if st.sync_left:
                        return RESYNC
                else:
                    st.counter = c
                    st.sync_left = SYNC_FRAMES
                    st.stats.counter_jumps += 1
                    st.last_error = "counter not counting while resynchronising"
                    st.last_reject = Reject.COUNTER
                    return COUNTER_JUMP
            else:
                delta = (c - last) & 0x0F
                if delta == 0:
                    st.stats.counter_repeats += 1
                    st.fail_count = min(st.fail_count + 1, self.max_fail)
                    st.last_error = "counter repeated"
                    st.last_reject = Reject.COUNTER
                    return COUNTER_REPEAT
                if delta > self.max_delta_counter:
                    st.stats.counter_jumps += 1
                    st.fail_count = min(st.fail_count + 1, self.max_fail)
                    st.counter = c  # resynchronise: the next frame continues from here
                    st.last_error = f"counter jumped by {delta}"
                    st.last_reject = Reject.COUNTER
                    return COUNTER_JUMP
                st.stats.lost_frames += delta - 1
            st.counter = c
        try:
            st.values = st.codec.decode(data)
        except Exception:  # pragma: no cover - DLC is checked above; defensive
            st.stats.dlc_errors += 1
            st.last_error = "undecodable"
            st.last_reject = Reject.DLC
            return BAD_DLC
        if st.fail_count:
            st.fail_count -= 1
        st.last_ok_ns = now_ns
        st.updates += 1
        st.stats.ok += 1
        st._timed_out = False
        return OK

    # -- queries -----------------------------------------------------------
    def state(self, name: str) -> RxState:
        return self.states[name]

    def valid(self, name: str, now_ns: int) -> bool:
        """Received, not timed out at ``now_ns``, and leaky fail count below ``max_fail``."""
        st = self.states[name]
        if st.last_ok_ns is None:
            return False
        if now_ns - st.last_ok_ns > st.timeout_ns:
            if not st._timed_out:
                st._timed_out = True
                st.stats.timeouts += 1
            return False
        return st.fail_count < self.max_fail

    def all_valid(self, names: Iterable[str], now_ns: int) -> bool:
        return all(self.valid(n, now_ns) for n in names)

    def values(self, name: str) -> dict[str, float]:
        return self.states[name].values

    def rejected(self) -> int:
        return sum(st.stats.rejected for st in self.states.values())

    def resync(self) -> None:
        """Forget alive counters (e.g. after a bus-off restart); values and timestamps stay."""
        for st in self.states.values():
            st.counter = None
            st.sync_left = 0
            st.fail_count = 0

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"bus": dict(vars(self.bus))}
        for n, st in self.states.items():
            out[n] = dict(vars(st.stats))
            out[n]["fail_count"] = st.fail_count
        return out
