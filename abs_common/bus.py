"""Opening a python-can bus in python-can's own terms.

``interface``, ``channel``, ``bitrate`` and further keyword arguments mean
what they mean to ``can.Bus``. Values come, first match wins, from: the
command line, the node's YAML ``bus:`` section, python-can's own
configuration (``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE``/``CAN_CONFIG``
environment variables, ``~/.canrc``, ``~/.can``, ``can.ini``), and last the
default ``auto``.

``interface: auto`` picks SocketCAN on the channel (default ``vcan0``) when
that network interface exists and the kernel has CAN sockets, otherwise
python-can's ``udp_multicast`` (a real multi-process bus over loopback
multicast that needs no root). The choice is returned as a sentence.
"""

from __future__ import annotations

import logging
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import can

from .errors import UserError

log = logging.getLogger(__name__)

DEFAULT_SOCKETCAN_CHANNEL = "vcan0"
DEFAULT_UDP_GROUP = "239.74.163.2"  # python-can's UdpMulticastBus.DEFAULT_GROUP_IPv4
DEFAULT_UDP_PORT = 43113
RCVBUF_MIN, RCVBUF_MAX = 1024, 1 << 30  # bytes, the receive buffer a spec may ask for


@dataclass(frozen=True)
class BusSpec:
    """A bus as python-can understands it; ``None`` means "not set here"."""

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    receive_buffer: int | None = None  # SocketCAN SO_RCVBUF in bytes, as candump -r

    def merged(self, other: "BusSpec") -> "BusSpec":
        """``self`` with unset fields taken from ``other`` (``self`` wins)."""
        kw = dict(other.kwargs)
        kw.update(self.kwargs)
        return BusSpec(
            interface=self.interface if self.interface is not None else other.interface,
            channel=self.channel if self.channel is not None else other.channel,
            bitrate=self.bitrate if self.bitrate is not None else other.bitrate,
            kwargs=kw,
            receive_buffer=self.receive_buffer if self.receive_buffer is not None else other.receive_buffer,
        )


def socketcan_available(channel: str) -> bool:
    """True when the kernel has CAN sockets and network interface ``channel`` exists."""
    if not hasattr(socket, "AF_CAN"):
        return False
    if not Path("/sys/class/net", channel).exists():
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    s.close()
    return True


