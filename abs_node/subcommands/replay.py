"""abs-node replay: the controller on captured CAN logs, or a log played onto a live bus."""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import can

from abs_common.cli import subcommand
from abs_common.bus import BusSpec, add_bus_arguments, open_bus, spec_from_args
from abs_common.cli import nonnegative, output_dir, stop_on_signals
from abs_common.dbc import load_contract
from abs_common.errors import UserError

from ..config import load_abs
from ..replay import load_map, merged_log, replay


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "replay", help="re-run the controller on logs (or --to-bus: play a log onto a bus)")
    p.add_argument("logs", nargs="*", metavar="LOG", help="log files in any format python-can reads (.asc .blf .log .trc .csv .mf4, .gz)")
    p.add_argument("--config", help="controller YAML (for a bit-exact replay: the run's abs_node.yaml)")
    p.add_argument("--out", help="output directory (replay.json, replay.log: the input with the recomputed controller frames, decoded/*.csv)")
    p.add_argument("--map", help="signal map YAML for logs that follow another DBC (a car's bus; --map-help, docs/replay-maps.md)")
    p.add_argument("--map-help", action="store_true", help="print the signal map's schema and exit")
    p.add_argument("--gaps", choices=("bridge", "live"), help="--map: across the capture's gaps bridge the node (default: the map's gaps:) "
                   "or let it react as live (timeouts, faults)")
    p.add_argument("--fail-on", action="append", choices=("fault", "activation"), default=[],
                   help="--map: exit 1 on a fault outside the capture gaps / on any activation (repeatable)")
    p.add_argument("--tolerance", type=_tolerance, default=1.0, help="largest duty difference (percent) that still agrees (default 1)")
    p.add_argument("--bit-exact", action="store_true", help="agree only if every recomputed command equals the logged one byte for byte")
    p.add_argument("--no-compare", action="store_true", help="recompute only (logs without the controller's commands, e.g. a car's): "
                   "no comparison; the replay still fails if it ran no control step")
    p.add_argument("--no-report", action="store_true", help="skip replay.log and the CSV files")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    g = p.add_argument_group("--to-bus (python-can player semantics)")
    g.add_argument("--to-bus", action="store_true", help="play the log onto the bus in real time instead of replaying the controller")
    g.add_argument("--ignore-timestamps", action="store_true", help="send as fast as possible")
    g.add_argument("--gap", type=float, default=0.0001, help="least time between frames, s")
    g.add_argument("--skip", type=float, default=60.0, help="pauses longer than this are skipped, s")
    g.add_argument("--channel-map", nargs="+", default=[], metavar="LOG=BUS", help="send frames of log channel LOG to bus channel BUS (frames of other channels are not sent)")
    g.add_argument("--error-frames", action="store_true", help="also send error frames")
    add_bus_arguments(p)
    p.set_defaults(func=_do)


_tolerance = nonnegative("a percentage")


def _out_dirs(out: str | None, logs: list[str]) -> list[Path | None]:
    """One output directory per log: ``--out`` itself for one log; for several, a
    subdirectory named after each log, made unique (``a/run.log b/run.log`` -> ``a-run``,
    ``b-run``), so no replay overwrites another's."""
    if not out:
        return [None] * len(logs)
    base = output_dir(out)
    if len(logs) == 1:
        return [base]
    paths = [Path(x) for x in logs]
    names = [p.name.split(".")[0] for p in paths]
    if len(set(names)) < len(names):
        names = [f"{p.resolve().parent.name}-{n}" for p, n in zip(paths, names)]
    seen: dict[str, int] = {}
    unique = []
    for n in names:
        k = seen.get(n, 0)
        seen[n] = k + 1
        unique.append(n if k == 0 else f"{n}-{k + 1}")
    return [base / n for n in unique]


