"""The wire contract's checks: every failed check is detected and never updates values."""

from __future__ import annotations

import can
import pytest

from abs_common.e2e import Profile2
from abs_common.wire import (
    BAD_CRC,
    BAD_DLC,
    COUNTER_JUMP,
    COUNTER_REPEAT,
    ERROR_FRAME,
    IGNORED,
    OK,
    REMOTE_FRAME,
    RESYNC,
    UNKNOWN,
    EncodeError,
    Encoder,
    Parser,
)

MS = 1_000_000
SIG = {"WheelQual_F": 0, "WheelQual_R": 0, "WheelSpeed_F": 50.0, "WheelSpeed_R": 51.0}


@pytest.fixture
def pair(contract):
    return Encoder(contract, ["WHEEL_SPEEDS", "VALVE_CMD"]), Parser(contract, ["WHEEL_SPEEDS"])


def frames(enc, n, **over):
    out = []
    for i in range(n):
        s = dict(SIG, WheelSpeed_F=50.0 + i)
        s.update(over)
        out.append(enc.encode("WHEEL_SPEEDS", s))
    return out


def test_good_sequence_valid_and_counter_wraps(pair):
    enc, par = pair
    for i, m in enumerate(frames(enc, 40)):
        assert par.feed(m, i * 5 * MS) == OK
    assert par.valid("WHEEL_SPEEDS", 39 * 5 * MS)
    assert par.values("WHEEL_SPEEDS")["WheelSpeed_F"] == pytest.approx(89.0)
    assert par.state("WHEEL_SPEEDS").stats.ok == 40


def test_corrupted_crc_is_rejected_and_values_keep(pair):
    enc, par = pair
    a, b = frames(enc, 2)
    assert par.feed(a, 0) == OK
    b.data[3] ^= 0x10
    assert par.feed(b, 5 * MS) == BAD_CRC
    assert par.values("WHEEL_SPEEDS")["WheelSpeed_F"] == pytest.approx(50.0)
    assert par.state("WHEEL_SPEEDS").stats.crc_errors == 1


def test_repeated_counter_is_rejected(pair, contract):
    enc, par = pair
    a = enc.encode("WHEEL_SPEEDS", SIG)
    b = enc.encode("WHEEL_SPEEDS", dict(SIG, WheelSpeed_F=60.0), counter=a.data[1] & 0x0F)
    assert par.feed(a, 0) == OK
    assert par.feed(b, 5 * MS) == COUNTER_REPEAT
    assert par.values("WHEEL_SPEEDS")["WheelSpeed_F"] == pytest.approx(50.0)


def test_skipped_counter_is_detected_then_resynchronised(pair):
    enc, par = pair
    fs = frames(enc, 4)
    assert par.feed(fs[0], 0) == OK
    assert par.feed(fs[2], 10 * MS) == COUNTER_JUMP  # fs[1] lost
    assert par.values("WHEEL_SPEEDS")["WheelSpeed_F"] == pytest.approx(50.0)
    assert par.feed(fs[3], 15 * MS) == OK  # continues from the jumped counter
    assert par.state("WHEEL_SPEEDS").stats.counter_jumps == 1


def test_wrong_dlc_is_rejected(pair):
    enc, par = pair
    m = enc.encode("WHEEL_SPEEDS", SIG)
    short = can.Message(arbitration_id=m.arbitration_id, is_extended_id=False, data=m.data[:-1])
    assert par.feed(short, 0) == BAD_DLC
    assert par.values("WHEEL_SPEEDS") == {}
    long = can.Message(arbitration_id=m.arbitration_id, is_extended_id=False, data=bytes(m.data) + b"\0")
    assert par.feed(long, 0) == BAD_DLC
    assert par.state("WHEEL_SPEEDS").stats.dlc_errors == 2


def test_timeout_after_three_cycle_times_and_resync(pair):
    enc, par = pair
    fs = frames(enc, 3)
    par.feed(fs[0], 0)
    assert par.valid("WHEEL_SPEEDS", 15 * MS)
    assert not par.valid("WHEEL_SPEEDS", 15 * MS + 1)
    assert par.state("WHEEL_SPEEDS").stats.timeouts == 1
    # after the timeout (a sender restarting, a frozen counter) values are used again only
    # once two frames in a row have counted up by one (AUTOSAR's SyncCounter)
    more = frames(enc, 3)
    assert par.feed(fs[2], 200 * MS) == RESYNC
    assert par.feed(more[0], 205 * MS) == RESYNC
    assert not par.valid("WHEEL_SPEEDS", 205 * MS)
    assert par.feed(more[1], 210 * MS) == OK
    assert par.valid("WHEEL_SPEEDS", 210 * MS)


def test_frozen_counter_never_resynchronises(pair):
    enc, par = pair
    a = enc.encode("WHEEL_SPEEDS", SIG)
    par.feed(a, 0)
    frozen = a.data[1] & 0x0F
    results = [par.feed(enc.encode("WHEEL_SPEEDS", SIG, counter=frozen), k * 5 * MS) for k in range(1, 40)]
    assert OK not in results
    assert not par.valid("WHEEL_SPEEDS", 200 * MS)


