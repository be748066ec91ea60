"""systemd service notification (sd_notify): READY, STATUS, STOPPING and the watchdog.

Under a ``Type=notify`` unit systemd passes ``NOTIFY_SOCKET`` (and, with
``WatchdogSec=``, ``WATCHDOG_USEC``); elsewhere every call is a no-op. The protocol
is one datagram of ``KEY=VALUE`` lines on that unix socket (sd_notify(3)); it is
small enough that a dependency would not earn its place.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger(__name__)


class Notifier:
    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        env = os.environ if env is None else env
        addr = env.get("NOTIFY_SOCKET", "")
        self.addr = ("\0" + addr[1:]) if addr.startswith("@") else addr
        self.sock: socket.socket | None = None
        if self.addr:
            try:
                self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            except OSError as exc:
                log.warning("cannot notify systemd: %s", exc)
        wd_pid = env.get("WATCHDOG_PID")
        usec = env.get("WATCHDOG_USEC", "")
        mine = wd_pid is None or wd_pid == str(os.getpid())
        # ping at half the watchdog interval, as sd_watchdog_enabled(3) advises
        self.ping_ns = int(usec) * 500 if usec.isdigit() and mine and self.sock else 0
        self._last_ping = -(1 << 62)

    @property
    def active(self) -> bool:
        return self.sock is not None

    def notify(self, *lines: str) -> bool:
        if self.sock is None:
            return False
        try:
            self.sock.sendto("\n".join(lines).encode(), self.addr)
            return True
        except OSError as exc:  # systemd gone or the socket refused: the node runs on
            log.debug("sd_notify failed: %s", exc)
            return False

    def ready(self, status: str = "") -> None:
        self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def status(self, status: str) -> None:
        self.notify(f"STATUS={status}")

    def stopping(self) -> None:
        self.notify("STOPPING=1")

    def tick(self, now_ns: int) -> None:
        """Called every loop iteration with the monotonic time: pings the watchdog
        when due (a hung loop stops pinging and systemd restarts the service)."""
        if self.ping_ns and now_ns - self._last_ping >= self.ping_ns:
            self._last_ping = now_ns
            self.notify("WATCHDOG=1")
