"""Metrics and plots of a braking run, computed from its CAN log alone.

Definitions (see the README's "Metrics"):
- braking starts at the first PLANT_TRUTH frame in phase BRAKING (pedal
  applied, speed v0) and ends at standstill;
- efficiency: the oracle's distance over the achieved distance between 0.8 v0
  and 0.1 v0 (the adhesion-utilisation window of UN ECE R13); efficiency_full:
  the same from the pedal application to standstill;
- slip RMS error: true slip minus target, while the wheel is under control,
  from 0.3 s after its first activation;
- smoothness: total variation per second of the signed valve duty (apply
  minus release; passive counts as full apply) and of the caliper pressure,
  over the braking;
- a wheel lock: the wheel below 5 % of the vehicle speed for over 20 ms, with
  the vehicle above ``lock_min_speed`` (the ABS hands over to base braking
  below its minimum speed, where every wheel locks by design); under control
  (``lock_events_active``) if it began while ABS controlled the wheel, unless
  the supervisor held the valves passive (DEGRADED, FAULT) within the 50 ms
  before it began: that one is the fail-safe reaction's
  (``lock_events_failsafe``); ``lock_speed_max_mps``: the highest vehicle speed
  at which one of the locks under control began;
- speed estimate error: ABS_STATUS.VehSpeedEst against the true speed, above
  2 m/s during braking;
- sensor-to-command latency: each VALVE_CMD against the WHEEL_SPEEDS frame
  its TriggerCounter names (real-time logs only; lock-step logs carry
  simulation timestamps).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from abs_common.dbc import Contract, load_contract
from abs_node.supervisor import PASSIVE_STATES
from plant_node.oracle import WINDOW, crossing

from abs_common.logs import LogData

WHEELS = ("front", "rear")  # the test cell's channels (a car's four come from its DBC)
SUFFIX = ("_F", "_R")
LOCK_MIN_SPEED = 2.0
LOCK_RUNUP_S = 0.05  # a wheel at its peak slip locks within this long under the pedal's pressure
EST_MIN_SPEED = 2.0


PEDAL_GAP_BAR = 2.0  # a caliper within this of the master cylinder has all the pedal gives


def _hold(t_src: np.ndarray, v_src: np.ndarray, t: np.ndarray, default: float = 0.0) -> np.ndarray:
    """Sample-and-hold of (t_src, v_src) at times t."""
    if len(t_src) == 0:
        return np.full(len(t), default)
    idx = np.searchsorted(t_src, t, side="right") - 1
    out = v_src[np.clip(idx, 0, None)].astype(float)
    out[idx < 0] = default
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges where mask is True."""
    out = []
    i, n = 0, len(mask)
    while i < n:
        if mask[i]:
            j = i
            while j < n and mask[j]:
                j += 1
            out.append((i, j))
            i = j
        else:
            i += 1
    return out


def distance(tr: Any) -> np.ndarray:
    """Drum distance at each PLANT_TRUTH sample: the trapezoidal integral of VehSpeedTrue
    (exact for the piecewise-linear speed of a braking drum)."""
    v = tr.get("VehSpeedTrue")
    dx = 0.5 * (v[1:] + v[:-1]) * np.diff(tr.t)
    return np.concatenate([[0.0], np.cumsum(dx)])


def _num(x: Any) -> Any:
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else round(float(x), 6)
    if isinstance(x, np.integer):
        return int(x)
    return x