def parse_bus_kwargs(items: list[str] | None) -> dict[str, Any]:
    """``["port=43114", "receive_own_messages=true"]`` -> kwargs, as python-can's
    ``--bus-kwargs`` does (ints, floats and booleans are converted)."""
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise UserError(f"--bus-kwargs {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        out[key.strip()] = _convert(value.strip())
    return out


def _convert(value: str) -> Any:
    low = value.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            pass
    return value


def python_can_config() -> BusSpec:
    """What python-can's own configuration says, in python-can's order: the
    environment (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``,
    ``CAN_CONFIG``) before the files (``~/.canrc``, ``~/.can``, ``can.ini``)."""
    cfg: dict[str, Any] = {}
    try:
        file_cfg = can.util.load_file_config()
        env_cfg = can.util.load_environment_config()
    except Exception as exc:  # a malformed config file
        raise UserError(f"python-can configuration: {exc}") from None
    cfg.update(file_cfg)
    cfg.update(env_cfg)
    if "bustype" in cfg and not cfg.get("interface"):
        cfg["interface"] = cfg.pop("bustype")
    cfg.pop("bustype", None)
    interface = cfg.pop("interface", None) or None
    channel = cfg.pop("channel", None)
    bitrate = cfg.pop("bitrate", None)
    try:
        bitrate = int(bitrate) if bitrate else None
    except ValueError:
        raise UserError(f"python-can configuration: bitrate {bitrate!r} is not an integer") from None
    return BusSpec(
        interface=interface,
        channel=str(channel) if channel not in (None, "") else None,
        bitrate=bitrate,
        kwargs={k: _convert(v) if isinstance(v, str) else v for k, v in cfg.items() if v is not None},
    )


def resolve(spec: BusSpec, default_bitrate: int = 500_000) -> tuple[str, str | None, dict[str, Any], str]:
    """Turn a possibly partial spec into ``(interface, channel, kwargs, why)``."""
    full = spec.merged(python_can_config())
    interface = (full.interface or "auto").strip()
    kwargs = dict(full.kwargs)
    bitrate = full.bitrate or default_bitrate
    if interface == "auto":
        channel = full.channel or DEFAULT_SOCKETCAN_CHANNEL
        if socketcan_available(channel):
            return "socketcan", channel, kwargs, f"auto: SocketCAN interface {channel} exists"
        group = kwargs.pop("group", None) or DEFAULT_UDP_GROUP
        kwargs.setdefault("port", DEFAULT_UDP_PORT)
        why = (
            f"auto: no SocketCAN interface {channel} here, using udp_multicast "
            f"{group} port {kwargs['port']}"
        )
        return "udp_multicast", group, kwargs, why
    channel = full.channel
    if interface == "udp_multicast":
        channel = channel or DEFAULT_UDP_GROUP
        kwargs.setdefault("port", DEFAULT_UDP_PORT)
    elif interface == "socketcan":
        channel = channel or DEFAULT_SOCKETCAN_CHANNEL
    if interface not in ("udp_multicast", "socketcan", "virtual"):
        kwargs.setdefault("bitrate", bitrate)
    return interface, channel, kwargs, f"{interface} {channel or ''}".strip()


def open_bus(spec: BusSpec | None = None, *, default_bitrate: int = 500_000, **extra: Any) -> tuple[can.BusABC, str]:
    """Open the bus of ``spec``; returns ``(bus, description)``. Raises ``UserError``
    (exit code 1) with one line when the bus cannot be opened."""
    full_spec = spec or BusSpec()
    if full_spec.receive_buffer is not None and not RCVBUF_MIN <= full_spec.receive_buffer <= RCVBUF_MAX:
        raise UserError(f"receive buffer {full_spec.receive_buffer} bytes: expected {RCVBUF_MIN} to {RCVBUF_MAX}")
    interface, channel, kwargs, why = resolve(full_spec, default_bitrate)
    kwargs.update(extra)
    if interface not in can.VALID_INTERFACES:
        raise UserError(
            f"unknown CAN interface {interface!r} (python-can knows: auto, "
            f"{', '.join(sorted(can.VALID_INTERFACES))})"
        )
    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except Exception as exc:  # python-can raises many kinds; all are one-line user errors
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f"cannot open {interface} bus {channel!r}: {msg}", 1) from None
    if full_spec.receive_buffer:
        why += set_receive_buffer(bus, interface, full_spec.receive_buffer)
    log.info("bus: %s", why)
    return bus, why


def _bus_socket(bus: can.BusABC, interface: str) -> socket.socket | None:
    """The receiving socket of a SocketCAN or udp_multicast bus, else None."""
    if interface == "socketcan":
        sock = getattr(bus, "socket", None)
    elif interface == "udp_multicast":
        sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    else:
        sock = None
    return sock if isinstance(sock, socket.socket) else None


def set_receive_buffer(bus: can.BusABC, interface: str, size: int) -> str:
    """Ask the kernel for a ``size``-byte receive queue on a SocketCAN (or udp_multicast)
    bus, as candump's ``-r`` does: ``SO_RCVBUFFORCE`` (needs CAP_NET_ADMIN), else
    ``SO_RCVBUF`` (capped at net.core.rmem_max). Frames that arrive while the process is
    not scheduled wait there instead of being dropped. Returns the text added to the bus
    description."""
    sock = _bus_socket(bus, interface)
    if sock is None:
        log.warning("receive buffer: only SocketCAN and udp_multicast buses take one; ignored on %s", interface)
        return ""
    try:
        sock.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), size)
    except OSError:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
        except OSError as exc:
            log.warning("receive buffer: %s", exc)
    got = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) // 2  # the kernel reports double
    if got < size:
        log.warning(
            "receive buffer: asked for %d bytes, the kernel gave %d (raise net.core.rmem_max or grant CAP_NET_ADMIN)",
            size, got,
        )
    return f", receive buffer {got} bytes"


# python-can interfaces whose error frames follow linux/can/error.h (the class in the ID
# bits, the controller status in data[1]): SocketCAN itself, socketcand (a remote
# SocketCAN's frames), and the buses the project injects canerrsim's frames into
SOCKETCAN_ERROR_LAYOUT = frozenset({"socketcan", "socketcand", "udp_multicast", "virtual"})