def test_timeout_is_configurable(contract):
    par = Parser(contract, ["WHEEL_SPEEDS"], timeout_cycles=5)
    enc = Encoder(contract, ["WHEEL_SPEEDS"])
    par.feed(enc.encode("WHEEL_SPEEDS", SIG), 0)
    assert par.valid("WHEEL_SPEEDS", 25 * MS) and not par.valid("WHEEL_SPEEDS", 25 * MS + 1)


def test_leaky_fail_count_invalidates_and_recovers(contract):
    enc = Encoder(contract, ["WHEEL_SPEEDS"])
    par = Parser(contract, ["WHEEL_SPEEDS"], timeout_cycles=100)  # no timeout in this test
    good = frames(enc, 1)[0]
    par.feed(good, 0)
    t = 0
    for _ in range(5):  # five bad frames in a row reach max_fail
        t += 5 * MS
        bad = enc.encode("WHEEL_SPEEDS", SIG)
        bad.data[0] ^= 1
        assert par.feed(bad, t) == BAD_CRC
    assert par.state("WHEEL_SPEEDS").fail_count == 5
    assert not par.valid("WHEEL_SPEEDS", t)
    ok = enc.encode("WHEEL_SPEEDS", SIG)
    par.state("WHEEL_SPEEDS").counter = (ok.data[1] - 1) & 0x0F
    assert par.feed(ok, t + 5 * MS) == OK
    assert par.state("WHEEL_SPEEDS").fail_count == 4  # leaks back one per good frame


def test_error_remote_unknown_and_foreign_frames_are_counted(pair):
    _, par = pair
    assert par.feed(can.Message(is_error_frame=True), 0) == ERROR_FRAME
    assert par.feed(can.Message(arbitration_id=0x100, is_remote_frame=True, is_extended_id=False), 0) == REMOTE_FRAME
    assert par.feed(can.Message(arbitration_id=0x5AA, is_extended_id=False, data=b"12"), 0) == UNKNOWN
    assert par.feed(can.Message(arbitration_id=0x0A0, is_extended_id=False, data=bytes(8)), 0) == IGNORED
    b = par.bus
    assert (b.error_frames, b.remote_frames, b.unknown_id, b.not_subscribed) == (1, 1, 1, 1)
    assert par.values("WHEEL_SPEEDS") == {}


def test_encoder_clamps_to_dbc_range_and_refuses_nan(contract):
    enc = Encoder(contract, ["VALVE_CMD"])
    par = Parser(contract, ["VALVE_CMD"])
    sig = dict(Mode_F=1, Mode_R=1, ApplyDuty_F=250.0, ReleaseDuty_F=-3.0, ApplyDuty_R=50.0, ReleaseDuty_R=0.0, TriggerCounter=3)
    assert par.feed(enc.encode("VALVE_CMD", sig), 0) == OK
    v = par.values("VALVE_CMD")
    assert v["ApplyDuty_F"] == pytest.approx(100.0) and v["ReleaseDuty_F"] == 0.0
    with pytest.raises(EncodeError):
        enc.encode("VALVE_CMD", dict(sig, ApplyDuty_R=float("nan")))
    with pytest.raises(EncodeError):
        enc.encode("VALVE_CMD", dict(sig, Bogus=1))
    with pytest.raises(EncodeError):
        enc.encode("VALVE_CMD", {k: v for k, v in sig.items() if k != "Mode_R"})


def test_validity_uses_only_the_time_passed_in(pair):
    enc, par = pair
    par.feed(frames(enc, 1)[0], 10**12)  # any epoch works: no clock is read inside
    assert par.valid("WHEEL_SPEEDS", 10**12 + 5 * MS)
    assert not par.valid("WHEEL_SPEEDS", 10**12 + 16 * MS)


def test_both_e2e_backends_interoperate(contract):
    from abs_common.e2e import available_backends

    for tx in available_backends():
        for rx in available_backends():
            enc = Encoder(contract, ["WHEEL_SPEEDS"], Profile2(tx))
            par = Parser(contract, ["WHEEL_SPEEDS"], e2e=Profile2(rx))
            assert par.feed(enc.encode("WHEEL_SPEEDS", SIG), 0) == OK


def test_fast_codec_matches_cantools_for_every_message(contract):
    import random

    from abs_common.wire import Codec

    rng = random.Random(5)
    for spec in contract.messages.values():
        msg = spec.cantools_message
        codec = Codec(msg)
        assert codec.fast
        for _ in range(300):
            raw = {}
            for s in msg.signals:
                lo = -(1 << (s.length - 1)) if s.is_signed else 0
                hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
                raw[s.name] = rng.randint(lo, hi)
            data = codec.encode_raw(raw)
            assert data == msg.encode(raw, scaling=False, padding=False, strict=False)
            want = msg.decode(data, decode_choices=False, scaling=True)
            got = codec.decode(data)
            assert got.keys() == want.keys()
            assert all(abs(got[k] - want[k]) < 1e-9 for k in want), spec.name