def compute(data: LogData, contract: Contract | None = None) -> dict[str, Any]:
    """The run's metrics as a JSON-ready dict (None where the log cannot tell)."""
    contract = contract or data.contract or load_contract()
    if data.contract is None:
        data.contract = contract
    out: dict[str, Any] = {"log": data.path, "log_stats": dict(vars(data.stats))}
    lockstep = data.has("SIM_TIME")
    out["timing"] = "lock-step (simulation timestamps)" if lockstep else "real time (receive timestamps)"
    tr = data["PLANT_TRUTH"]
    t = tr.t
    v = tr.get("VehSpeedTrue")
    x = distance(tr)
    phase = tr.get("Phase")
    braking_idx = np.nonzero(phase == contract.choices("PLANT_TRUTH", "Phase")["BRAKING"])[0]
    run: dict[str, Any] = {"t_start_s": _num(t[0]), "duration_s": _num(t[-1] - t[0])}
    out["run"] = run
    if len(braking_idx) == 0:  # no stop (e.g. antispin): control metrics over the whole run
        run["braking"] = False
        run["final_speed_mps"] = _num(v[-1])
        out["wheels"] = _wheel_metrics(data, t, v, 0, len(t) - 1)
        out["timing_stats"] = _latency(data, lockstep)
        return out
    k0 = int(braking_idx[0])
    t_p, v0, x0 = t[k0], v[k0], x[k0]
    info = data.series.get("PLANT_INFO")
    if info is not None and len(info) and np.any(info.get("BrakeStartSpeed") > 0):
        v0 = float(info.get("BrakeStartSpeed")[info.get("BrakeStartSpeed") > 0][-1])
    stop_idx = np.nonzero((np.arange(len(t)) > k0) & (v <= 0.0))[0]
    stopped = len(stop_idx) > 0
    k1 = int(stop_idx[0]) if stopped else len(t) - 1
    run.update(
        braking=True,
        pedal_time_s=_num(t_p - t[0]),
        initial_speed_mps=_num(v0),
        stopped=stopped,
        stopping_time_s=_num(t[k1] - t_p) if stopped else None,
        stopping_distance_m=_num(x[k1] - x0) if stopped else None,
        final_speed_mps=_num(v[k1]),
    )
    ideal_stop = ideal_win = None
    if info is not None and len(info):
        iv = info.get("IdealValid") > 0
        wv = info.get("WindowValid") > 0
        if np.any(iv):
            ideal_stop = float(info.get("IdealStopDist")[iv][-1])
        if np.any(wv):
            ideal_win = float(info.get("IdealWindowDist")[wv][-1])
    xa = crossing(v[k0:], x[k0:], WINDOW[0] * v0)
    xb = crossing(v[k0:], x[k0:], WINDOW[1] * v0)
    win = (xb - xa) if (xa is not None and xb is not None) else None
    run.update(
        ideal_stopping_distance_m=_num(ideal_stop),
        efficiency_full=_num(ideal_stop / (x[k1] - x0)) if (ideal_stop and stopped and x[k1] > x0) else None,
        window_distance_m=_num(win),
        ideal_window_distance_m=_num(ideal_win),
        efficiency=_num(ideal_win / win) if (ideal_win and win) else None,
    )
    out["wheels"] = _wheel_metrics(data, t, v, k0, k1)
    status = data.series.get("ABS_STATUS")
    # ---- speed estimate
    if status is not None and len(status):
        vt = np.interp(status.t, t, v)
        m = (status.t >= t_p) & (status.t <= t[k1]) & (vt >= EST_MIN_SPEED)
        # in FAULT the estimate steers nothing (valves passive): it is not scored there
        states = contract.choices("ABS_STATUS", "State")
        state = status.get("State")
        in_fault = state == states["FAULT"]
        if np.any(m & ~in_fault):
            e = status.get("VehSpeedEst")[m & ~in_fault] - vt[m & ~in_fault]
            out["speed_estimate"] = {
                "rms_error_mps": _num(np.sqrt(np.mean(e**2))),
                "max_abs_error_mps": _num(np.max(np.abs(e))),
                "max_relative_error": _num(np.max(np.abs(e) / vt[m & ~in_fault])),
                "fault_samples_excluded": int(np.count_nonzero(m & in_fault)),
            }
            # at the ABS exit: the last status of the stop with a wheel under control
            act = np.zeros(len(status.t), dtype=bool)
            for c in contract.channels:
                act |= status.get(c.sig("Active")) > 0.5
            act &= (status.t >= t_p) & (status.t <= t[k1])
            if np.any(act):
                k = int(np.nonzero(act)[0][-1])
                ee = float(status.get("VehSpeedEst")[k] - vt[k])
                out["speed_estimate"].update(exit_speed_mps=_num(vt[k]), exit_error_mps=_num(ee),
                                             exit_relative_error=_num(ee / vt[k]) if vt[k] > 0 else None)
        ran = status.t <= t[-1]  # while the plant ran
        codes = np.where(ran, status.get("FaultCode"), 0)
        nz = np.nonzero((codes > 0) & (state == states["FAULT"]))[0]
        if len(nz):
            out["fault"] = {
                "code": contract.choice_name("ABS_STATUS", "FaultCode", int(codes[nz[0]])),
                "time_s": _num(status.t[nz[0]] - t[0]),
            }
        if "DEGRADED" in states:
            deg = ran & (state == states["DEGRADED"])
            if np.any(deg):
                starts = [r[0] for r in _runs(deg)]
                out["degraded"] = {
                    "episodes": len(starts),
                    "cycles": int(np.count_nonzero(deg)),
                    "codes": sorted({contract.choice_name("ABS_STATUS", "FaultCode", int(codes[k])) for k in starts}),
                }
    # ---- latency and deadlines
    out["timing_stats"] = _latency(data, lockstep)
    out["run"]["lost_commands"] = int(tr.get("LostCommands")[-1])
    if "YawRateTrue" in tr.sig:  # the car: what the brakes did to its heading
        yaw = tr.get("YawRateTrue")
        mb = (t >= t_p) & (t <= t[k1])
        heading = np.concatenate([[0.0], np.cumsum(0.5 * (yaw[1:] + yaw[:-1]) * np.diff(t))])
        out["vehicle"] = {
            "peak_yaw_rate_deg_s": _num(float(yaw[mb][np.argmax(np.abs(yaw[mb]))]) if np.any(mb) else None),
            "heading_change_deg": _num(heading[k1] - heading[k0]),
        }
    return out


