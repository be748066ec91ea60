"""Property-based fuzzing of the wire contract and the controller (short run; the long
one is bench/fuzz.py). See abs_testcell/fuzz.py for the mutations and the checks."""

from __future__ import annotations

import can
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from abs_common.wire import Parser
from abs_testcell.fuzz import KINDS, FuzzPlan, FuzzResult, check_plan, plans, run_episode


@settings(max_examples=12, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(plans(4000))
def test_closed_loop_fuzz_never_crashes_nor_commands_unsafely(plan):
    check_plan(plan)


@settings(max_examples=300, deadline=None, database=None)
@given(
    arb=st.integers(0, 0x1FFFFFFF),
    ext=st.booleans(),
    data=st.binary(min_size=0, max_size=8),
    kind=st.sampled_from(["data", "remote", "error", "fd"]),
)
def test_parser_takes_any_frame(contract, arb, ext, data, kind):
    """Any frame python-can can hand over gets a result code, never an exception."""
    if not ext:
        arb &= 0x7FF
    p = Parser(contract, [m.name for m in contract.db.messages])
    m = can.Message(arbitration_id=arb, is_extended_id=ext, data=data, dlc=len(data),
                    is_remote_frame=kind == "remote", is_error_frame=kind == "error", is_fd=kind == "fd")
    assert isinstance(p.feed(m, 0), str)


def test_each_kind_alone_keeps_the_properties():
    """Every mutation kind at a high rate on its own: fail-safe, never an unsafe command."""
    total = FuzzResult()
    for i, k in enumerate(KINDS):
        res = check_plan(FuzzPlan(seed=100 + i, p_mutate=0.2, kinds=(k,), max_frames=2500, inject=2.0), total)
        assert res.by_kind[k] > 100
    assert total.mutated > 10000 and total.commands_checked > 500


def test_forged_frames_reach_the_controller_and_it_stays_safe():
    """Frames with a valid CRC and counter but random signals pass the wire checks: the
    supervisor's plausibility checks must catch them (FAULT), and every command in FAULT
    is passive."""
    res = check_plan(FuzzPlan(seed=7, p_mutate=0.05, kinds=("forged",), max_frames=6000))
    assert res.states["FAULT"] > 0 and res.faults
    assert res.commands_checked > 500


def test_plan_replays_exactly():
    a = run_episode(FuzzPlan(seed=3, p_mutate=0.1, max_frames=3000, inject=1.0))
    b = run_episode(FuzzPlan(seed=3, p_mutate=0.1, max_frames=3000, inject=1.0))
    assert (a.frames, a.mutated, a.steps, dict(a.faults), dict(a.by_kind)) == (b.frames, b.mutated, b.steps, dict(b.faults), dict(b.by_kind))
    assert np.isfinite(a.frames)
