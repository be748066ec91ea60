"""Config sections both nodes share: the bus, the wire-contract checks, authentication
and the real-time options."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from .bus import RCVBUF_MAX, RCVBUF_MIN, BusSpec
from .config import field
from .wire import DEFAULT_MAX_DELTA_COUNTER, DEFAULT_MAX_FAIL, DEFAULT_TIMEOUT_CYCLES


@dataclass(frozen=True)
class BusConfig:
    """python-can bus options; unset values fall back to python-can's config, then ``auto``."""

    interface: str | None = field(None, doc="python-can interface name or 'auto'")
    channel: str | None = field(None, doc="channel, e.g. can0, vcan0 or a multicast group")
    bitrate: int | None = field(None, gt=0, doc="bit/s")
    kwargs: dict[str, Any] = field(default_factory=dict, doc="further can.Bus keyword arguments")
    receive_buffer_bytes: int | None = field(None, ge=RCVBUF_MIN, le=RCVBUF_MAX, doc="SocketCAN socket receive buffer (as candump -r)")

    def spec(self) -> BusSpec:
        return BusSpec(self.interface, self.channel, self.bitrate, dict(self.kwargs), self.receive_buffer_bytes)


@dataclass(frozen=True)
class WireConfig:
    """Checks applied to received frames (see ``abs_common.wire.Parser``)."""

    timeout_cycles: float = field(DEFAULT_TIMEOUT_CYCLES, gt=0, le=100, doc="cycle times without a good frame before a message is invalid")
    max_fail: int = field(DEFAULT_MAX_FAIL, ge=1, le=100, doc="leaky fail count at which a message is invalid")
    max_delta_counter: int = field(DEFAULT_MAX_DELTA_COUNTER, ge=1, le=14, doc="largest alive-counter step accepted")
    e2e_backend: str | None = field(None, doc="'cantools' or 'autosar-e2e'; default: the fastest installed")


@dataclass(frozen=True)
class SecurityConfig:
    """Authenticated valve commands (SecOC style, ``abs_common.secoc``); both nodes need the same key."""

    authenticate_commands: bool = field(False, doc="send (controller) or require (plant) VALVE_CMD_AUTH after each VALVE_CMD")
    key_file: str | None = field(None, doc="file with the shared key in hex (at least 32 hex digits)")
    freshness_file: str | None = field(None, doc="controller: where the freshness value is reserved across restarts (none: starts at 0)")
    window: int = field(1 << 15, ge=1, le=1 << 15, doc="plant: largest accepted freshness step")

    def __post_init__(self) -> None:
        if self.authenticate_commands and not self.key_file:
            raise ValueError("authenticate_commands needs key_file")


@dataclass(frozen=True)
class RealtimeConfig:
    """Real-time options of a node's loop (``abs_common.realtime.apply``)."""

    sched_fifo: bool = field(False, doc="SCHED_FIFO for the loop")
    priority: int = field(50, ge=1, le=99, doc="SCHED_FIFO priority")
    cpu: int | None = field(None, ge=0, doc="pin the loop to this CPU")
    gc: Literal["normal", "freeze", "disable"] = field("freeze", doc="freeze: gc.freeze() after start-up; disable; normal")
    lock_memory: bool = field(False, doc="mlockall(MCL_CURRENT|MCL_FUTURE)")