def interface_of(bus: Any) -> str | None:
    """The python-can interface a bus object belongs to (``can.interfaces.pcan.pcan`` ->
    ``pcan``); None for a bus class defined outside python-can (a test's wrapper)."""
    mod = type(bus).__module__ or ""
    parts = mod.split(".")
    if len(parts) >= 3 and parts[0] == "can" and parts[1] == "interfaces":
        return parts[2]
    return None


def socketcan_error_frames(bus: Any) -> bool:
    """True when the bus's error frames can be decoded in SocketCAN's layout
    (``abs_common.errframes``); other adapters' error frames are only counted."""
    name = interface_of(bus)
    return name is None or name in SOCKETCAN_ERROR_LAYOUT


def reports_bus_state(bus: Any) -> bool:
    """True when the interface answers python-can's ``bus.state`` from the adapter (its
    class overrides ``BusABC.state``); SocketCAN reports its state in error frames."""
    return interface_of(bus) not in SOCKETCAN_ERROR_LAYOUT and type(bus).state is not can.BusABC.state


def rx_timestamps_from_kernel(bus: Any) -> bool:
    """True when a received message's ``timestamp`` is the moment the kernel received
    the frame (SocketCAN: python-can asks for SO_TIMESTAMPNS, wall clock), so the time it
    then waited in the socket's receive queue can be measured."""
    return interface_of(bus) == "socketcan"


def recv_counted(bus: can.BusABC, timeout: float, stats: Any) -> can.Message | None:
    """``bus.recv`` for a node's loop, which must outlive its bus: a receive error
    (ENETDOWN after a link flap, a closed socket) adds one to ``stats.receive_errors``,
    is logged the first time, and gives None, so the loop goes on with its cycles."""
    try:
        return bus.recv(timeout=timeout)
    except can.CanError as exc:
        stats.receive_errors += 1
        if stats.receive_errors == 1:
            log.warning("receive failed: %s (counted; the loop goes on)", exc)
        time.sleep(min(timeout, 0.001))  # a socket that fails at once must not spin the loop
        return None


def add_bus_arguments(parser: Any) -> None:
    """The python-can style bus flags: ``-i``, ``-c``, ``-b``, ``--bus-kwargs``, ``--rcvbuf``.

    Not python-can's own ``can.cli.add_bus_arguments`` (python-can 4.5 and later; this
    package supports 4.3): ours add ``-i auto`` (SocketCAN where the channel exists, else
    udp_multicast), the receive buffer, and the fallback to the config file's ``bus:``
    section before python-can's own configuration; the names and the ``KEY=VALUE`` form of
    ``--bus-kwargs`` are python-can's."""
    g = parser.add_argument_group("bus (python-can terms)")
    g.add_argument(
        "-i",
        "--interface",
        help="python-can interface, or 'auto' (SocketCAN on the channel if it exists, "
        "else udp_multicast). Default: the config file, then python-can's config, then auto",
    )
    g.add_argument("-c", "--channel", help="channel, e.g. can0, vcan0, or a multicast group")
    g.add_argument("-b", "--bitrate", type=int, help="bitrate in bit/s (real adapters)")
    g.add_argument(
        "--bus-kwargs",
        nargs="+",
        metavar="KEY=VALUE",
        default=[],
        help="further can.Bus keyword arguments, e.g. port=43114 for udp_multicast",
    )
    g.add_argument(
        "--rcvbuf",
        type=int,
        metavar="BYTES",
        help="socket receive buffer, SocketCAN and udp_multicast (as candump -r): frames that arrive while the "
        "process is not scheduled wait instead of being dropped (abs-testcell run: every socket of the run, "
        "the nodes' and the recorder's, whose default is 32 MiB)",
    )


def spec_from_args(args: Any) -> BusSpec:
    return BusSpec(
        interface=getattr(args, "interface", None),
        channel=getattr(args, "channel", None),
        bitrate=getattr(args, "bitrate", None),
        kwargs=parse_bus_kwargs(getattr(args, "bus_kwargs", None)),
        receive_buffer=getattr(args, "rcvbuf", None),
    )