def _failsafe_states(contract: Any) -> list[int]:
    """ABS_STATUS.State values in which the supervisor holds the valves passive after
    control had begun (its passive states but INIT: DEGRADED, FAULT)."""
    ch = contract.choices("ABS_STATUS", "State")
    return [ch[n] for n in PASSIVE_STATES if n != "INIT" and n in ch]


def _duty(cmd: Any, sfx: str) -> np.ndarray:
    """The signed valve duty of a VALVE_CMD series (+ apply, - release), 0..1: the car's
    Duty_* or the test cell's ApplyDuty_* - ReleaseDuty_*."""
    if "Duty" + sfx in cmd.sig:
        return cmd.get("Duty" + sfx) / 100.0
    return (cmd.get("ApplyDuty" + sfx) - cmd.get("ReleaseDuty" + sfx)) / 100.0


def _wheel_metrics(data: LogData, t: np.ndarray, v: np.ndarray, k0: int, k1: int) -> dict[str, Any]:
    """Per-wheel metrics over the truth samples k0..k1 (the braking, or the whole run)."""
    contract = data.contract or load_contract()
    t_p = t[k0]
    status = data.series.get("ABS_STATUS")
    diag = data.series.get("ABS_DIAG")
    cmd = data.series.get("VALVE_CMD")
    brake = data.series.get("BRAKE_STATUS")
    dur = max(t[k1] - t_p, 1e-9)
    wheels: dict[str, Any] = {}
    for ch in contract.channels:
        wname, sfx = ch.name, ch.suffix
        tr = data.series_of("SlipTrue" + sfx) or data["PLANT_TRUTH"]
        tt = tr.t
        vv = np.interp(tt, t, v)
        in_brake = (tt >= t_p) & (tt <= t[k1])
        w: dict[str, Any] = {}
        slip = tr.get("SlipTrue" + sfx)
        # locks
        locked = (slip < -0.95) & (vv > LOCK_MIN_SPEED) & in_brake
        events = [r for r in _runs(locked) if tt[r[1] - 1] - tt[r[0]] >= 0.02]
        w["lock_events"] = len(events)
        if status is not None and len(status):  # locks that began while ABS controlled this wheel
            on = _hold(status.t, status.get("Active" + sfx), tt) > 0.5
            began = [r for r in events if on[r[0]] or (r[0] > 0 and on[r[0] - 1])]
            # a lock whose run-up saw the supervisor's passive valves (DEGRADED, FAULT: the
            # pedal's whole pressure) is the fail-safe reaction's, not the law's, even where
            # control has resumed by the time the wheel is down
            passive = _hold(status.t, np.isin(status.get("State"), _failsafe_states(contract)).astype(float), tt) > 0.5
            failsafe = [r for r in began if np.any(passive[(tt >= tt[r[0]] - LOCK_RUNUP_S) & (tt <= tt[r[0]])])]
            w["lock_events_active"] = len(began) - len(failsafe)
            w["lock_events_failsafe"] = len(failsafe)
            # the highest vehicle speed at which one of the law's locks began, m/s (where a
            # lock sits against what the actuator allows: campaign_criteria's bounds)
            law = [r for r in began if r not in failsafe]
            w["lock_speed_max_mps"] = _num(max(vv[r[0]] for r in law)) if law else None
        first_lock = [r for r in _runs((slip < -0.95) & in_brake) if tt[r[1] - 1] - tt[r[0]] >= 0.02]
        w["time_to_first_lock_s"] = _num(tt[first_lock[0][0]] - t_p) if first_lock else None
        # control quality
        if status is not None and len(status):
            act = _hold(status.t, status.get("Active" + sfx), tt) > 0.5
            if np.any(act & in_brake):
                t_on = tt[np.nonzero(act & in_brake)[0][0]]
                w["control_start_s"] = _num(t_on - t_p)
                target = _hold(diag.t, diag.get("TargetSlip" + sfx), tt, np.nan) if diag is not None and len(diag) else np.full(len(tt), np.nan)
                m = act & in_brake & (tt >= t_on + 0.3) & np.isfinite(target)
                if np.any(m):
                    err = slip[m] - target[m]
                    w["slip_rms_error"] = _num(np.sqrt(np.mean(err**2)))
                    w["slip_mean"] = _num(np.mean(slip[m]))
                    w["target_slip"] = _num(np.median(target[m]))
                else:
                    w["slip_rms_error"] = None
            else:
                w["control_start_s"] = None
                w["slip_rms_error"] = None
        if cmd is not None and len(cmd):
            mc = (cmd.t >= t_p) & (cmd.t <= t[k1])
            mode = cmd.get("Mode" + sfx)
            du = _duty(cmd, sfx)
            u = np.where(mode > 0.5, du, 1.0)
            w["duty_tv_per_s"] = _num(np.sum(np.abs(np.diff(u[mc]))) / dur) if np.sum(mc) > 1 else None
            # the law as a relay: the share of active commands at full apply or full release,
            # from 0.3 s after control started (a speed probe's full release is the estimator's)
            on = mc & (mode > 0.5)
            if status is not None and len(status):  # not a speed probe's release and reapply
                on &= _hold(status.t, status.get("Active" + sfx), cmd.t) > 0.5
            if w.get("control_start_s") is not None:
                on &= cmd.t >= t_p + w["control_start_s"] + 0.3
            signed = "Duty" + sfx in cmd.sig
            full_apply = du >= 0.999 if signed else cmd.get("ApplyDuty" + sfx) >= 99.9
            if brake is not None and len(brake):  # at the pedal's own pressure the open inlet is base braking, not a relay
                gap = _hold(brake.t, brake.get("MasterCylPressure") - brake.get("CaliperPressure" + sfx), cmd.t, 1e9)
                full_apply &= gap > PEDAL_GAP_BAR
            sat = full_apply | ((du <= -0.999) if signed else (cmd.get("ReleaseDuty" + sfx) >= 99.9))
            w["duty_saturated_share"] = _num(np.count_nonzero(on & sat) / np.count_nonzero(on)) if np.any(on) else None
        if brake is not None and len(brake):
            mb = (brake.t >= t_p) & (brake.t <= t[k1])
            p = brake.get("CaliperPressure" + sfx)
            w["pressure_tv_bar_per_s"] = _num(np.sum(np.abs(np.diff(p[mb]))) / dur) if np.sum(mb) > 1 else None
        wheels[wname] = w
    return wheels


