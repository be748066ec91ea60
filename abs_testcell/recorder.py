"""Recording every frame on the bus into a python-can log file.

The default format is can-utils' candump log (``.log``): plain text, readable
with ``canplayer`` and every python-can tool, so two lock-step runs of one
scenario give byte-identical files. Any other suffix python-can writes
(``.blf``, ``.asc``, ``.trc``, ``.csv``, ``.mf4``, ``.gz``-compressed
variants) works too.

Receiving never waits on writing: ``BusRecorder`` takes frames off the socket
on one thread (with a large socket receive buffer, so that frames wait in the
kernel while the process is not scheduled) into an unbounded queue, and a
second thread stamps and writes them. At the end it drains the socket until
the bus has been quiet, then the queue, so that every frame the nodes sent is
in the file. Whether that worked is not assumed: every run checks its own log
afterwards (``abs_testcell.verdict``).

Lock-step time: the frames are stamped with simulation time from the fixed
epoch ``LOCKSTEP_EPOCH_S`` (2000-01-01 00:00:00 UTC), taken from the SIM_TIME
frame that closes each cycle: the plant's frames of cycle k (a bus error frame
first) get epoch + t_k + i * 10 us in arrival order; the controller's answer
follows, continuing the count, in the controller's send order (its messages in
DBC order, VALVE_CMD and its authenticator last). Loopback delivery is per CPU,
so under load a controller frame can reach the recorder after one the
controller sent later, or after the next cycle's first plant frames (both seen
in CI): the answer is held until the next SIM_TIME and put in that order, so
logs stay byte-reproducible; and an answer can reach the recorder before the SIM_TIME it
answers (also seen in CI): one answer is written per SIM_TIME, a second waits for the
next. Every tool (log2asc, asammdf, CANoe) shows a sane
date. In real time the receive timestamps are kept, in arrival order.
"""

from __future__ import annotations

import collections
import gzip
import logging
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import can

from abs_common.bus import set_receive_buffer
from abs_common.dbc import Contract
from abs_common.errors import UserError

from abs_common.candump import CandumpWriter
from abs_common.logs import LOCKSTEP_EPOCH_S
from abs_common.logs import LOCKSTEP_STEP_S as STEP

log = logging.getLogger(__name__)

RECORDER_RCVBUF = 32 << 20  # bytes: frames wait in the kernel while the recorder is not scheduled (udp_multicast, one unread socket: 8 MiB held 20 164 of a 60 000-frame burst, 32 MiB all of it; a flood test lost 63 frames at 8 MiB)
QUIET_S = 0.25  # the bus is drained once no frame came for this long after the nodes ended

# what python-can writes, by suffix (with or without .gz where python-can compresses)
FORMATS = ("log", "asc", "blf", "trc", "csv", "mf4", "log.gz", "asc.gz", "csv.gz", "trc.gz")


@dataclass
class Progress:
    sim_time: float = 0.0
    speed: float = 0.0
    abs_state: str = "-"
    frames: int = 0


def check_format(fmt: str) -> str:
    """The log suffix without its dot, or a one-line usage error naming the known ones."""
    f = fmt.strip().lstrip(".").lower()
    if f not in FORMATS:
        raise UserError(f"--log-format {fmt!r}: expected one of {', '.join(FORMATS)}")
    return f


class _MF4Writer(can.io.MF4Writer):
    """python-can's MF4 writer takes the wall clock at creation as the measurement
    start and stores times relative to it: a lock-step log (times from the epoch) would
    show about -8e8 s in asammdf. With ``start_s`` the header says the log's own start."""

    def __init__(self, path: str, start_s: float | None) -> None:
        super().__init__(path)
        if start_s is not None:
            self._mdf.header.start_time = datetime.fromtimestamp(start_s, timezone.utc)
            self._start_time = self.last_timestamp = start_s


class _ASCWriter(can.io.ASCWriter):
    """python-can's ASC writer dates the header with the wall clock at creation; with
    ``start_s`` it carries the log's own start, so lock-step ASC logs are reproducible.
    (Local time, as python-can writes and reads the "Begin Triggerblock" date.)"""

    def __init__(self, path: str, start_s: float | None) -> None:
        super().__init__(path)
        if start_s is not None and self.file.seekable():
            self.file.seek(0)
            self.file.truncate()
            date = self._format_header_datetime(datetime.fromtimestamp(start_s))
            self.file.write(f"date {date}\nbase hex  timestamps absolute\ninternal events logged\n")