def _do(args: argparse.Namespace) -> int:
    if args.map_help:
        from ..signalmap import MAP_HELP

        print(MAP_HELP)
        return 0
    if not args.logs:
        raise UserError("replay: give at least one LOG", 2)
    if args.to_bus:
        return _to_bus(args)
    if (args.gaps or args.fail_on) and not args.map:
        raise UserError("--gaps and --fail-on are for a foreign log (--map)", 2)
    cfg = load_abs(args.config)
    contract = load_contract(cfg.dbc)  # the config's DBC, as the live node would load it
    if args.map:
        from ..signalmap import load_foreign_map

        fmap = load_foreign_map(args.map, contract, cfg)
        worst = 0
        for path, out in zip(args.logs, _out_dirs(args.out, args.logs)):
            worst = max(worst, _replay_foreign(Path(path), out, args, cfg, contract, fmap))
        return worst
    smap = load_map(args.map, contract)
    worst = 0
    for path, out in zip(args.logs, _out_dirs(args.out, args.logs)):
        worst = max(worst, _replay_one(Path(path), out, args, cfg, contract, smap))
    return worst


class _Progress:
    """A progress bar from the share of the file read (long logs on a terminal only)."""

    def __init__(self, source: Any, path: Path, quiet: bool) -> None:
        self.source = source
        self.quiet = quiet or path.stat().st_size < 2_000_000 or not sys.stderr.isatty()
        self.t0 = time.monotonic()

    def __call__(self, frames: int) -> None:
        if self.quiet:
            return
        frac = self.source.fraction() or 0.0
        rate = frames / max(1e-6, time.monotonic() - self.t0)
        sys.stderr.write(f"\r  [{'#' * int(30 * frac):<30}] {frac * 100:5.1f} %  {frames} frames  {rate / 1000:.0f} k/s")
        sys.stderr.flush()

    def done(self) -> None:
        if not self.quiet:
            sys.stderr.write("\n")


def _replay_one(path: Path, out: Path | None, args: argparse.Namespace, cfg, contract, smap) -> int:  # noqa: ANN001
    from abs_common.logs import LogSource, LogStats

    stats = LogStats()
    t0 = time.perf_counter()
    source = LogSource(path, stats)
    progress = _Progress(source, path, args.quiet)
    res = replay(source, cfg, contract, smap, progress=progress, status_frames=not (args.no_report or out is None))
    wall = time.perf_counter() - t0
    progress.done()
    if res.frames == 0:
        raise UserError(f"{path}: the log holds no frames{': ' + stats.read_error if stats.read_error else ''}", 1)
    res.read_error = stats.read_error
    cmp = res.comparison(args.tolerance)
    agree = cmp.get("agree")
    if args.bit_exact and cmp.get("compared"):
        agree = bool(cmp.get("bit_exact"))
    summary = {
        "log": str(path),
        "clock": res.clock,
        "frames": res.frames,
        "frames_per_s": round(res.frames / wall) if wall > 0 else None,
        "steps": res.steps,
        "watchdog_steps": res.watchdog_steps,
        "logged_commands": res.logged_commands,
        "recomputed_commands": res.recomputed_commands,
        "goodbye_commands": res.goodbyes,
        "comparison": cmp,
        "damage": {
            "read_error": res.read_error or None,
            "corrupt_lines": stats.corrupt_lines,
            "unknown_id": res.unknown_id,
            "untranslated": res.untranslated,
            "error_frames": res.error_frames,
            "remote_frames": res.remote_frames,
            "time_backwards": res.time_backwards,
            "gaps_over_1s": res.gaps,
            "rejected_by_checks": res.rejected,
        },
    }
    failure = _failure(res, cmp, args.no_compare)
    summary["failure"] = failure
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "replay.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        if not args.no_report and not failure:
            _outputs(out, path, res, contract, smap)
    print(_line(summary, agree))
    if failure:
        print(f"error: {path}: {failure}", file=sys.stderr)
        return 1
    if args.no_compare:
        return 0
    return 0 if agree else 1


