"""plant-node run: emulate the test cell on the bus for one scenario."""

from __future__ import annotations

import argparse
import sys

from abs_common import config as cfgmod
from abs_common import realtime
from abs_common.bus import add_bus_arguments, open_bus, spec_from_args
from abs_common.cli import (
    add_realtime_arguments,
    mark_ready,
    realtime_flags_given,
    realtime_overrides,
    stop_on_signals,
    subcommand,
    write_summary,
)
from abs_common.errors import UserError

from ..config import load_plant, load_scenario
from ..loop import NoController, run_lockstep, run_realtime
from ..node import PlantNode


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "run", help="run a scenario on the bus")
    p.add_argument("scenario", nargs="?", help="scenario YAML, or its name among the shipped scenarios (as abs-testcell run)")
    p.add_argument("--scenario", dest="scenario_opt", metavar="SCENARIO", help=argparse.SUPPRESS)  # the old spelling
    p.add_argument("--config", help="plant YAML (default: the shipped plant.yaml)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="lock-step with a controller run with --clock sim (default)")
    mode.add_argument("--realtime", action="store_true", help="pace on the wall clock")
    p.add_argument("--ready-file", help="write this file once the bus is open")
    p.add_argument("--summary", metavar="FILE", help="write the run's counters as JSON at exit (frames sent per message, commands, deadlines)")
    p.add_argument("--quiet", action="store_true", help="no summary line at the end")
    add_realtime_arguments(p, default_priority=40, cpu_help="real time: pin the loop to this CPU")
    add_bus_arguments(p)
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    name = args.scenario or args.scenario_opt
    if not name:
        raise UserError("plant-node run: give a scenario (a YAML file or a shipped scenario's name)")
    if args.scenario and args.scenario_opt:
        raise UserError("plant-node run: give the scenario once (positional or --scenario)")
    flags = realtime_flags_given(args)
    if flags and not args.realtime:
        raise UserError(f"{', '.join(flags)}: real-time options need --realtime (lock-step runs as fast as it can)")
    scenario, spath = load_scenario(name)
    plant = load_plant(args.config, scenario, str(spath))
    rt = realtime_overrides(args)
    if rt:
        plant = cfgmod.override(plant, {"realtime": rt}, "command line")
    node = PlantNode(plant, scenario, lockstep=not args.realtime)
    stop = stop_on_signals()
    bus, why = open_bus(spec_from_args(args).merged(plant.bus.spec()), default_bitrate=node.contract.bitrate)
    failure = ""
    try:
        rt_line = realtime.apply(plant.realtime).line() if args.realtime else "lock-step"
        mark_ready(args.ready_file, why)
        runner = run_realtime if args.realtime else run_lockstep
        try:
            st = runner(bus, node, stop)
        except NoController as exc:
            failure, st = str(exc), node.stats
    finally:
        bus.shutdown()
    cell = node.cell
    write_summary(args.summary, {
        "node": "plant-node",
        "mode": "real time" if args.realtime else "lock-step",
        "bus": why,
        "cycles": st.cycles,
        "simulated_s": cell.cycle_time,
        "stopped_at_s": cell.stopped_at,
        "commands": st.commands,
        "rejected_commands": st.rejected_commands,
        "lost_commands": st.lost_commands,
        "late_cycles": st.late_cycles,
        "worst_lateness_us": st.worst_lateness_us,
        "send_errors": st.send_errors,
        "receive_errors": st.receive_errors,
        "extra": dict(st.extra),
        # the freshness verifier's own counts: a reused or rolled-back freshness value is "stale"
        "authentication": node.auth.counts() if node.auth is not None else None,
        "sent": node.contract.by_name(st.sent_by_id),
        "failure": failure or None,
    })
    if failure:
        raise UserError(failure, 1)
    if not args.quiet:
        print(
            f"plant-node: {'real time' if args.realtime else 'lock-step'} on {why}; "
            f"{st.cycles} cycles, {cell.cycle_time:.3f} s simulated, "
            f"stopped at {cell.stopped_at if cell.stopped_at is not None else '-'} s, "
            f"{st.commands} commands, {st.rejected_commands} rejected, {st.lost_commands} cycles without one, "
            f"{st.send_errors} send errors, {st.receive_errors} receive errors, "
            + "".join(f"{v} {k.replace('_', ' ')}, " for k, v in sorted(st.extra.items())) +
            f"{st.late_cycles} late cycles (worst {st.worst_lateness_us:.0f} us); real time: {rt_line}",
            file=sys.stderr,
        )
    return 0
