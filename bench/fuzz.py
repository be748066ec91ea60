"""Long fuzz run of the wire contract and the controller; prints its figures as JSON.

    python bench/fuzz.py --hostile 1000000

Hypothesis draws fuzz plans (seed, mutation rate and kinds, scenario; see
abs_testcell/fuzz.py) until the given number of hostile (mutated or injected) frames has been delivered; each plan is one closed-loop
stop of the controller against the emulator with mutated frames in both directions.
Exit code 1 if any plan found an exception, a frame outside its limits or an active
valve command in INIT or FAULT (hypothesis then shrinks it and prints the plan).
"""

from __future__ import annotations

import argparse
import json
import sys
import time


from hypothesis import HealthCheck, given, settings

from abs_testcell.fuzz import FuzzResult, check_plan, plans


def main() -> int:
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--hostile", type=int, default=1_000_000, help="hostile (mutated or injected) frames to deliver")
    a.add_argument("--per-plan", type=int, default=20_000, help="frame budget of one plan (one stop)")
    args = a.parse_args()
    total = FuzzResult()
    plans_run = [0]
    t0 = time.perf_counter()
    failure = None

    @settings(max_examples=20, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(plans(args.per_plan))
    def prop(plan):  # noqa: ANN001
        plans_run[0] += 1
        check_plan(plan, total)

    try:
        while total.mutated < args.hostile:  # rounds of 20 plans, each a fresh hypothesis run
            prop()
    except AssertionError as e:  # hypothesis has shrunk the failing plan and printed it
        failure = str(e)
    wall = time.perf_counter() - t0
    out = {
        "frames_delivered": total.frames,
        "hostile_frames": total.mutated,
        "mutations_by_kind": dict(sorted(total.by_kind.items())),
        "plans": plans_run[0],
        "control_steps": total.steps,
        "node_frames_checked": total.frames_checked,
        "valve_commands_checked": total.commands_checked,
        "exceptions": len(total.exceptions),
        "frames_out_of_limits": len(total.out_of_limits),
        "active_commands_in_init_or_fault": len(total.unsafe_commands),
        "cycles_by_state": dict(total.states),
        "final_faults": dict(total.faults),
        "wall_s": round(wall, 1),
        "frames_per_s": round(total.frames / wall),
        "hostile_frames_per_s": round(total.mutated / wall),
        "failure": failure,
    }
    print(json.dumps(out, indent=1))
    return 0 if total.findings == 0 and failure is None else 1


if __name__ == "__main__":
    sys.exit(main())
