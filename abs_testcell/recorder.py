"""Recording every frame on the bus into a python-can log file.

The default format is can-utils' candump log (``.log``): plain text, no
header with the wall-clock date, readable with ``canplayer`` and every
python-can tool, so two lock-step runs of one scenario give byte-identical
files. Any other suffix python-can writes (``.blf``, ``.asc``, ``.trc``,
``.csv``, ``.mf4``, ``.gz``-compressed variants) works too.

In lock-step the frames are stamped with simulation time, taken from the
SIM_TIME frame that closes each cycle: the plant's frames of cycle k get
t_k + i * 10 us in arrival order, what follows (the controller's answer)
continues the count until the next cycle's first plant frame. In real time
the receive timestamps are kept.
"""

from __future__ import annotations

import gzip
import threading
from dataclasses import dataclass
from pathlib import Path

import can

from abs_common.dbc import Contract

from .candump import CandumpWriter

STEP = 1e-5  # 10 us between frames of one cycle in lock-step logs


@dataclass
class Progress:
    sim_time: float = 0.0
    speed: float = 0.0
    abs_state: str = "-"
    frames: int = 0


def open_writer(path: str) -> can.Listener:
    """python-can's writer for the file's suffix; candump logs (``.log``, ``.log.gz``)
    through ``CandumpWriter``, which keeps error frames whole."""
    p = Path(path)
    sfx = [s.lower() for s in p.suffixes[-2:]]
    if sfx[-1:] == [".log"]:
        return CandumpWriter(path)
    if sfx == [".log", ".gz"]:
        return CandumpWriter(gzip.open(path, "wt", encoding="utf-8"))
    return can.Logger(path)


class Recorder(can.Listener):
    def __init__(self, path: str | Path, contract: Contract, lockstep: bool) -> None:
        self.path = str(path)
        self.writer = open_writer(self.path)
        self.lockstep = lockstep
        self.contract = contract
        self.plant_ids = {m.frame_id for m in contract.sent_by("PLANT")}
        self.sim = contract.message("SIM_TIME")
        self.truth = contract.message("PLANT_TRUTH")
        self.pstate = contract.message("PLANT_STATE")
        self.status = contract.message("ABS_STATUS")
        self.states = self.status.signals["State"].choices
        self.buf: list[can.Message] = []
        self.buffering = False
        self.cur_t = 0.0
        self.idx = 0
        self.lock = threading.Lock()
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
        with self.lock:
            if self.closed:
                return
            self._watch(msg)
            if not self.lockstep:
                self._write(msg)
                return
            if msg.arbitration_id == self.sim.frame_id and len(msg.data) == self.sim.dlc:
                t_k = int(self.sim.cantools_message.decode(msg.data, decode_choices=False)["SimTimeUs"]) / 1e6
                for i, m in enumerate(self.buf):
                    self._write(m, t_k + i * STEP)
                self._write(msg, t_k + len(self.buf) * STEP)
                self.cur_t, self.idx = t_k, len(self.buf) + 1
                self.buf, self.buffering = [], False
            elif msg.arbitration_id in self.plant_ids or self.buffering:
                self.buffering = True
                self.buf.append(msg)
            else:
                self._write(msg, self.cur_t + self.idx * STEP)
                self.idx += 1

    def stop(self) -> None:
        with self.lock:
            if self.closed:
                return
            for i, m in enumerate(self.buf):
                self._write(m, self.cur_t + (self.idx + i) * STEP)
            self.buf = []
            self.closed = True
            self.writer.stop()