def _latency(data: LogData, lockstep: bool) -> dict[str, Any]:
    res: dict[str, Any] = {}
    ab = data.series.get("ABS_TIMING")
    if ab is not None and len(ab):
        res["late_cycles"] = int(ab.get("LateCycles")[-1])
        res["worst_lateness_us"] = _num(ab.get("WorstLateness")[-1])
        res["max_cycle_time_us"] = _num(ab.get("MaxCycleTime")[-1])
    if lockstep or not (data.has("WHEEL_SPEEDS") and data.has("VALVE_CMD")):
        return res
    ws, cmd = data["WHEEL_SPEEDS"], data["VALVE_CMD"]
    lat = []
    j = 0
    last_by_ctr: dict[int, float] = {}
    for tc, ctr in zip(cmd.t, cmd.get("TriggerCounter").astype(int)):
        while j < len(ws) and ws.t[j] <= tc:
            last_by_ctr[int(ws.get("AliveCounter")[j])] = ws.t[j]
            j += 1
        ts = last_by_ctr.get(int(ctr))
        if ts is not None and tc - ts < 0.05:
            lat.append((tc - ts) * 1e3)
    if lat:
        a = np.asarray(lat)
        res.update(
            latency_ms_p50=_num(np.percentile(a, 50)),
            latency_ms_p99=_num(np.percentile(a, 99)),
            latency_ms_max=_num(a.max()),
            latency_samples=len(a),
        )
    return res


def write_json(metrics: dict[str, Any], path: str | Path) -> None:
    Path(path).write_text(json.dumps(metrics, indent=2, sort_keys=False) + "\n", encoding="utf-8")


