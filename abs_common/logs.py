"""Reading a CAN log (any python-can format) into decoded time series.

The report, the replay and the plots all start here, so what a run shows is
always computed from the log it recorded. Frames are decoded with the DBC;
a frame whose DLC or E2E CRC is wrong is counted and left out of the series;
unknown IDs, error and remote frames are counted. A truncated or corrupt log
stops the reading with a count of what was read, never a traceback.
"""

from __future__ import annotations

import gzip
import io
import logging
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import can
import numpy as np

from .candump import error_line
from .dbc import Contract, load_contract
from .e2e import Profile2
from .errors import UserError
from .wire import Codec

log = logging.getLogger(__name__)

LOG_SUFFIXES = (".asc", ".blf", ".log", ".trc", ".csv", ".mf4", ".db")
LOCKSTEP_EPOCH_S = 946_684_800.0  # 2000-01-01T00:00:00Z: simulation time 0 in every lock-step log
LOCKSTEP_STEP_S = 1e-5  # lock-step logs: 10 us between the frames of one cycle, in their order


@dataclass
class Series:
    """One message's decoded frames: times (s) and one array per signal."""

    t: np.ndarray
    sig: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.t)

    def get(self, name: str) -> np.ndarray:
        return self.sig[name]


@dataclass
class LogStats:
    frames: int = 0
    decoded: int = 0
    unknown_id: int = 0
    bad_dlc: int = 0
    bad_crc: int = 0
    error_frames: int = 0
    remote_frames: int = 0
    time_backwards: int = 0
    corrupt_lines: int = 0
    read_error: str = ""


@dataclass
class LogData:
    """Decoded series of a log. Their times are seconds from the log's origin: in a
    lock-step log (it holds SIM_TIME) simulation time, i.e. the timestamp minus
    ``LOCKSTEP_EPOCH_S``; in a real-time log the time since its first frame.
    ``origin`` is that instant as a timestamp of the log."""

    path: str
    series: dict[str, Series] = field(default_factory=dict)
    stats: LogStats = field(default_factory=LogStats)
    origin: float = 0.0
    contract: Contract | None = None  # the DBC the frames were decoded with

    def series_of(self, signal: str) -> Series | None:
        """The series of the message that carries ``signal`` on this log's contract (the
        car's four channels spread some signals over more messages), or None."""
        if self.contract is None:
            return None
        name = self.contract.signal_message(signal)
        s = self.series.get(name) if name else None
        return s if s is not None and len(s) else None

    def has(self, name: str) -> bool:
        return name in self.series and len(self.series[name]) > 0

    def __getitem__(self, name: str) -> Series:
        try:
            return self.series[name]
        except KeyError:
            raise UserError(f"{self.path}: no {name} frames in the log", 1) from None


# The text formats whose python-can readers stop at the first bad line; their bad lines
# are skipped and counted (python-can's ASC and TRC readers skip them themselves).
_TEXT = (".log", ".csv")


def _suffix(p: Path) -> tuple[str, bool]:
    sfx = p.suffixes
    gz = bool(sfx) and sfx[-1].lower() == ".gz"
    return ((sfx[-2] if gz and len(sfx) > 1 else (sfx[-1] if sfx else "")).lower(), gz)


def _read_lines(p: Path, gz: bool, stats: LogStats | None) -> list[str]:
    opener = gzip.open if gz else open
    lines: list[str] = []
    try:
        with opener(p, "rt", encoding="utf-8", errors="replace") as fh:  # type: ignore[operator]
            for line in fh:
                lines.append(line)
    except (EOFError, OSError, zlib.error) as exc:  # a compressed file cut short
        if stats is not None:
            stats.read_error = f"{type(exc).__name__}: {exc}".strip()[:200]
    return lines


class _ResilientText:
    """python-can's reader for a line-based format, restarted after each unreadable line
    (its generator ends at the first exception): clean logs cost nothing extra."""

    def __init__(self, lines: list[str], kind: str, stats: LogStats | None) -> None:
        self.kind, self.stats = kind, stats
        self.header = lines[0] if kind == ".csv" and lines and lines[0].startswith("timestamp") else None
        body = lines[1:] if self.header is not None else lines
        # one frame per non-empty line in both formats, so a failing frame names its line
        self.lines = [ln if ln.endswith("\n") else ln + "\n" for ln in body if ln.strip()]
        self.pos = 0
        self.file = None

    def _reader(self, start: int) -> Any:
        text = io.StringIO(("" if self.header is None else self.header) + "".join(self.lines[start:]))
        self.file = text
        return can.io.CanutilsLogReader(text) if self.kind == ".log" else can.io.CSVReader(text)

    def __iter__(self) -> Iterator[can.Message]:
        start = 0
        while start < len(self.lines):
            n = 0
            try:
                for msg in self._reader(start):
                    n += 1
                    self.pos = start + n
                    if self.kind == ".log" and (msg.is_error_frame or msg.is_extended_id):
                        # an error frame, which python-can's reader mangles: read it as candump wrote it
                        msg = error_line(self.lines[start + n - 1]) or msg
                    yield msg
                return
            except Exception:  # noqa: BLE001 - the line at start + n cannot be read
                if self.stats is not None:
                    self.stats.corrupt_lines += 1
                start = start + n + 1
                self.pos = start

    def fraction(self) -> float:
        return self.pos / max(1, len(self.lines))

    def stop(self) -> None:
        pass


