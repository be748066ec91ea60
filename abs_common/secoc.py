"""Authenticated frames in the style of AUTOSAR SecOC, for classic CAN.

E2E Profile 2 (CRC and alive counter) catches corruption, but anyone who knows the
scheme can compute a valid CRC. With authentication on, each protected frame (the
"authentic PDU", e.g. VALVE_CMD) is followed by its authenticator frame (the
"cryptographic PDU", e.g. VALVE_CMD_AUTH: SecOC's message-linked layout, since an
8-byte classic frame has no room for both):

    byte 0      E2E Profile 2 CRC (of the authenticator frame itself)
    byte 1      alive counter (low nibble)
    bytes 2-3   freshness value, low 16 bits (little-endian)
    bytes 4-7   MAC: HMAC-SHA256(key, data ID | authentic frame's 8 bytes | full 64-bit
                freshness value), truncated to 32 bits

The freshness value (FV) is a 64-bit counter, one up per authenticated frame. The
receiver reconstructs the full FV from its low 16 bits and the last one it accepted,
and accepts a frame only if its MAC verifies for an FV ahead of that one by 1 to
``window`` (a replayed or delayed frame is behind it and is rejected). So that a
restarted sender is ahead of what a receiver last accepted, the sender reserves FV
blocks in a file (``freshness_file``), as an ECU keeps its freshness in NVM: it starts
after the last reserved block.

A receiver that starts without history finds the full FV by trying the 256 values
with its low bits below 2^24 (23 hours of frames at 200 per second, or 4096 restarts of
the sender); beyond that, re-key and reset the freshness file together (SecOC proper
runs a freshness-value manager with synchronisation messages for this).

Keys come from a file of hex digits (at least 16 bytes: 32 hex characters), shared by
sender and receiver. Errors are one line (``SecOCError``).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import struct
from pathlib import Path

from .errors import ConfigError

MAC_BYTES = 4
FV_BITS = 16
FV_MASK = (1 << FV_BITS) - 1
DEFAULT_WINDOW = 1 << 15  # largest accepted FV step (restart blocks must stay under it)
DEFAULT_BLOCK = 4096  # FV values reserved in the freshness file at a time
SYNC_BITS = 24  # a receiver without history finds the full FV if it is below 2^24


class SecOCError(ConfigError):
    """A key or freshness file that cannot be used (one-line message)."""


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The key in a hex text file. A relative path that does not exist from the current
    directory is looked up among the shipped data (e.g. configs/keys/demo_cmd.key).
    Environment variables are expanded: ``${CREDENTIALS_DIRECTORY}/cmd.key`` reads the
    key systemd passes with ``LoadCredential=``."""
    from .dbc import shipped_path

    p = shipped_path(path)
    try:
        text = p.read_text(encoding="ascii").strip()
    except OSError as e:
        raise SecOCError(f"key file {p}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise SecOCError(f"key file {p}: not hex text") from None
    try:
        key = bytes.fromhex("".join(text.split()))
    except ValueError:
        raise SecOCError(f"key file {p}: not hex digits") from None
    if len(key) < 16:
        raise SecOCError(f"key file {p}: {len(key)} bytes; a key needs at least 16 (32 hex digits)")
    return key


def mac(key: bytes, data_id: int, payload: bytes, fv: int) -> bytes:
    msg = struct.pack("<H", data_id & 0xFFFF) + bytes(payload) + struct.pack("<Q", fv & 0xFFFFFFFFFFFFFFFF)
    return hmac.new(key, msg, hashlib.sha256).digest()[:MAC_BYTES]


class FreshnessStore:
    """The sender's FV, persisted in blocks so that a restart continues ahead of it."""

    def __init__(self, path: str | os.PathLike[str] | None, block: int = DEFAULT_BLOCK) -> None:
        self.path = Path(os.path.expandvars(str(path))) if path else None
        self.block = block
        start = 0
        if self.path is not None:
            try:
                start = int(self.path.read_text().strip() or 0) if self.path.exists() else 0
            except (OSError, ValueError) as e:
                raise SecOCError(f"freshness file {self.path}: {e}") from None
        self.fv = start
        self.reserved = start
        self._reserve()

    def _reserve(self) -> None:
        self.reserved = self.fv + self.block
        if self.path is not None:
            tmp = self.path.with_suffix(self.path.suffix + ".tmp")
            try:
                tmp.write_text(f"{self.reserved}\n")
                os.replace(tmp, self.path)
            except OSError as e:
                raise SecOCError(f"freshness file {self.path}: {e.strerror or e}") from None

    def next(self) -> int:
        self.fv += 1
        if self.fv >= self.reserved:
            self._reserve()
        return self.fv


class Signer:
    """Sender side: the authenticator payload (bytes 2-7) for one authentic frame."""

    def __init__(self, key: bytes, data_id: int, freshness: FreshnessStore) -> None:
        self.key = key
        self.data_id = data_id
        self.freshness = freshness

    def sign(self, payload: bytes) -> tuple[int, bytes]:
        """(FV low 16 bits, MAC) for ``payload``."""
        fv = self.freshness.next()
        return fv & FV_MASK, mac(self.key, self.data_id, payload, fv)


class Verifier:
    """Receiver side: checks an authenticator against the authentic frame it follows."""

    def __init__(self, key: bytes, data_id: int, window: int = DEFAULT_WINDOW) -> None:
        self.key = key
        self.data_id = data_id
        self.window = window
        self.last: int | None = None  # full FV last accepted
        self.accepted = 0
        self.bad_mac = 0
        self.stale = 0  # replayed or delayed: FV not ahead of the last accepted

    def verify(self, payload: bytes, fv_low: int, tag: bytes) -> bool:
        if self.last is None:
            # no history (start-up): the full FV is unknown above its low bits; try the
            # values below 2^24 (SYNC_BITS), nearest first: a bounded search of 256 MACs
            for hi in range(0, 1 << (SYNC_BITS - FV_BITS)):
                fv = (hi << FV_BITS) | fv_low
                if hmac.compare_digest(mac(self.key, self.data_id, payload, fv), tag):
                    self.last = fv
                    self.accepted += 1
                    return True
            self.bad_mac += 1
            return False
        step = (fv_low - self.last) & FV_MASK
        if step == 0 or step > self.window:
            self.stale += 1
            return False
        fv = self.last + step
        if not hmac.compare_digest(mac(self.key, self.data_id, payload, fv), tag):
            self.bad_mac += 1
            return False
        self.last = fv
        self.accepted += 1
        return True

    def counts(self) -> dict[str, int]:
        return {"accepted": self.accepted, "bad_mac": self.bad_mac, "stale": self.stale}


class CommandAuth:
    """Both ends of the authenticated VALVE_CMD, built from a ``SecurityConfig``."""

    def __init__(self, sec, contract) -> None:  # noqa: ANN001 - SecurityConfig, Contract
        self.key = load_key(sec.key_file)
        self.cmd = contract.message("VALVE_CMD")
        self.auth = contract.message("VALVE_CMD_AUTH")
        self.sec = sec

    def signer(self) -> Signer:
        return Signer(self.key, self.cmd.data_id, FreshnessStore(self.sec.freshness_file))

    def verifier(self) -> Verifier:
        return Verifier(self.key, self.cmd.data_id, self.sec.window)