def controller_of(run_dir: Path) -> dict[str, Any] | None:
    """The law and its resolved gain, from the controller's summary of a run (if there)."""
    try:
        s = json.loads((run_dir / "abs_node.summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return {"law": s.get("law"), "kv_dt": s.get("kv_dt")}


def write_invalid(path: str | Path, scenario: str, failure: str, problems: list[str]) -> None:
    """The report of a run that must not be read for figures: why, and no metrics."""
    write_json({"scenario": scenario, "valid": False, "failure": failure, "problems": problems}, path)


def have_matplotlib(path: str | Path) -> bool:
    """True where matplotlib (the ``plots`` extra) is installed; else one note on stderr
    that ``path`` is not written."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        import sys

        print(f"note: {Path(path).name} not written: matplotlib is not installed (pip install 'abs-testcell[plots]')", file=sys.stderr)
        return False
    return True


def plot_or_note(data: LogData, path: str | Path, title: str = "") -> bool:
    """``plot``, or one note on stderr where matplotlib is not installed."""
    if not have_matplotlib(path):
        return False
    plot(data, path, title)
    return True


def table(metrics: dict[str, Any]) -> str:
    """A short plain-text summary."""
    r = metrics.get("run", {})
    lines = []

    def f(v: Any, fmt: str = "{:.3f}") -> str:
        return "-" if v is None else fmt.format(v)

    ctl = metrics.get("controller")
    if ctl:
        lines.append(f"controller          {ctl.get('law')} law" + (f", kv*dt {ctl['kv_dt']:.4g}" if ctl.get("kv_dt") is not None else ""))
    lines.append(f"stopping distance   {f(r.get('stopping_distance_m'), '{:.2f} m')}   time {f(r.get('stopping_time_s'), '{:.2f} s')}   from {f(r.get('initial_speed_mps'), '{:.2f} m/s')}")
    lines.append(f"ideal (oracle)      {f(r.get('ideal_stopping_distance_m'), '{:.2f} m')}   efficiency full stop {f(r.get('efficiency_full'))}")
    lines.append(f"0.8-0.1 v0 window   {f(r.get('window_distance_m'), '{:.2f} m')}   ideal {f(r.get('ideal_window_distance_m'), '{:.2f} m')}   efficiency {f(r.get('efficiency'))}")
    nw = max([8] + [len(n) + 1 for n in metrics.get("wheels", {})])
    lines.append(f"{'wheel':<{nw}}{'slip rms err':>13}{'locks':>7}{'duty TV/s':>11}{'p TV bar/s':>12}")
    for name, w in metrics.get("wheels", {}).items():
        lines.append(
            f"{name:<{nw}}{f(w.get('slip_rms_error'), '{:.4f}'):>13}{w.get('lock_events', '-'):>7}"
            f"{f(w.get('duty_tv_per_s'), '{:.1f}'):>11}{f(w.get('pressure_tv_bar_per_s'), '{:.0f}'):>12}"
        )
    se = metrics.get("speed_estimate")
    if se:
        lines.append(
            f"speed estimate      max error {se['max_relative_error'] * 100:.2f} % ({se['max_abs_error_mps']:.3f} m/s), rms {se['rms_error_mps']:.3f} m/s"
            + (" (outside FAULT)" if se.get("fault_samples_excluded") else "")
            + (f"; at the ABS exit {se['exit_error_mps']:+.3f} m/s at {se['exit_speed_mps']:.2f} m/s" if se.get("exit_error_mps") is not None else "")
        )
    ts = metrics.get("timing_stats", {})
    if "latency_ms_p99" in ts:
        lines.append(f"latency sensor->cmd p50 {ts['latency_ms_p50']:.3f} ms  p99 {ts['latency_ms_p99']:.3f} ms  late cycles {ts.get('late_cycles', '-')}")
    if "degraded" in metrics:
        d = metrics["degraded"]
        lines.append(f"degraded            {d['episodes']} episode(s), {d['cycles']} cycles passive ({', '.join(d['codes'])})")
    if "fault" in metrics:
        lines.append(f"fault               {metrics['fault']['code']} at {metrics['fault']['time_s']:.3f} s")
    veh = metrics.get("vehicle")
    if veh and veh.get("peak_yaw_rate_deg_s") is not None:
        lines.append(f"yaw                 peak rate {veh['peak_yaw_rate_deg_s']:+.2f} deg/s, heading change {veh['heading_change_deg']:+.2f} deg (+ left)")
    return "\n".join(lines)


def plot(data: LogData, path: str | Path, title: str = "") -> None:
    """The panels of the paper's Figs. 5-8: speeds, slip and target, pressure, valve duty
    (and for a car, whose log carries it, the yaw rate)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    contract = data.contract or load_contract()
    chans = contract.channels
    car = len(chans) > 2
    tr = data["PLANT_TRUTH"]
    phase = tr.get("Phase")
    b = np.nonzero(phase == contract.choices("PLANT_TRUTH", "Phase")["BRAKING"])[0]
    t_ref = tr.t[b[0]] if len(b) else tr.t[0]
    stop = np.nonzero((np.arange(len(tr.t)) > (b[0] if len(b) else 0)) & (tr.get("VehSpeedTrue") <= 0))[0]
    t_end = tr.t[stop[0]] + 0.3 if len(stop) else tr.t[-1]
    t_beg = t_ref - 0.3

    def rel(ts: np.ndarray) -> np.ndarray:
        return ts - t_ref

    yaw = car and "YawRateTrue" in tr.sig
    n_ax = 5 if yaw else 4
    fig, ax = plt.subplots(n_ax, 1, figsize=(9, 12 if yaw else 10), sharex=True)
    v = tr.get("VehSpeedTrue")
    ax[0].plot(rel(tr.t), v, "k", lw=1.5, label="vehicle" if car else "drum (vehicle)")
    colors = ("tab:blue", "tab:red", "tab:green", "tab:orange") if car else ("tab:blue", "tab:red")
    label = {c.index: c.name.replace("_", " ") for c in chans}
    for c in chans:
        tw = data.series_of("SlipTrue" + c.suffix) or tr
        vv = np.interp(tw.t, tr.t, v)
        ax[0].plot(rel(tw.t), vv * (1 + tw.get("SlipTrue" + c.suffix)), color=colors[c.index], lw=1, label=label[c.index] + ("" if car else " wheel"))
    if data.has("ABS_STATUS"):
        st = data["ABS_STATUS"]
        ax[0].plot(rel(st.t), st.get("VehSpeedEst"), "k--", lw=0.8, label="estimate")
    ax[0].set_ylabel("speed [m/s]")
    ax[0].legend(loc="upper right", fontsize=8)
    for c in chans:
        tw = data.series_of("SlipTrue" + c.suffix) or tr
        ax[1].plot(rel(tw.t), tw.get("SlipTrue" + c.suffix), color=colors[c.index], lw=1, label=label[c.index] if car else f"{label[c.index]} slip")
        if data.has("ABS_DIAG"):
            d = data["ABS_DIAG"]
            ax[1].step(rel(d.t), d.get("TargetSlip" + c.suffix), where="post", color=colors[c.index], ls="--", lw=0.8,
                       label=None if car else f"{label[c.index]} target")
    ax[1].set_ylabel("slip (braking < 0)" + ("\n(dashed: target)" if car else ""))
    ax[1].set_ylim(-1.05, 0.3)
    ax[1].legend(loc="lower right", fontsize=8)
    if data.has("BRAKE_STATUS"):
        bs = data["BRAKE_STATUS"]
        ax[2].plot(rel(bs.t), bs.get("MasterCylPressure"), "k", lw=0.8, label="master")
        for c in chans:
            ax[2].plot(rel(bs.t), bs.get("CaliperPressure" + c.suffix), color=colors[c.index], lw=1, label=f"{label[c.index]} caliper")
    ax[2].set_ylabel("pressure [bar]")
    ax[2].legend(loc="upper right", fontsize=8)
    if data.has("VALVE_CMD"):
        cm = data["VALVE_CMD"]
        for c in chans:
            u = np.where(cm.get("Mode" + c.suffix) > 0.5, _duty(cm, c.suffix), np.nan)
            ax[3].step(rel(cm.t), u, where="post", color=colors[c.index], lw=0.8, label=f"{label[c.index]} (passive: gap)")
    ax[3].set_ylabel("valve duty\n(+apply / -release)")
    ax[3].set_ylim(-1.1, 1.1)
    ax[3].legend(loc="upper right", fontsize=8)
    if yaw:
        ax[4].plot(rel(tr.t), tr.get("YawRateTrue"), "k", lw=1)
        ax[4].set_ylabel("yaw rate [deg/s]\n(+ left)")
    ax[-1].set_xlabel("time from pedal application [s]")
    ax[-1].set_xlim(t_beg - t_ref, t_end - t_ref)
    for a in ax:
        a.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
