"""abs-node shadow: the controller on a live foreign bus, listening only (never transmits)."""

from __future__ import annotations

import argparse
import sys

from abs_common.bus import add_bus_arguments, open_bus, spec_from_args
from abs_common.cli import mark_ready, nonnegative, output_dir, stop_on_signals, subcommand
from abs_common.dbc import load_contract
from abs_common.errors import UserError

from ..config import load_abs

LISTEN_ONLY = ("It never transmits: the bus is wrapped so that a send is refused (and counted), and the loop sends nothing. "
               "Listen-only at the CAN controller (no ACK bits either) is a link setting on SocketCAN: "
               "ip link set can0 down; ip link set can0 type can bitrate 500000 listen-only on; ip link set can0 up.")


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(
        sub, "shadow",
        help="shadow mode: compute what the controller would command on a live foreign bus (a car's) and record it; never transmits",
        description="Listen on a live bus of another vehicle through a signal map (--map), run the controller on it as live, "
                    "record the bus (DIR/input.log), the computed commands (DIR/shadow.log), the run (DIR/shadow.json), the map "
                    "as used (DIR/map.yaml: abs-node replay DIR/input.log --map DIR/map.yaml --gaps live recomputes the same) "
                    "and the report (DIR/report.json .md .png). Stops on SIGINT/SIGTERM or after --duration. " + LISTEN_ONLY,
    )
    p.add_argument("--map", required=True, help="signal map YAML of the foreign bus (abs-node replay --map-help, docs/replay-maps.md)")
    p.add_argument("--config", help="controller YAML (a car: profile: vehicle, e.g. configs/maps/vehicle_abs.yaml)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--duration", type=_seconds, metavar="S", help="stop after S seconds (default: at SIGINT/SIGTERM)")
    p.add_argument("--warmup", type=_seconds, default=2.0, metavar="S",
                   help="cycles neither the map nor the DBC gives are measured over S s of the bus's traffic first "
                        "(recorded in DIR/warmup.log, not fed to the node; default 2)")
    p.add_argument("--ready-file", help="write this file once the bus is open and listened to")
    add_bus_arguments(p)
    p.set_defaults(func=_do)


_seconds = nonnegative("seconds")


def _do(args: argparse.Namespace) -> int:
    from ..foreign_report import summary_line
    from ..shadow import ListenOnlyBus, run_shadow
    from ..signalmap import load_foreign_map

    cfg = load_abs(args.config)
    contract = load_contract(cfg.dbc)
    fmap = load_foreign_map(args.map, contract, cfg)
    out = output_dir(args.out)
    stop = stop_on_signals()
    raw, why = open_bus(spec_from_args(args).merged(cfg.bus.spec()), default_bitrate=contract.bitrate)
    bus = ListenOnlyBus(raw)
    try:
        mark_ready(args.ready_file, f"shadow on {why} (listening only)")
        run = run_shadow(bus, fmap, cfg, contract, out, stop, args.duration, args.warmup)
    finally:
        bus.shutdown()
    st, res = run.stats, run.res
    trig = fmap.sources[fmap.trigger]
    if not trig.ok_t:
        raise UserError(f"shadow: no good {fmap.trigger} frame (id 0x{trig.msg.frame_id:X}, the map's trigger) among the "
                        f"{st.fed} frames after the warm-up on {why}: nothing computed (DIR/input.log holds them)", 1)
    src = ", ".join(f"{n} {c['cycle_ms']:g} ms {c['cycle_from'].split(' (')[0]}" for n, c in run.cycles.items() if c["cycle_ms"] is not None)
    print(f"abs-node shadow on {why}: {st.received} frames received ({st.warmup_frames} in the warm-up), {res.steps} control steps "
          f"({res.watchdog_steps} watchdog), {res.recomputed_commands} commands computed, 0 frames sent "
          f"({run.refused} send attempts refused); cycles: {src}"
          + (f"; {summary_line(run.report)}" if run.report else ""),
          file=sys.stderr)
    return 0