class LogSource:
    """The messages of a log file, with the share of the file read so far (``fraction``).

    A read error ends the iteration and is noted in ``stats``; the text formats skip
    (and count) unreadable lines."""

    def __init__(self, path: str | Path, stats: LogStats | None = None) -> None:
        p = Path(path)
        if not p.exists():
            raise UserError(f"{p}: log file not found", 2)
        self.path, self.stats = p, stats
        kind, gz = _suffix(p)
        self._text: _ResilientText | None = None
        try:
            if kind in _TEXT:
                self._text = self.reader = _ResilientText(_read_lines(p, gz, stats), kind, stats)
            else:
                self._size = max(1, p.stat().st_size)
                self.reader = can.LogReader(str(p))
        except ValueError as exc:
            raise UserError(f"{p}: {exc}", 2) from None
        except ImportError as exc:
            raise UserError(f"{p}: this format needs an optional package: {exc}", 2) from None
        except Exception as exc:  # unreadable header and the like
            raise UserError(f"{p}: cannot read log: {exc}", 1) from None

    def fraction(self) -> float | None:
        if self._text is not None:
            return self._text.fraction()
        f = getattr(self.reader, "file", None)
        try:
            return min(1.0, f.tell() / self._size) if f is not None else None
        except (OSError, ValueError, AttributeError):
            return None

    def __iter__(self) -> Iterator[can.Message]:
        it = iter(self.reader)
        try:
            while True:
                try:
                    msg = next(it)
                except StopIteration:
                    break
                except Exception as exc:  # truncated or corrupt data: stop with what was read
                    if self.stats is not None:
                        self.stats.read_error = f"{type(exc).__name__}: {exc}".strip()[:200]
                    log.warning("%s: stopped reading: %s", self.path, exc)
                    break
                yield msg
        finally:
            try:
                self.reader.stop()
            except Exception:  # noqa: BLE001 - closing a broken file
                pass


def iter_log(path: str | Path, stats: LogStats | None = None) -> Iterator[can.Message]:
    """Messages of a log file (see ``LogSource``)."""
    return iter(LogSource(path, stats))


def guess_contract(path: str | Path, frames: int = 2000) -> Contract:
    """The shipped contract a log's frames follow: of the shipped DBCs, the one whose
    wheel-speed frame (the cycle's trigger) the log's first ``frames`` frames carry with its
    length; the project's default where none is found (its checks then say what is wrong)."""
    from .dbc import data_dir

    seen: dict[int, int] = {}
    try:
        for k, msg in enumerate(iter_log(path, None)):
            if k >= frames:
                break
            if not msg.is_error_frame and not msg.is_extended_id:
                seen.setdefault(msg.arbitration_id, len(msg.data))
    except UserError:
        return load_contract()
    best = load_contract()
    for dbc in sorted(data_dir("dbc").glob("*.dbc")):
        c = load_contract(dbc)
        ws = c.messages.get("WHEEL_SPEEDS")
        if ws is not None and seen.get(ws.frame_id) == ws.dlc:
            best_ws = best.messages.get("WHEEL_SPEEDS")
            if best_ws is None or seen.get(best_ws.frame_id) != best_ws.dlc:
                best = c
    return best


def read_log(path: str | Path, contract: Contract | None = None, check_crc: bool = True) -> LogData:
    data = LogData(str(path))
    return read_messages(iter_log(path, data.stats), str(path), contract, check_crc, data)


def read_messages(
    messages: Iterable[can.Message],
    name: str,
    contract: Contract | None = None,
    check_crc: bool = True,
    data: LogData | None = None,
) -> LogData:
    """Decode frames (from a log or memory) into per-message series."""
    contract = contract or load_contract()
    e2e = Profile2()
    data = data or LogData(name)
    data.contract = contract
    st = data.stats
    rows: dict[str, tuple[list[float], list[dict]]] = {}
    last_t = -np.inf
    codecs = {}
    for msg in messages:
        st.frames += 1
        if msg.is_error_frame:
            st.error_frames += 1
            continue
        if msg.is_remote_frame:
            st.remote_frames += 1
            continue
        spec = contract.by_id.get(msg.arbitration_id)
        if spec is None or msg.is_extended_id:
            st.unknown_id += 1
            continue
        if len(msg.data) != spec.dlc:
            st.bad_dlc += 1
            continue
        if check_crc and not e2e.check(msg.data, spec.data_ids):
            st.bad_crc += 1
            continue
        if msg.timestamp < last_t:
            st.time_backwards += 1
        last_t = max(last_t, msg.timestamp)
        codec = codecs.get(spec.name)
        if codec is None:
            codec = codecs[spec.name] = Codec(spec.cantools_message)
        values = codec.decode(msg.data)
        st.decoded += 1
        ts, vs = rows.setdefault(spec.name, ([], []))
        ts.append(msg.timestamp)
        vs.append(values)
    first = min((ts[0] for ts, _ in rows.values()), default=0.0)
    if "SIM_TIME" in rows:  # lock-step: from the epoch (logs written before it was fixed start at 0)
        data.origin = LOCKSTEP_EPOCH_S if first >= LOCKSTEP_EPOCH_S - 1.0 else 0.0
    else:
        data.origin = first
    for name, (ts, vs) in rows.items():
        keys = vs[0].keys()
        data.series[name] = Series(
            # (to the microsecond the logs carry: a difference to the epoch is not exact in floats)
            t=np.round(np.asarray(ts, dtype=float) - data.origin, 6),
            sig={k: np.asarray([v[k] for v in vs], dtype=float) for k in keys},
        )
    if st.frames == 0:
        raise UserError(f"{name}: the log holds no frames", 1)
    return data