def open_writer(path: str, start_s: float | None = None) -> can.Listener:
    """python-can's writer for the file's suffix; candump logs (``.log``, ``.log.gz``)
    through ``CandumpWriter``, which keeps error frames whole. ``start_s``: the log's
    start time (lock-step: the epoch), for the formats whose header carries one."""
    p = Path(path)
    sfx = [s.lower() for s in p.suffixes[-2:]]
    try:
        if sfx[-1:] == [".log"]:
            return CandumpWriter(path)
        if sfx == [".log", ".gz"]:
            return CandumpWriter(gzip.open(path, "wt", encoding="utf-8"))
        if sfx[-1:] == [".mf4"]:
            return _MF4Writer(path, start_s)
        if sfx[-1:] == [".asc"]:
            return _ASCWriter(path, start_s)
        return can.Logger(path)
    except ValueError as exc:  # python-can: unknown suffix
        raise UserError(f"{path}: {exc}") from None
    except ImportError as exc:
        raise UserError(f"{path}: this format needs an optional package: {exc}") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot write: {exc.strerror or exc}", 1) from None


class Recorder(can.Listener):
    """Stamps frames (lock-step: simulation time from SIM_TIME) and writes them, in the
    order given. Not thread-safe by itself: one caller at a time (``BusRecorder``'s
    writer thread, or the in-process lock-step)."""

    def __init__(self, path: str | Path, contract: Contract, lockstep: bool) -> None:
        self.path = str(path)
        self.lockstep = lockstep
        self.writer = open_writer(self.path, LOCKSTEP_EPOCH_S if lockstep else None)
        self.contract = contract
        self.sim = contract.message("SIM_TIME")
        self.truth = contract.message("PLANT_TRUTH")
        self.pstate = contract.message("PLANT_STATE")
        self.status = contract.message("ABS_STATUS")
        self.states = self.status.signals["State"].choices
        # the controller's send order within a cycle's answer: its messages in DBC order,
        # the command (and its authenticator) last, as AbsNode._frames builds it
        abs_msgs = contract.sent_by("ABS")
        self.answer_rank = {m.frame_id: (m.name.startswith("VALVE_CMD"), i) for i, m in enumerate(abs_msgs)}
        self.buf: list[can.Message] = []  # the plant's frames since the last SIM_TIME
        self.answer: list[can.Message] = []  # the controller's frames since the last SIM_TIME
        self.cur_t = LOCKSTEP_EPOCH_S
        self.idx = 0
        self.progress = Progress()
        self.closed = False

    def _write(self, msg: can.Message, t: float | None = None) -> None:
        if t is not None:
            msg = can.Message(
                timestamp=round(t, 6),
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                dlc=msg.dlc,
                data=msg.data,
                channel=msg.channel,
            )
        self.writer.on_message_received(msg)
        self.progress.frames += 1

    def _watch(self, msg: can.Message) -> None:
        try:
            if msg.arbitration_id == self.truth.frame_id and len(msg.data) == self.truth.dlc:
                d = self.truth.cantools_message.decode(msg.data, decode_choices=False)
                self.progress.speed = float(d["VehSpeedTrue"])
            elif msg.arbitration_id == self.pstate.frame_id and len(msg.data) == self.pstate.dlc:
                d = self.pstate.cantools_message.decode(msg.data, decode_choices=False)
                self.progress.sim_time = float(d["SimTime"])
            elif msg.arbitration_id == self.status.frame_id and len(msg.data) == self.status.dlc:
                d = self.status.cantools_message.decode(msg.data, decode_choices=False)
                self.progress.abs_state = self.states.get(int(d["State"]), "?")
        except Exception:  # noqa: BLE001 - progress is best effort; the log keeps the frame
            pass

    def on_message_received(self, msg: can.Message) -> None:
        if self.closed:
            return
        self._watch(msg)
        if not self.lockstep:
            self._write(msg)
            return
        if msg.arbitration_id == self.sim.frame_id and len(msg.data) == self.sim.dlc and not msg.is_error_frame:
            t_k = LOCKSTEP_EPOCH_S + int(self.sim.cantools_message.decode(msg.data, decode_choices=False)["SimTimeUs"]) / 1e6
            self._write_answer(first_only=True)
            for i, m in enumerate(self.buf):
                self._write(m, t_k + i * STEP)
            self._write(msg, t_k + len(self.buf) * STEP)
            self.cur_t, self.idx = t_k, len(self.buf) + 1
            self.buf = []
        elif msg.arbitration_id in self.answer_rank and not msg.is_error_frame:
            self.answer.append(msg)
        else:
            self.buf.append(msg)

    def _write_answer(self, first_only: bool = False) -> None:
        """The controller's frames since the last SIM_TIME, after that cycle's: in its send
        order, each answer on its own (a message repeated starts the next one: the goodbye
        after the last cycle's answer). ``first_only`` (at a SIM_TIME): the controller
        answers a cycle once, so a second answer already there is the next cycle's, which
        overtook that cycle's SIM_TIME on its way here (seen in CI); it waits for it."""
        groups: list[list[can.Message]] = []
        seen: set[int] = set()
        for m in self.answer:
            if not groups or m.arbitration_id in seen:
                groups.append([])
                seen = set()
            groups[-1].append(m)
            seen.add(m.arbitration_id)
        rank = self.answer_rank
        keep = groups[1:] if first_only else []
        for g in groups[: 1 if first_only else len(groups)]:
            for m in sorted(g, key=lambda m: rank[m.arbitration_id]):
                self._write(m, self.cur_t + self.idx * STEP)
                self.idx += 1
        self.answer = [m for g in keep for m in g]

    def stop(self) -> None:
        if self.closed:
            return
        if self.lockstep:
            self._write_answer()
        for i, m in enumerate(self.buf):
            self._write(m, self.cur_t + (self.idx + i) * STEP)
        self.buf = []
        self.closed = True
        self.writer.stop()