def _replay_foreign(path: Path, out: Path | None, args: argparse.Namespace, cfg, contract, fmap) -> int:  # noqa: ANN001
    """A log of another vehicle's bus through a signal map: the controller recomputed (nothing
    to compare), the report of what it did (report.json, report.md, report.png)."""
    from abs_common.logs import LogStats

    from ..foreign_report import build_report, fail_reasons, run_foreign, summary_line, write_markdown, write_png

    if not path.exists():
        raise UserError(f"{path}: no such log", 2)
    stats = LogStats()
    t0 = time.perf_counter()
    run = run_foreign(path, cfg, contract, fmap, args.gaps, stats)
    wall = time.perf_counter() - t0
    res = run.res
    if res.frames == 0:
        raise UserError(f"{path}: the log holds no frames{': ' + stats.read_error if stats.read_error else ''}", 1)
    res.read_error = stats.read_error
    rep = build_report(run, contract)
    rep["log"] = str(path)
    failure = _failure(res, {"compared": 0}, True)
    if not failure and not run.frames:
        failure = f"the map made no frame of the log's {res.frames} frames"
    if failure and run.trace.frames and not fmap.sources[fmap.trigger].ok_t:
        failure += f" (no good {fmap.trigger} frame, id 0x{fmap.sources[fmap.trigger].msg.frame_id:X}{', channel ' + fmap.channel if fmap.channel else ''})"
    gate = fail_reasons(rep, args.fail_on)
    summary = {
        "log": str(path),
        "clock": res.clock,
        "map": str(fmap.path),
        "frames": res.frames,
        "frames_per_s": round(res.frames / wall) if wall > 0 else None,
        "steps": res.steps,
        "watchdog_steps": res.watchdog_steps,
        "recomputed_commands": res.recomputed_commands,
        "comparison": {"compared": 0, "agree": None},
        "damage": {"read_error": res.read_error or None, "corrupt_lines": stats.corrupt_lines,
                   "rejected_by_checks": rep["frames"]["rejected_by_checks"], "time_backwards": res.time_backwards},
        "failure": failure,
        "gate": gate,
        "summary": summary_line(rep),
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "replay.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        slim = {k: v for k, v in rep.items() if k != "series"}
        (out / "report.json").write_text(json.dumps(slim, indent=1) + "\n", encoding="utf-8")
        if not failure:
            write_markdown(rep, out / "report.md")
            write_png(rep, run, out / "report.png")
            if not args.no_report:
                _outputs(out, path, res, contract, None, frames=run.frames)
    print(f"{path}: {res.frames} frames, {res.steps} control steps ({res.clock} clock, period {run.cfg.period_ms:g} ms, profile {run.cfg.profile}; "
          "a foreign log: no logged commands to compare); "
          + summary["summary"] + (f"; {', '.join(f'{k} {v}' for k, v in summary['damage'].items() if v)}" if any(summary["damage"].values()) else ""))
    if failure:
        print(f"error: {path}: {failure}", file=sys.stderr)
        return 1
    if gate:
        print(f"error: {path}: --fail-on: {'; '.join(gate)}", file=sys.stderr)
        return 1
    return 0


def _failure(res, cmp: dict, no_compare: bool) -> str:  # noqa: ANN001 - ReplayResult
    """Why the replay measured too little to pass (empty when it did not)."""
    if res.steps == 0:
        return f"the controller ran no control step on the log's {res.frames} frames (no trigger frame it could use)"
    if no_compare:
        return ""
    trigger_steps = res.steps - res.watchdog_steps
    # a node stopped mid-cycle (its goodbye logged) never answered that cycle's trigger
    expected = max(trigger_steps - res.goodbyes, res.logged_commands)
    compared = cmp.get("compared", 0)
    if compared < expected:
        why = (
            "the log holds no controller commands (a foreign log? --no-compare recomputes only)"
            if res.logged_commands == 0
            else f"the log holds {res.logged_commands} commands for {trigger_steps} trigger cycles"
        )
        return f"compared only {compared} of {expected} commands: {why}"
    return ""


def _line(s: dict, agree: bool | None) -> str:
    c = s["comparison"]
    if not c.get("compared"):
        verdict = "no logged commands to compare"
    else:
        verdict = (
            f"{'AGREE' if agree else 'DIFFER'}: {c['compared']} commands, max duty difference {c['max_duty_difference_pct']:.3f} %, "
            f"rms {c['rms_duty_difference_pct']:.3f} %, bit-exact {'yes' if c['bit_exact'] else 'no'}"
            + ("" if c["first_divergence_s"] is None else f", first divergence at {c['first_divergence_s']:.4f} s")
        )
    d = s["damage"]
    bad = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in d.items() if v)
    return f"{s['log']}: {s['frames']} frames ({s['frames_per_s']} /s), {s['clock']} clock; {verdict}" + (f"; {bad}" if bad else "")


