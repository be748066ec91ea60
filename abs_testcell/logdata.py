"""Reading a CAN log (any python-can format) into decoded time series.

The report, the replay and the plots all start here, so what a run shows is
always computed from the log it recorded. Frames are decoded with the DBC;
a frame whose DLC or E2E CRC is wrong is counted and left out of the series;
unknown IDs, error and remote frames are counted. A truncated or corrupt log
stops the reading with a count of what was read, never a traceback.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import can
import numpy as np

from abs_common.dbc import Contract, load_contract
from abs_common.e2e import Profile2
from abs_common.errors import UserError

log = logging.getLogger(__name__)

LOG_SUFFIXES = (".asc", ".blf", ".log", ".trc", ".csv", ".mf4", ".db")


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
    read_error: str = ""


@dataclass
class LogData:
    path: str
    series: dict[str, Series] = field(default_factory=dict)
    stats: LogStats = field(default_factory=LogStats)

    def has(self, name: str) -> bool:
        return name in self.series and len(self.series[name]) > 0

    def __getitem__(self, name: str) -> Series:
        try:
            return self.series[name]
        except KeyError:
            raise UserError(f"{self.path}: no {name} frames in the log", 1) from None


def iter_log(path: str | Path, stats: LogStats | None = None) -> Iterator[can.Message]:
    """Messages of a log file; a read error ends the iteration and is noted in ``stats``."""
    p = Path(path)
    if not p.exists():
        raise UserError(f"{p}: log file not found", 2)
    try:
        reader = can.LogReader(str(p))
    except ValueError as exc:
        raise UserError(f"{p}: {exc}", 2) from None
    except ImportError as exc:
        raise UserError(f"{p}: this format needs an optional package: {exc}", 2) from None
    except Exception as exc:  # unreadable header and the like
        raise UserError(f"{p}: cannot read log: {exc}", 1) from None
    it = iter(reader)
    try:
        while True:
            try:
                msg = next(it)
            except StopIteration:
                break
            except Exception as exc:  # truncated or corrupt data: stop with what was read
                if stats is not None:
                    stats.read_error = f"{type(exc).__name__}: {exc}".strip()[:200]
                log.warning("%s: stopped reading: %s", p, exc)
                break
            yield msg
    finally:
        try:
            reader.stop()
        except Exception:  # noqa: BLE001 - closing a broken file
            pass


def read_log(path: str | Path, contract: Contract | None = None, check_crc: bool = True) -> LogData:
    contract = contract or load_contract()
    e2e = Profile2()
    data = LogData(str(path))
    st = data.stats
    rows: dict[str, tuple[list[float], list[dict]]] = {}
    last_t = -np.inf
    for msg in iter_log(path, st):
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
        try:
            values = spec.cantools_message.decode(bytes(msg.data), decode_choices=False, scaling=True)
        except Exception:  # noqa: BLE001 - undecodable payload
            st.bad_dlc += 1
            continue
        st.decoded += 1
        ts, vs = rows.setdefault(spec.name, ([], []))
        ts.append(msg.timestamp)
        vs.append(values)
    for name, (ts, vs) in rows.items():
        keys = vs[0].keys()
        data.series[name] = Series(
            t=np.asarray(ts, dtype=float),
            sig={k: np.asarray([v[k] for v in vs], dtype=float) for k in keys},
        )
    if st.frames == 0:
        raise UserError(f"{path}: the log holds no frames", 1)
    return data