class BusRecorder:
    """Every frame of ``bus`` into ``recorder``: a receive thread that only takes frames
    off the socket, and a writer thread. ``finish()`` drains and closes."""

    def __init__(self, bus: can.BusABC, interface: str, recorder: Recorder, receive_buffer: int = RECORDER_RCVBUF) -> None:
        self.bus = bus
        self.recorder = recorder
        self.receive_errors = 0
        self.received = 0
        self.buffer_note = ""
        if interface in ("socketcan", "udp_multicast"):
            self.buffer_note = set_receive_buffer(bus, interface, receive_buffer)
        self._q: collections.deque[can.Message] = collections.deque()
        self._more = threading.Event()
        self._stop_rx = threading.Event()
        self._rx_done = threading.Event()
        self._quiet_s = 0.0
        self._error: BaseException | None = None
        self._rx = threading.Thread(target=self._receive, name="recorder-rx", daemon=True)
        self._wr = threading.Thread(target=self._write, name="recorder-writer", daemon=True)
        self._rx.start()
        self._wr.start()

    @property
    def progress(self) -> Progress:
        return self.recorder.progress

    def _receive(self) -> None:
        q, more, bus = self._q, self._more, self.bus
        quiet_since = None
        try:
            while True:
                try:
                    msg = bus.recv(timeout=0.05)
                except can.CanError as exc:
                    self.receive_errors += 1
                    if self.receive_errors == 1:
                        log.warning("recorder: receive failed: %s (counted)", exc)
                    msg = None
                if msg is not None:
                    q.append(msg)
                    self.received += 1
                    more.set()
                    quiet_since = None
                    continue
                if self._stop_rx.is_set():
                    # stopping: keep draining until the bus has been quiet for a while
                    now = time.monotonic()
                    if quiet_since is None:
                        quiet_since = now
                    if now - quiet_since >= self._quiet_s:
                        return
        finally:
            self._rx_done.set()
            more.set()

    def _write(self) -> None:
        q, more, rec = self._q, self._more, self.recorder
        try:
            while True:
                more.wait(0.1)
                more.clear()
                while q:
                    rec.on_message_received(q.popleft())
                if self._rx_done.is_set() and not q:
                    return
        except BaseException as exc:  # noqa: BLE001 - reported by finish()
            self._error = exc
            self._stop_rx.set()

    def finish(self, quiet_s: float = QUIET_S) -> None:
        """Receive until the bus has been quiet for ``quiet_s`` (every frame the nodes
        sent is on the socket by then), write everything queued, close the file."""
        self._quiet_s = quiet_s
        self._stop_rx.set()
        self._rx.join()
        self._wr.join()
        self.recorder.stop()
        if self._error is not None:
            raise UserError(f"{self.recorder.path}: writing the log failed: {self._error}", 1)
