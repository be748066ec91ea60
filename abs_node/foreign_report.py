"""The replay of a foreign log (another vehicle's bus, through a signal map) and its report.

``run_foreign`` reads the log once through the map (checks, decoding, cycles, capture gaps:
``abs_node.signalmap``), runs the controller on this project's frames the map makes, and
``build_report`` says what a brake engineer asks first: the state timeline; each activation
(when, which wheel, why, how long, the release duty); each fault and DEGRADED episode with
the foreign frames before it, and whether it fell in a capture gap; the estimate against the
map's reference speed (max and RMS, km/h and %, above 5 km/h, outside the capture gaps);
``write_png`` draws it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from abs_common import config as cfgmod
from abs_common.dbc import Contract
from abs_common.wire import Codec

from .config import AbsConfig
from .replay import ReplayResult, replay
from .signalmap import ForeignMap, Trace

COMPARE_ABOVE_KMH = 5.0
FAULT_WINDOW_S = 0.3  # the foreign frames listed before a fault
CODE_MESSAGE = {"WHEEL": "WHEEL_SPEEDS", "MOTION": "VEHICLE_MOTION", "ACCEL": "VEHICLE_MOTION", "BRAKE": "BRAKE_STATUS"}


@dataclass
class ForeignRun:
    fmap: ForeignMap
    trace: Trace
    cfg: AbsConfig
    res: ReplayResult
    frames: list[can.Message]  # this project's frames the map made (the node's input)
    bridge: bool


def node_config(cfg: AbsConfig, fmap: ForeignMap) -> AbsConfig:
    """The controller's config for the foreign bus: the period is the trigger message's
    cycle (the node steps on each of its frames); the node's message timeout is the longest
    timeout of the foreign messages it needs, plus one cycle (the map emits a message with
    the next trigger after its source frame)."""
    trig = fmap.sources[fmap.trigger]
    period = float(fmap.period_ms or trig.cycle_ms or cfg.period_ms)
    period = min(100.0, max(1.0, period))
    used = {m for ex in fmap.exprs.values() for e in ex.values() for m, _ in e.refs}
    tmo = max((fmap.sources[m].timeout_ms or 0.0) for m in used) if used else 3 * period
    over: dict[str, Any] = {"period_ms": period, "deadline_ms": min(cfg.deadline_ms, period),
                            "wire": {"timeout_cycles": min(100.0, max(cfg.wire.timeout_cycles, (tmo + period) / period))}}
    return cfgmod.override(cfg, over, f"{fmap.path}: the foreign bus's timing")


def run_foreign(path: str | Path, cfg: AbsConfig, contract: Contract, fmap: ForeignMap, gaps: str | None = None,
                stats: Any = None) -> ForeignRun:
    from abs_common.logs import LogSource

    tr = fmap.read(LogSource(path, stats) if stats is not None else LogSource(path))
    fmap.plan(tr)
    bridge = (gaps or fmap.gaps) == "bridge"
    ncfg = node_config(cfg, fmap)
    frames = fmap.frames(tr, bridge)
    if frames:
        res = replay(iter(frames), ncfg, contract, None, sim_clock=False, status_frames=True)
    else:
        res = ReplayResult(clock="wall")
    account(res, tr)
    return ForeignRun(fmap, tr, ncfg, res, frames, bridge)


def account(res: ReplayResult, tr: Trace) -> None:
    """The replay's counts in terms of the foreign frames read (not this project's it made)."""
    res.frames = tr.frames
    res.t0 = tr.t0
    res.untranslated = tr.untranslated
    res.error_frames = tr.other


def _segments(t: list[float], v: list[Any]) -> list[tuple[float, float, Any]]:
    out: list[tuple[float, float, Any]] = []
    for i, x in enumerate(v):
        if out and out[-1][2] == x:
            out[-1] = (out[-1][0], t[i], x)
        else:
            out.append((t[i], t[i], x))
    return out


def build_report(run: ForeignRun, contract: Contract) -> dict[str, Any]:
    import numpy as np

    fm, tr, res = run.fmap, run.trace, run.res
    t0 = tr.t0 or 0.0
    chans = [c for c in contract.channels]
    st_spec = contract.message("ABS_STATUS")
    st_codec = Codec(st_spec.cantools_message)
    cmd_spec = contract.message("VALVE_CMD")
    cmd_codec = Codec(cmd_spec.cantools_message)
    slip_spec = contract.message("ABS_SLIP") if "ABS_SLIP" in {m.name for m in contract.sent_by("ABS")} else None
    states = {v: k for k, v in contract.choices("ABS_STATUS", "State").items()}
    codes = {v: k for k, v in contract.choices("ABS_STATUS", "FaultCode").items()}
    T, S, C, W, V, A = [], [], [], [], [], []
    duty: list[tuple[float, ...]] = []
    dt_t: list[float] = []
    slips: list[tuple[float, tuple[float, ...]]] = []
    for t, fid, data in res.out_frames:
        if fid == st_spec.frame_id:
            d = st_codec.decode(data)
            T.append(t - t0)
            S.append(states.get(int(d["State"]), str(int(d["State"]))))
            C.append(codes.get(int(d["FaultCode"]), str(int(d["FaultCode"]))))
            W.append(int(d.get("FaultWheel", 0)))
            V.append(float(d["VehSpeedEst"]))
            A.append(tuple(int(d["Active" + c.suffix]) for c in chans))
        elif fid == cmd_spec.frame_id:
            d = cmd_codec.decode(data)
            dt_t.append(t - t0)
            duty.append(tuple((d["Duty" + c.suffix] if "Duty" + c.suffix in d else d["ApplyDuty" + c.suffix] - d["ReleaseDuty" + c.suffix]) for c in chans))
        elif slip_spec is not None and fid == slip_spec.frame_id:
            d = Codec(slip_spec.cantools_message).decode(data)
            slips.append((t - t0, tuple(d["Slip" + c.suffix] for c in chans)))
    gaps_rel = [(a - t0, b - t0) for a, b in tr.capture]
    latch = run.cfg.supervisor.timeout_latch_ms / 1e3 + run.cfg.wire.timeout_cycles * run.cfg.dt

    def in_gap(t: float, after: float | None = None) -> bool:  # in a capture gap, or within the timeout and latch after one
        x = latch if after is None else after
        return any(a <= t <= b + x for a, b in gaps_rel)

    # ---- the state timeline
    timeline = [{"from_s": round(a, 3), "to_s": round(b, 3), "state": s[0], "code": s[1]}
                for a, b, s in _segments(T, list(zip(S, C)))]
    # ---- pedal (this project's BRAKE_STATUS as the node saw it)
    bs = contract.message("BRAKE_STATUS")
    bs_codec = Codec(bs.cantools_message)
    ped_t, ped_v = [], []
    for f in run.frames:
        if f.arbitration_id == bs.frame_id:
            ped_t.append(f.timestamp - t0)
            ped_v.append(int(bs_codec.decode(f.data)["PedalSwitch"]))
    # ---- activations
    acts = []
    active = [any(a) for a in A]
    i = 0
    while i < len(active):
        if not active[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(active) and active[j + 1]:
            j += 1
        a, b = T[i], T[j]
        wheels = sorted({chans[k].name for x in A[i:j + 1] for k, on in enumerate(x) if on})
        k0 = int(np.searchsorted(dt_t, a))
        k1 = int(np.searchsorted(dt_t, b, "right"))
        rel = [max(0.0, -u) for row in duty[k0:k1] for u in row]
        pk = int(np.searchsorted(ped_t, a, "right")) - 1
        pedal = bool(ped_v[pk]) if pk >= 0 else False
        sl = [s for ts, s in slips if a <= ts <= b]
        worst = min((x for s in sl for x in s), default=0.0) if pedal else max((x for s in sl for x in s), default=0.0)
        acts.append({
            "start_s": round(a, 3), "end_s": round(b, 3), "duration_s": round(b - a + run.cfg.dt, 3), "wheels": wheels,
            "why": ("braking: pedal on" if pedal else "antispin: pedal off") + (f", slip reached {worst:.3f}" if sl else ""),
            "max_release_duty_pct": round(max(rel, default=0.0), 1),
            "mean_release_duty_pct": round(sum(rel) / len(rel), 1) if rel else 0.0,
            "in_capture_gap": in_gap(a),
        })
        i = j + 1
    # ---- faults and DEGRADED episodes, with the foreign frames before them
    def frames_before(t: float, code: str) -> list[dict]:
        ours = next((m for k, m in CODE_MESSAGE.items() if k in code), None)
        need = {m for e in fm.exprs.get(ours, {}).values() for m, _ in e.refs} if ours else set(fm.sources)
        out = []
        for name in sorted(need):
            s = fm.sources[name]
            sigs = sorted({sg for ex in fm.exprs.values() for e in ex.values() for m, sg in e.refs if m == name})
            lo = int(np.searchsorted(s.ok_t, t + t0 - FAULT_WINDOW_S))
            hi = int(np.searchsorted(s.ok_t, t + t0, "right"))
            for k in range(lo, hi):
                out.append({"t_s": round(s.ok_t[k] - t0, 4), "message": name, "id": f"0x{s.msg.frame_id:X}",
                            "values": {g: round(float(s.ok_v[k][g]), 4) for g in sigs}})
            for rt, why, data in s.rejected:
                if t + t0 - FAULT_WINDOW_S <= rt <= t + t0:
                    out.append({"t_s": round(rt - t0, 4), "message": name, "id": f"0x{s.msg.frame_id:X}", "rejected": why, "data": data})
        if not out:
            return [{"note": f"no {', '.join(sorted(need))} frame in the {FAULT_WINDOW_S} s before"}]
        return sorted(out, key=lambda x: x["t_s"])[-12:]

    faults, degraded = [], []
    prev = None
    for k in range(len(S)):
        if S[k] != prev and S[k] in ("FAULT", "DEGRADED"):
            wheels = [chans[b].name for b in range(len(chans)) if W[k] >> b & 1]
            item = {"t_s": round(T[k], 3), "code": C[k], "wheels": wheels, "in_capture_gap": in_gap(T[k]),
                    "frames_before": frames_before(T[k], C[k])}
            (faults if S[k] == "FAULT" else degraded).append(item)
        prev = S[k]
    # ---- the estimate against the reference
    est: dict[str, Any] = {"reference": None}
    if fm.reference is not None:
        rt = np.asarray(tr.ref_t) - t0
        rv = np.asarray(tr.ref_v)
        ref_name = " ".join(f"{m}.{s}" for m, s in fm.reference.refs)
        est = {"reference": ref_name, "above_kmh": COMPARE_ABOVE_KMH}
        if len(rt) and T:
            ve = np.interp(rt, np.asarray(T), np.asarray(V))
            fresh = np.asarray([s not in ("INIT",) for s in S])
            ok = rv * 3.6 > COMPARE_ABOVE_KMH
            ok &= np.interp(rt, np.asarray(T), fresh.astype(float)) > 0.5
            gap = np.asarray([in_gap(x, 0.0) for x in rt]) if gaps_rel else np.zeros(len(rt), bool)
            for key, mask in (("outside_gaps", ok & ~gap), ("all", ok)):
                e = (ve - rv)[mask]
                r = rv[mask]
                if len(e) == 0:
                    est[key] = {"compared": 0}
                    continue
                est[key] = {
                    "compared": int(len(e)),
                    "max_error_kmh": round(float(np.max(np.abs(e))) * 3.6, 3),
                    "rms_error_kmh": round(float(np.sqrt(np.mean(e * e))) * 3.6, 3),
                    "mean_error_kmh": round(float(np.mean(e)) * 3.6, 3),
                    "max_error_pct": round(float(np.max(np.abs(e / r))) * 100, 2),
                    "rms_error_pct": round(float(np.sqrt(np.mean((e / r) ** 2))) * 100, 3),
                }
    silent = [{"message": g.message, "from_s": round(g.a - t0, 3), "to_s": round(g.b - t0, 3), "bus_rate_per_s": g.rate}
              for g in tr.gaps if g.kind == "silent"]
    dur = (tr.t_last - t0) if tr.t0 is not None else 0.0
    return {
        "map": str(fm.path),
        "foreign_dbc": fm.dbc_name,
        "channel": fm.channel,
        "profile": run.cfg.profile,
        "period_ms": run.cfg.period_ms,
        "node_timeout_ms": round(run.cfg.wire.timeout_cycles * run.cfg.period_ms, 1),
        "duration_s": round(dur, 3),
        "sources": fm.summary(),
        "frames": {"log": tr.frames, "other_channel": tr.other_channel, "not_mapped": tr.untranslated,
                   "rejected_by_checks": sum(len(s.rejected) for s in fm.sources.values()),
                   "made": len(run.frames), "not_made_stale_source": tr.stale},
        "capture": {
            "mode": "bridge" if run.bridge else "live",
            "bus_rate_per_s": round(tr.usual_rate), "log_rate_per_s": round(tr.log_rate),
            "gaps": len(gaps_rel), "gap_s": round(sum(b - a for a, b in gaps_rel), 3),
            "longest_s": round(max((b - a for a, b in gaps_rel), default=0.0), 3),
            "bridged_cycles": tr.bridged_cycles,
            "intervals_s": [[round(a, 3), round(b, 3)] for a, b in gaps_rel],
            "silent_gaps": silent,
        },
        "timeline": timeline,
        "activations": acts,
        "faults": faults,
        "degraded": degraded,
        "estimate": est,
        "series": {"t": T, "v": V, "state": S},
    }


def summary_line(rep: dict[str, Any]) -> str:
    acts, faults, deg = rep["activations"], rep["faults"], rep["degraded"]
    fo = [f for f in faults if not f["in_capture_gap"]]
    do = [d for d in deg if not d["in_capture_gap"]]
    cap = rep["capture"]
    parts = [
        f"{len(acts)} activation{'s' if len(acts) != 1 else ''}"
        + (f" (max release duty {max(a['max_release_duty_pct'] for a in acts):.0f} %)" if acts else ""),
        f"{len(faults)} fault{'s' if len(faults) != 1 else ''}" + (f" ({len(faults) - len(fo)} in capture gaps)" if faults else "")
        + ("" if not faults else ": " + ", ".join(sorted({f['code'] for f in faults}))),
        f"{len(deg)} DEGRADED" + (f" ({len(deg) - len(do)} in capture gaps)" if deg else ""),
        f"{cap['gaps']} capture gaps ({cap['gap_s']:.1f} s, {cap['mode']})",
    ]
    e = rep["estimate"]
    if e.get("reference"):
        o = e.get("outside_gaps") or {}
        if o.get("compared"):
            parts.append(f"estimate vs {e['reference']} above {e['above_kmh']:g} km/h outside gaps: RMS {o['rms_error_kmh']:.2f} km/h "
                         f"({o['rms_error_pct']:.2f} %), max {o['max_error_kmh']:.2f} km/h")
        else:
            parts.append(f"estimate vs {e['reference']}: nothing to compare")
    final = rep["timeline"][-1]["state"] if rep["timeline"] else "none"
    parts.append(f"final state {final}")
    return "; ".join(parts)


def write_markdown(rep: dict[str, Any], path: Path) -> None:
    L = [f"# {rep.get('title') or 'Replay of ' + rep.get('log', '') + ' on a foreign bus'}", "",
         f"Map `{rep['map']}` (foreign DBC {rep['foreign_dbc']}, channel {rep['channel'] or 'all'}); profile `{rep['profile']}`, "
         f"period {rep['period_ms']:g} ms, node timeout {rep['node_timeout_ms']:g} ms; {rep['duration_s']:.1f} s of log.", "",
         "## Summary", "", summary_line(rep), "", "## Sources", "",
         "| message | id | frames | cycle ms | from | timeout ms | checks | rejected |", "|---|---|---|---|---|---|---|---|"]
    for n, s in rep["sources"].items():
        L.append(f"| {n} | {s['id']} | {s['frames']} | {s['cycle_ms']} | {s['cycle_from']} | {s['timeout_ms']} | {', '.join(s['checks']) or '-'} | {s['rejected']} |")
    cap = rep["capture"]
    L += ["", "## Capture gaps", "",
          f"{cap['gaps']} gaps, {cap['gap_s']:.1f} s in all, the longest {cap['longest_s']:.2f} s; the bus's rate {cap['bus_rate_per_s']} frames/s "
          f"(every ID at its cycle), the log's {cap['log_rate_per_s']} /s. Mode `{cap['mode']}`"
          + (f": {cap['bridged_cycles']} cycles bridged." if cap["mode"] == "bridge" else ": the node saw them as live."),
          f"Silent gaps (a message missing while the bus kept its rate; never bridged): {len(cap['silent_gaps'])}."]
    L += ["", "## State timeline", "", "| from s | to s | state | code |", "|---|---|---|---|"]
    for s in rep["timeline"][:200]:
        L.append(f"| {s['from_s']:.3f} | {s['to_s']:.3f} | {s['state']} | {s['code']} |")
    L += ["", "## Activations", ""]
    L += [f"- {a['start_s']:.3f}-{a['end_s']:.3f} s ({a['duration_s']:.3f} s), {', '.join(a['wheels'])}: {a['why']}; release duty max "
          f"{a['max_release_duty_pct']} %, mean {a['mean_release_duty_pct']} %{' (in a capture gap)' if a['in_capture_gap'] else ''}"
          for a in rep["activations"]] or ["None."]
    for key, title in (("faults", "Faults"), ("degraded", "DEGRADED episodes")):
        L += ["", f"## {title}", ""]
        L += [f"- {f['t_s']:.3f} s {f['code']} {', '.join(f['wheels'])}{' (in a capture gap)' if f['in_capture_gap'] else ''}; frames before: "
              + "; ".join(f"{x.get('t_s', '')} {x.get('message', '')} {x.get('values', x.get('rejected', x.get('note', '')))}" for x in f["frames_before"][-4:])
              for f in rep[key]] or ["None."]
    e = rep["estimate"]
    L += ["", "## Estimate against the reference", ""]
    if e.get("reference"):
        for k in ("outside_gaps", "all"):
            x = e.get(k) or {}
            if x.get("compared"):
                L.append(f"- {k.replace('_', ' ')}: {x['compared']} samples above {e['above_kmh']:g} km/h; RMS {x['rms_error_kmh']} km/h "
                         f"({x['rms_error_pct']} %), max {x['max_error_kmh']} km/h ({x['max_error_pct']} %), mean {x['mean_error_kmh']} km/h")
    else:
        L.append("No reference mapped (map key `reference`).")
    L += ["", "![replay](report.png)", ""]
    path.write_text("\n".join(L), encoding="utf-8")


def write_png(rep: dict[str, Any], run: ForeignRun, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    t0 = run.trace.t0 or 0.0
    s = rep["series"]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    for a, b in rep["capture"]["intervals_s"]:
        ax.axvspan(a, b, color="0.85", lw=0)
        ax2.axvspan(a, b, color="0.85", lw=0)
    if run.trace.ref_t:
        ax.plot(np.asarray(run.trace.ref_t) - t0, np.asarray(run.trace.ref_v) * 3.6, ".", ms=2, color="k", label=rep["estimate"]["reference"])
    ax.plot(s["t"], np.asarray(s["v"]) * 3.6, color="tab:blue", lw=1, label="estimate (ABS_STATUS.VehSpeedEst)")
    for act in rep["activations"]:
        ax.axvspan(act["start_s"], act["end_s"] + 0.01, color="tab:red", alpha=0.4, lw=0)
    for f in rep["faults"]:
        ax.axvline(f["t_s"], color="tab:orange" if f["in_capture_gap"] else "tab:red", lw=1)
    ax.set_ylabel("speed, km/h")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{Path(rep.get('log', '')).name}: {summary_line(rep)[:150]}", fontsize=8)
    order = ["INIT", "READY", "ACTIVE", "DEGRADED", "FAULT"]
    y = [order.index(x) if x in order else len(order) for x in s["state"]]
    ax2.step(s["t"], y, where="post", color="tab:purple", lw=1)
    ax2.set_yticks(range(len(order)), order, fontsize=7)
    ax2.set_xlabel("time since the log's first frame, s (grey: capture gaps)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def fail_reasons(rep: dict[str, Any], fail_on: list[str]) -> list[str]:
    out = []
    if "activation" in fail_on and rep["activations"]:
        out.append(f"{len(rep['activations'])} activation(s), the first at {rep['activations'][0]['start_s']:.3f} s")
    if "fault" in fail_on:
        fo = [f for f in rep["faults"] if not f["in_capture_gap"]]
        if fo:
            out.append(f"{len(fo)} fault(s) outside the capture gaps, the first {fo[0]['code']} at {fo[0]['t_s']:.3f} s")
    return out


__all__ = ["ForeignRun", "account", "build_report", "fail_reasons", "node_config", "run_foreign", "summary_line", "write_markdown", "write_png"]
