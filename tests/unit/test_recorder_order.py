"""The lock-step recorder's order: a controller frame that arrives after one the
controller sent later, or after the next cycle's first plant frames (loopback delivery is
per CPU; both seen in CI under load), is still in its place in the last cycle's answer,
so two runs of one scenario give the same log byte for byte (seen in CI: ABS_STATUS
among the next cycle's frames, the two logs of test_two_lockstep_runs_give_identical_logs
apart, and the bus-off scenario's bus log apart from the in-process one)."""

from __future__ import annotations

import can

from abs_common.dbc import load_contract
from abs_testcell.recorder import Recorder


def frame(contract, name: str, **sig) -> can.Message:
    m = contract.message(name)
    data = m.cantools_message.encode({s.name: sig.get(s.name, 0) for s in m.cantools_message.signals}, strict=False)
    return can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=False)


def ids_in_log(path) -> list[str]:
    return [line.split()[2].split("#")[0] for line in open(path) if line.strip()]


def record(tmp_path, order: list[can.Message]) -> list[str]:
    contract = load_contract()
    rec = Recorder(tmp_path / f"run{len(list(tmp_path.iterdir()))}.log", contract, lockstep=True)
    for msg in order:
        rec.on_message_received(msg)
    rec.stop()
    return ids_in_log(rec.path)


def test_a_late_controller_frame_keeps_its_place_in_the_log(tmp_path):
    c = load_contract()
    ws = lambda: frame(c, "WHEEL_SPEEDS")  # noqa: E731
    sim = lambda us: frame(c, "SIM_TIME", SimTimeUs=us)  # noqa: E731
    cmd, status = frame(c, "VALVE_CMD"), frame(c, "ABS_STATUS")
    # the controller sends ABS_STATUS, then VALVE_CMD; its goodbye repeats both
    in_order = record(tmp_path, [ws(), sim(0), status, cmd, ws(), sim(5000), status, cmd, status, cmd])
    assert in_order == ["100", "7F0", "200", "0A0", "100", "7F0", "200", "0A0", "200", "0A0"]
    for late in (
        [ws(), sim(0), cmd, status, ws(), sim(5000), status, cmd, status, cmd],  # overtaken by VALVE_CMD
        [ws(), sim(0), cmd, ws(), status, sim(5000), status, cmd, status, cmd],  # after the next plant frame
        [ws(), sim(0), status, cmd, ws(), sim(5000), cmd, status, cmd, status],  # in the last answer and the goodbye
        [ws(), sim(0), status, cmd, ws(), status, cmd, sim(5000), status, cmd],  # an answer before the SIM_TIME it answers
    ):
        assert record(tmp_path, late) == in_order


def test_a_bus_error_frame_opens_its_cycle(tmp_path):
    """The emulator sends a bus error frame first in its cycle: it is that cycle's, stamped
    with it, wherever the last cycle's answer arrives."""
    from abs_common.errframes import error_frame

    c = load_contract()
    ws, sim, cmd, status = frame(c, "WHEEL_SPEEDS"), lambda us: frame(c, "SIM_TIME", SimTimeUs=us), frame(c, "VALVE_CMD"), frame(c, "ABS_STATUS")
    err = error_frame(["Restarted"])  # class 0x100: the wheel-speed frame's ID, as an error frame
    a = record(tmp_path, [ws, sim(0), status, cmd, err, ws, sim(5000), status, cmd])
    b = record(tmp_path, [ws, sim(0), cmd, err, status, ws, sim(5000), status, cmd])
    assert a == b == ["100", "7F0", "200", "0A0", "20000100", "100", "7F0", "200", "0A0"]
    t = [line.split()[0] for line in open(sorted(tmp_path.iterdir())[-1])]
    assert t[4] == "(946684800.005000)"  # the error frame at the start of its cycle (t = 5 ms)
