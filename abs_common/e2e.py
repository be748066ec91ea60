"""AUTOSAR E2E Profile 2 on classic CAN frames.

Layout: byte 0 is the CRC-8H2F (polynomial 0x2F, init 0xFF, final XOR 0xFF)
over bytes 1..n-1 followed by the Data ID; the low nibble of byte 1 is the
alive counter 0..15. The Data ID is ``data_id_list[counter]``; this project
gives every message one Data ID (the list repeats it 16 times).

The CRC comes from a library, never from code of this project:
``cantools.autosar.end_to_end.compute_profile2_crc`` (the reference) or the
C implementation of ``autosar-e2e`` (``e2e.p02``), which gives the same
result some 40 times faster and is used when it is installed. Tests check
that both agree.
"""

from __future__ import annotations

import os

from cantools.autosar.end_to_end import compute_profile2_crc

try:  # optional accelerated backend (x86_64 wheels on PyPI)
    import e2e.p02 as _fast_p02  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover - depends on the platform
    _fast_p02 = None

BACKENDS = ("cantools", "autosar-e2e")


def available_backends() -> list[str]:
    return ["cantools"] + (["autosar-e2e"] if _fast_p02 is not None else [])


def default_backend() -> str:
    """``ABS_E2E_BACKEND`` if set, else ``autosar-e2e`` when installed, else ``cantools``."""
    wanted = os.environ.get("ABS_E2E_BACKEND", "").strip()
    if wanted:
        if wanted not in available_backends():
            from .errors import UserError

            raise UserError(
                f"ABS_E2E_BACKEND={wanted!r}: expected one of {', '.join(available_backends())}"
            )
        return wanted
    return "autosar-e2e" if _fast_p02 is not None else "cantools"


def data_id_list(data_id: int) -> bytes:
    """The 16-entry Profile 2 Data ID list of a message with one Data ID."""
    if not 0 <= data_id <= 255:
        raise ValueError(f"Data ID {data_id} outside 0..255")
    return bytes([data_id]) * 16


def crc(payload: bytes | bytearray, ids: bytes, backend: str = "cantools") -> int:
    """CRC byte of a Profile 2 payload (byte 0 is not part of the CRC)."""
    if backend == "autosar-e2e":
        buf = bytearray(payload)
        _fast_p02.e2e_p02_protect(buf, ids, length=len(buf), increment_counter=False)
        return buf[0]
    value = compute_profile2_crc(bytes(payload), ids[payload[1] & 0x0F])
    if value is None:
        raise ValueError("E2E Profile 2 needs at least 2 bytes")
    return value


class Profile2:
    """Protect and check functions bound to one backend."""

    __slots__ = ("backend", "protect", "check")

    def __init__(self, backend: str | None = None) -> None:
        self.backend = backend or default_backend()
        if self.backend not in available_backends():
            raise ValueError(f"E2E backend {self.backend!r} is not available")
        if self.backend == "autosar-e2e":
            p02 = _fast_p02

            def protect(buf: bytearray, ids: bytes) -> None:
                p02.e2e_p02_protect(buf, ids, length=len(buf), increment_counter=False)

            def check(data: bytes | bytearray, ids: bytes) -> bool:
                return bool(p02.e2e_p02_check(data, ids, length=len(data)))

        else:

            def protect(buf: bytearray, ids: bytes) -> None:
                buf[0] = compute_profile2_crc(bytes(buf), ids[buf[1] & 0x0F])

            def check(data: bytes | bytearray, ids: bytes) -> bool:
                if len(data) < 2:
                    return False
                return compute_profile2_crc(bytes(data), ids[data[1] & 0x0F]) == data[0]

        self.protect = protect
        self.check = check
