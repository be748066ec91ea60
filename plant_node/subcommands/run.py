"""plant-node run: emulate the test cell on the bus for one scenario."""

from __future__ import annotations

import argparse
import sys

from abs_common.bus import add_bus_arguments, open_bus, spec_from_args
from abs_common import config as cfgmod
from abs_common import realtime
from abs_common.cli import mark_ready, stop_on_signals

from ..config import load_plant, load_scenario
from ..node import PlantNode, run_lockstep, run_realtime


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a scenario on the bus")
    p.add_argument("--config", help="plant YAML (default: configs/plant.yaml)")
    p.add_argument("--scenario", required=True, help="scenario YAML, or its name in configs/scenarios/")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="lock-step with the controller (default)")
    mode.add_argument("--realtime", action="store_true", help="pace on the wall clock")
    p.add_argument("--ready-file", help="write this file once the bus is open")
    p.add_argument("--sched-fifo", type=int, metavar="PRIO", help="real time: SCHED_FIFO at this priority")
    p.add_argument("--cpu", type=int, help="real time: pin the loop to this CPU")
    p.add_argument("--quiet", action="store_true", help="no summary line at the end")
    add_bus_arguments(p)
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    scenario, spath = load_scenario(args.scenario)
    plant = load_plant(args.config, scenario, str(spath))
    if args.sched_fifo is not None or args.cpu is not None:
        rt = cfgmod.to_dict(plant.realtime)
        if args.sched_fifo is not None:
            rt.update(sched_fifo=True, priority=args.sched_fifo)
        if args.cpu is not None:
            rt["cpu"] = args.cpu
        plant = cfgmod.build(type(plant), {**cfgmod.to_dict(plant), "realtime": rt}, "command line")
    node = PlantNode(plant, scenario, lockstep=not args.realtime)
    stop = stop_on_signals()
    bus, why = open_bus(spec_from_args(args).merged(plant.bus.spec()), default_bitrate=node.contract.bitrate)
    try:
        rt_line = realtime.apply(plant.realtime).line() if args.realtime else "lock-step"
        mark_ready(args.ready_file, why)
        runner = run_realtime if args.realtime else run_lockstep
        st = runner(bus, node, stop)
    finally:
        bus.shutdown()
    if not args.quiet:
        cell = node.cell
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
