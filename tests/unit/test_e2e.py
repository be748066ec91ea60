"""E2E Profile 2 CRC against published vectors, for every backend."""

from __future__ import annotations

import random

import crccheck
import pytest

from abs_common.e2e import Profile2, available_backends, crc, data_id_list

# AUTOSAR SWS CRC Library, CRC8H2F (polynomial 0x2F) test vectors
SWS_CRC8H2F = [
    (b"\x00\x00\x00\x00", 0x12),
    (b"\xF2\x01\x83", 0xC2),
    (b"\x0F\xAA\x00\x55", 0xC6),
    (b"\x00\xFF\x55\x11", 0x77),
    (b"\x33\x22\x55\xAA\xBB\xCC\xDD\xEE\xFF", 0x11),
    (b"\x92\x6B\x55", 0x33),
    (b"\xFF\xFF\xFF\xFF", 0x6C),
]

# E2E Profile 2 frames (CRC in byte 0, counter in the low nibble of byte 1), with
# the Data ID list used: as in the test suite of the autosar-e2e C library
P02_FRAMES = [
    (bytes([0x45, 0x01, 0, 0, 0, 0, 0, 0]), bytes(16)),
    (bytes([0xBC, 0x02, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07]), bytes(range(16))),
    (bytes([0x61, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07]), bytes(range(16))),
]


@pytest.mark.parametrize("data,expected", SWS_CRC8H2F)
def test_crc8h2f_published_vectors(data, expected):
    # the CRC engine cantools' E2E helper uses
    assert crccheck.crc.Crc8Autosar().calc(data) == expected


@pytest.mark.parametrize("backend", available_backends())
@pytest.mark.parametrize("frame,ids", P02_FRAMES)
def test_profile2_frames(backend, frame, ids):
    p = Profile2(backend)
    assert crc(frame, ids, backend) == frame[0]
    assert p.check(frame, ids)
    buf = bytearray(frame)
    buf[0] = 0
    p.protect(buf, ids)
    assert bytes(buf) == frame
    bad = bytearray(frame)
    bad[1] ^= 0x03  # another counter picks another Data ID and changes the CRC input
    assert not p.check(bad, ids)


def test_backends_agree_on_random_frames():
    backends = available_backends()
    rng = random.Random(7)
    for _ in range(3000):
        n = rng.randint(2, 8)
        data = bytearray(rng.getrandbits(8) for _ in range(n))
        ids = data_id_list(rng.getrandbits(8))
        assert len({crc(data, ids, b) for b in backends}) == 1


def test_single_bit_flips_are_detected():
    p = Profile2()
    ids = data_id_list(0x31)
    buf = bytearray([0, 0x05, 0x12, 0x34, 0x56, 0x78])
    p.protect(buf, ids)
    for i in range(len(buf) * 8):
        flipped = bytearray(buf)
        flipped[i // 8] ^= 1 << (i % 8)
        assert not p.check(flipped, ids)