def _outputs(out: Path, path: Path, res, contract, smap, frames: Any = None) -> None:  # noqa: ANN001
    """``replay.log``: the input with the recomputed controller frames in place of the
    logged ones, in candump format (the record of the replay: ``abs-testcell report
    D/replay.log`` gives the test cell's report of it); every decoded message as CSV."""
    from abs_common.candump import CandumpWriter
    from abs_common.logs import LogSource, read_messages

    abs_ids = {m.frame_id for m in contract.sent_by("ABS")}
    if frames is None:
        frames = LogSource(path)
    if smap is not None:
        frames = (f for m in frames for f in (smap.translate(m) or ([m] if m.arbitration_id in contract.by_id else [])))
    writer = CandumpWriter(str(out / "replay.log"))
    try:

        def record() -> Any:
            for m in merged_log(frames, res.out_frames, abs_ids):
                writer.on_message_received(m)
                yield m

        data = read_messages(record(), str(out / "replay.log"), contract)
    finally:
        writer.stop()
    dec = out / "decoded"
    dec.mkdir(exist_ok=True)
    for name, ser in data.series.items():
        with open(dec / f"{name}.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            keys = list(ser.sig)
            w.writerow(["time_s", *keys])
            for i in range(len(ser.t)):
                w.writerow([f"{ser.t[i]:.6f}", *(f"{ser.sig[k][i]:.6g}" for k in keys)])


def _to_bus(args: argparse.Namespace) -> int:
    from abs_common.logs import LogStats, iter_log

    spec = spec_from_args(args)
    if not args.gap >= 0:
        raise UserError(f"--gap {args.gap}: expected a time >= 0 s")
    if not args.skip > 0:
        raise UserError(f"--skip {args.skip}: expected a time > 0 s")
    mapping = {}
    for item in args.channel_map:
        a, eq, b = item.partition("=")
        if not eq or not a.strip() or not b.strip():
            raise UserError(f"--channel-map {item!r}: expected LOG=BUS, both non-empty")
        mapping[a.strip()] = b.strip()
    buses: dict[str | None, can.BusABC] = {}
    stop = stop_on_signals()
    try:
        if mapping:
            for log_ch, bus_ch in mapping.items():
                buses[log_ch], why = open_bus(BusSpec(spec.interface, bus_ch, spec.bitrate, spec.kwargs))
        else:
            buses[None], why = open_bus(spec)
        sent = skipped = failed = 0
        for path in args.logs:
            stats = LogStats()
            source = iter_log(path, stats)
            if not args.error_frames:
                source = (m for m in source if not m.is_error_frame)
            sync = can.MessageSync(source, timestamps=not args.ignore_timestamps, gap=args.gap, skip=args.skip)
            for m in sync:
                if stop.is_set():
                    break
                bus = buses.get(str(m.channel)) if mapping else buses[None]
                if bus is None:
                    skipped += 1
                    continue
                try:
                    bus.send(m, timeout=0.1)
                    sent += 1
                except can.CanError:
                    failed += 1
            if stats.read_error:
                print(f"{path}: stopped at a damaged record: {stats.read_error}", file=sys.stderr)
        print(f"abs-node replay --to-bus: {sent} frames sent on {why}, {skipped} of unmapped channels, {failed} failed", file=sys.stderr)
    finally:
        for b in buses.values():
            b.shutdown()
    return 0
