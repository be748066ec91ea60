"""Real-time options of the control loop: SCHED_FIFO, CPU affinity, the garbage
collector, locked memory. Each is applied where the OS permits; where it does not,
one warning names what was refused and the node runs on."""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
from dataclasses import dataclass, field
from typing import Any


log = logging.getLogger(__name__)

MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass
class RealtimeReport:
    granted: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)

    def line(self) -> str:
        parts = []
        if self.granted:
            parts.append("granted: " + ", ".join(self.granted))
        if self.refused:
            parts.append("refused: " + ", ".join(self.refused))
        return "; ".join(parts) or "none requested"


def apply(cfg: Any) -> RealtimeReport:
    """``cfg`` has ``sched_fifo``, ``priority``, ``cpu``, ``gc`` and ``lock_memory``
    (the ``realtime:`` section of either node's config)."""
    rep = RealtimeReport()
    if cfg.cpu is not None:
        try:
            os.sched_setaffinity(0, {cfg.cpu})
            rep.granted.append(f"cpu {cfg.cpu}")
        except (OSError, AttributeError) as exc:
            rep.refused.append(f"cpu {cfg.cpu} ({_why(exc)})")
    if cfg.sched_fifo:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.priority))
            rep.granted.append(f"SCHED_FIFO {cfg.priority}")
        except (OSError, AttributeError) as exc:
            rep.refused.append(f"SCHED_FIFO {cfg.priority} ({_why(exc)})")
    if cfg.lock_memory:
        err = _mlockall()
        if err is None:
            rep.granted.append("locked memory")
        else:
            rep.refused.append(f"locked memory ({err})")
    if cfg.gc == "freeze":
        gc.collect()
        gc.freeze()  # everything alive now is never scanned again; young garbage still collected
        rep.granted.append("gc frozen")
    elif cfg.gc == "disable":
        gc.collect()
        gc.freeze()
        gc.disable()
        rep.granted.append("gc disabled")
    if rep.refused:
        log.warning("real-time options refused, running on: %s", ", ".join(rep.refused))
    return rep


def _why(exc: BaseException) -> str:
    if isinstance(exc, PermissionError) or getattr(exc, "errno", None) == 1:
        return "not permitted"
    return str(exc).split(":")[0] or type(exc).__name__


def _mlockall() -> str | None:
    name = ctypes.util.find_library("c")
    if not name:
        return "no libc"
    libc = ctypes.CDLL(name, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        errno = ctypes.get_errno()
        return "not permitted" if errno in (1, 12) else os.strerror(errno)
    return None
