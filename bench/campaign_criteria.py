"""The controller's goals, checked cell by cell on a finished family campaign.

    .venv/bin/python bench/campaign_criteria.py OUT [--spec family] [--law robust] [--all]

For each member and scenario (means over the seeds) of the law under test:

- where the member's actuator can bring the wheels to the tyre's peak torque within
  0.5 s (the peak mu times the wheel's load and radius, over the identified mean torque
  rate) and the pedal can supply that torque (with 5 % to spare): window efficiency >= 0.97
  and at least the best baseline's in that cell;
- everywhere: the duty saturated in at most 10 % of the cycles after the first 0.3 s of
  control (the worst wheel of the worst seed), no wheel lock above 2 m/s that began under
  control (not one after the supervisor's passive valves: report.py), no fault latched.

A lock under control on a mu drop carries the wheel's speed loss while the plant's valve
takes the excess torque away (``drop_loss``): at 1 or more a wheel at the old peak is
down before the release can act.

Each failing goal is also put to the actuator or to the law (the goals as written are
counted unchanged; this says which of the misses any law would have, by these estimates):

- saturated beyond 10 %: the actuator's where it needs more than 0.5 s to bring the
  wheel to the peak (its duty at the limit is its rate), else the law's;
- a lock under control: the actuator's where every such lock began at or below the
  speed under which a wheel at the peak is down before the plant's fastest release acts
  (``down_speed``: past a mu drop, or past a sharp peak, taken as a drop from the peak's
  mu to the curve's at PAST_PEAK_SLIP), or where a run's locks are the entry's that the
  plant braked by an oracle releasing at the peak has too (``entry_lock``: no more of
  them, begun before the oracle's wheels had their grip back), else the law's;
- efficiency below 0.97: the actuator's on a mu rise inside the window where the
  plant's full apply from the old peak's torque to the new bounds every law below 0.97
  (``rise_bound``: the oracle is at the new peak at once, the valve takes its time),
  else the law's; below a baseline: the law's.

OUT holds the campaign's ``results.jsonl``, or its ``results.csv`` (the shipped
``docs/campaign`` is one): every row carries the constants its run used.
Prints the failing cells (all cells with --all) and a JSON summary on its last line.
Exits 1 if the campaign is incomplete (a run missing or errored) or a member's runs used
different constants: the figures would be of another campaign.
"""

from __future__ import annotations

import argparse
import collections
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from abs_common import config as cfgmod
from abs_testcell.campaign import load_spec
from plant_node.config import (
    PedalConfig,
    PlantConfig,
    SurfaceSpec,
    default_plant_path,
    plant_preset,
    resolve_surface,
)

BASELINES = ("bang_bang", "rule_based", "smc")


def surface(x: Any):
    return resolve_surface(SurfaceSpec(x["model"], tuple(x["params"])) if isinstance(x, dict) else x)


def peak_mu(sc: dict[str, Any]) -> float:
    refs = [sc["surfaces"][k] for k in ("front", "rear")]
    refs += [ch[k] for ch in sc.get("surface_changes", []) for k in ("front", "rear") if k in ch]
    return max(surface(r).peak[1] for r in refs)


def plant(member: str) -> PlantConfig:
    """The member's plant: the plant config with its family preset (as a run of it gets)."""
    base = cfgmod.read_yaml(default_plant_path())
    return cfgmod.build(PlantConfig, cfgmod.deep_merge(base, plant_preset(member)), member)


DETECT_S = 0.005  # one control period: the law sees the slip run away a period after the drop
PAST_PEAK_SLIP = 0.3  # a wheel past a sharp peak is there within a few periods; its mu, the curve's there


def lag_s(p: PlantConfig) -> float:
    h = p.hydraulics
    return (h.lag_ms if h.lag_ms is not None else 1000.0 / (2.0 * np.pi * h.valve_bandwidth_hz)) / 1000.0


def loss_rad_s(p: PlantConfig, w: Any, t_a: float, t_b: float) -> float:
    """A wheel's speed loss, rad/s, while the plant's valve (its own release law: the
    fastest any law can ask for) takes the torque from t_a down to what the road now takes,
    t_b (N m), after the solenoid's lag and a control period: the excess decelerates it by
    about dT (lag + period) / J + dT t_release / (2 J)."""
    h = p.hydraulics
    if h.model == "rate":
        t_rel = max(t_a - t_b, 0.0) / (h.release_rate_nm_per_ms * 1000.0)
    else:  # orifice flow out of the caliper: dP/dt = -c sqrt(P)
        g = w.brake_gain_nm_per_bar
        t_rel = 2.0 * (np.sqrt(t_a / g) - np.sqrt(min(t_b, t_a) / g)) / h.release_coeff
    dT = max(t_a - t_b, 0.0)
    return dT * (lag_s(p) + DETECT_S) / w.inertia_kgm2 + dT * t_rel / (2.0 * w.inertia_kgm2)


def down_speed(p: PlantConfig, sc: dict[str, Any]) -> float:
    """The vehicle speed, m/s, at or below which a wheel braked at the peak is down (its
    speed loss is its whole speed) before the plant's fastest release acts: past a sharp
    peak (the crossing taken as a drop from the peak's mu to the curve's at PAST_PEAK_SLIP)
    or at a mu drop (the old peak's torque, or what the rate valve's full apply reached by
    then, over the new surface's); the worst wheel, the worst surface."""
    refs = [sc["surfaces"]] + [{k: ch.get(k, sc["surfaces"][k]) for k in ("front", "rear")} for ch in sc.get("surface_changes", [])]
    worst = 0.0
    for ref in refs:
        for k, w in zip(("front", "rear"), (p.front, p.rear)):
            f = surface(ref[k])
            s_pk, mu_pk = f.peak
            if s_pk < PAST_PEAK_SLIP:
                n = w.normal_load_n * w.radius_m
                worst = max(worst, loss_rad_s(p, w, mu_pk * n, f.mu(PAST_PEAK_SLIP) * n) * w.radius_m)
    loss = drop_loss(p, sc, speed=True)
    return max(worst, loss or 0.0)


ENTRY_S = 1.0  # s after the pedal: the entry, the first crossing of the peak, is over well within it
LOCK_SLIP, LOCK_S = 0.95, 0.02  # a lock, as report.py counts one: the wheel below 5 % of the car's speed for 20 ms


def entry_lock(p: PlantConfig, sc: dict[str, Any], share: float = 1.0) -> tuple[int, float] | None:
    """The stop's entry on the plant itself (its own model, step by step), braked by an
    oracle: the pedal's pressure passes until a wheel's true slip reaches its surface's peak
    slip (read each control period, without the sensor's noise or lag), then its valve
    releases at full duty (the fastest any law can ask for; the solenoid's lag is the
    plant's) until the slip is back below the peak. Under a pedal whose pressure outruns
    the wheel's (a sharp peak, a heavy pedal) the wheel is down before the release acts,
    a lock no reacting law avoids: (how many wheels locked, the car's speed, m/s, when the
    last of them had its grip back). None where no wheel locks. ``share``: release at
    this share of the peak slip instead (below 1: a law that knew the peak beforehand)."""
    from plant_node.cell import TestCell, ValveCommand
    from plant_node.config import Scenario

    scen = cfgmod.build(Scenario, {**sc, "seed": 1}, "entry_lock")
    cell = TestCell(p, scen)
    peaks = [surface(sc["surfaces"][k]).peak[0] for k in ("front", "rear")]
    t_end = scen.pedal.apply_at_s + ENTRY_S
    on, done, down, locked, v_back = [False, False], [False, False], [0, 0], [False, False], 0.0
    while cell.cycle_time < t_end and not all(done) and cell.truth()["VehSpeedTrue"] > 0.0:
        slip = [-cell.true_slip(i) for i in (0, 1)]
        for i in (0, 1):
            if done[i]:
                continue
            on[i] = on[i] or slip[i] >= share * peaks[i]
            down[i] = down[i] + 1 if slip[i] > LOCK_SLIP else 0
            locked[i] = locked[i] or down[i] * cell.period >= LOCK_S - 1e-9
            if on[i] and slip[i] < share * peaks[i]:  # the grip back: the entry is over for this wheel
                done[i] = True
                if locked[i]:
                    v_back = max(v_back, cell.truth()["VehSpeedTrue"])
        release = tuple(1.0 if on[i] and not done[i] else 0.0 for i in (0, 1))
        cell.set_command(ValveCommand(passive=tuple(not on[i] for i in (0, 1)), apply=(0.0, 0.0), release=release))
        cell.step()
    n = sum(locked)
    return (n, v_back) if n else None


def first_change(p: PlantConfig, sc: dict[str, Any]) -> tuple[list[float], list[float], float, float] | None:
    """The scenario's first mid-stop surface change: (the peak mu of each wheel before it,
    after it, the time from the pedal to it, s, the car's speed then at the old peaks'
    deceleration, m/s); None where the surface does not change."""
    changes = sc.get("surface_changes", [])
    if not changes:
        return None
    first = [surface(sc["surfaces"][k]).peak[1] for k in ("front", "rear")]
    after = [surface(changes[0].get(k, sc["surfaces"][k])).peak[1] for k in ("front", "rear")]
    t_on = changes[0]["at_s"] - (sc.get("pedal") or {}).get("apply_at_s", PedalConfig().apply_at_s)
    v = sc["initial_speed_mps"] - sum(mu * w.normal_load_n for mu, w in zip(first, (p.front, p.rear))) / p.mass_kg * max(t_on, 0.0)
    return first, after, t_on, v


def drop_loss(p: PlantConfig, sc: dict[str, Any], speed: bool = False) -> float | None:
    """On a scenario whose mu drops mid-stop: the worst wheel's speed loss, as a share of
    its speed at the drop, while the plant's valve (its own release law, the fastest any
    law can ask for) takes the excess torque away, after the solenoid's lag and a control
    period: the excess dT of the torque reached (the old peak's; for the rate model, at
    most what its full apply reached by then) over the new surface's peak decelerates the
    wheel by about
    dT (lag + period) / J + dT t_release / (2 J). At 1 or more a wheel held at the old
    peak is down before the release can act (one held below it at the drop, as a relay
    law's often is, may be saved). None where no mu drops. ``speed``: the loss as a
    vehicle speed, m/s, instead of a share (down_speed's)."""
    change = first_change(p, sc)
    if change is None:
        return None
    first, after, t_on, v = change
    if all(b >= a for a, b in zip(first, after)):
        return None
    wheels = (p.front, p.rear)
    h = p.hydraulics
    if v <= 0.0:  # the drop comes after the stop would have ended
        return None
    worst = 0.0
    for a, b, w in zip(first, after, wheels):
        t_a, t_b = a * w.normal_load_n * w.radius_m, b * w.normal_load_n * w.radius_m
        if h.model == "rate":
            t_a = min(t_a, h.apply_rate_nm_per_ms * 1000.0 * t_on)
        loss = loss_rad_s(p, w, t_a, t_b)
        worst = max(worst, loss * w.radius_m if speed else loss / (v / w.radius_m))
    return worst


RISE_STEP_S = 1e-4  # s: the integration step of the full-apply ramp


def apply_shortfall_nms(p: PlantConfig, w: Any, t_a: float, t_b: float) -> float:
    """The plant's full apply (its own apply law, the fastest any law can ask for) from the
    torque t_a to t_b (N m), after a control period and the solenoid's lag: the integral of
    the torque still missing over it, N m s."""
    h = p.hydraulics
    g = w.brake_gain_nm_per_bar
    tau, t, tb, missing = lag_s(p), 0.0, t_a, 0.0
    while tb < t_b and t < 1.0:
        opening = 0.0 if t < DETECT_S else 1.0 - (np.exp(-(t - DETECT_S) / tau) if tau > 0.0 else 0.0)
        if h.model == "rate":
            rate = h.apply_rate_nm_per_ms * 1000.0
        else:  # orifice flow from the master cylinder: dP/dt = c sqrt(Pm - P)
            rate = g * h.apply_coeff * np.sqrt(max(h.master_max_bar - tb / g, 0.0))
        missing += (t_b - tb) * RISE_STEP_S
        tb += opening * rate * RISE_STEP_S
        t += RISE_STEP_S
    return missing


def rise_bound(p: PlantConfig, sc: dict[str, Any]) -> float | None:
    """On a scenario whose mu rises mid-stop: the window efficiency no law can beat on
    this plant, by the plant's full apply from the old peaks' torques to the new (``apply_shortfall_nms``):
    the force still missing over the ramp costs the car a speed dv, which it carries to the
    window's end, dv (v_jump - v_end) / a_new further than the oracle, which is at the new
    peak at once. None where no mu rises, or the rise comes outside the window (a ramp
    that straddles the window's start is taken as outside it)."""
    change = first_change(p, sc)
    if change is None:
        return None
    first, after, _, v = change
    if not all(b > a for a, b in zip(first, after)):
        return None
    wheels = (p.front, p.rear)
    a_old = sum(mu * w.normal_load_n for mu, w in zip(first, wheels)) / p.mass_kg
    a_new = sum(mu * w.normal_load_n for mu, w in zip(after, wheels)) / p.mass_kg
    v_hi, v_lo = 0.8 * sc["initial_speed_mps"], 0.1 * sc["initial_speed_mps"]
    if not v_lo < v <= v_hi:
        return None
    impulse = 0.0
    for a, b, w in zip(first, after, wheels):
        # the torque at a peak also decelerates the wheel with the car: J a / R more
        t_a = a * w.normal_load_n * w.radius_m + w.inertia_kgm2 * a_old / w.radius_m
        t_b = b * w.normal_load_n * w.radius_m + w.inertia_kgm2 * a_new / w.radius_m
        impulse += apply_shortfall_nms(p, w, t_a, t_b) / w.radius_m
    dv = impulse / p.mass_kg
    ideal = (v_hi**2 - v**2) / (2.0 * a_old) + (v**2 - v_lo**2) / (2.0 * a_new)
    return ideal / (ideal + dv * (v - v_lo) / a_new)


def lock_explained(r: dict[str, Any], down_v: float, entry: tuple[int, float] | None) -> bool:
    """A run's locks under control are the actuator's: every one began at or below
    ``down_v``, or they are the entry's (``entry_lock``): no more than the oracle's, begun
    before its wheels had their grip back (at or above that speed)."""
    n, v = int(r.get("lock_events_active") or 0), r.get("lock_speed_max_mps")
    if not n:
        return True
    if v is None:
        return False
    return v <= down_v or (entry is not None and n <= entry[0] and v >= entry[1])


def mean(xs: list[Any]) -> float:
    return float(np.mean([x if x is not None else 0.0 for x in xs]))


def _csv_value(x: str) -> Any:
    if x == "":
        return None
    if x in ("True", "False"):
        return x == "True"
    for kind in (int, float):
        try:
            return kind(x)
        except ValueError:
            pass
    return x


def read_rows(out: Path) -> list[dict[str, Any]]:
    """The campaign's rows: its results.jsonl, else its results.csv."""
    if (out / "results.jsonl").exists():
        return [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines() if line.strip()]
    if (out / "results.csv").exists():
        with open(out / "results.csv", newline="", encoding="utf-8") as fh:
            return [{k: _csv_value(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    raise FileNotFoundError(f"{out}: no results.jsonl or results.csv")


CONSTANTS = ("b3_hat", "ga_hat_nm_per_ms", "beta_lo", "beta_hi")


def torque_rate(rows: list[dict[str, Any]], member: str) -> float:
    """The member's identified mean torque rate, N m/ms (ga_hat times the beta range's
    middle), from the constants its runs recorded; a ValueError if they differ."""
    seen = {tuple(r.get(k) for k in CONSTANTS) for r in rows}
    if len(seen) != 1 or None in next(iter(seen)):
        raise ValueError(f"{member}: its runs used {len(seen)} sets of constants {sorted(seen, key=str)[:2]}")
    _, ga, lo, hi = next(iter(seen))
    return ga * 0.5 * (lo + hi)


def main() -> int:  # noqa: PLR0915 - one table
    ap = argparse.ArgumentParser()
    ap.add_argument("out", help="a campaign's output directory (results.jsonl or results.csv)")
    ap.add_argument("--spec", default="family")
    ap.add_argument("--law", default="robust")
    ap.add_argument("--all", action="store_true", help="print every cell, not only the failing ones")
    a = ap.parse_args()
    out = Path(a.out)
    spec, _ = load_spec(a.spec)
    try:
        rows = read_rows(out)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    cells = collections.defaultdict(list)
    for r in rows:
        cells[(r["member"], r["scenario"], r["law"])].append(r)
    missing = [(m, s, law) for m in spec.members for s in spec.scenarios for law in spec.laws
               if len([r for r in cells[(m, s, law)] if r.get("ok")]) < len(spec.seeds)]
    if missing:
        print(f"error: the campaign is incomplete: {len(missing)} cells lack runs (first: {missing[0]})", file=sys.stderr)
        return 1
    failing, n_goal = [], 0
    print(f"{'member':15s} {'scenario':14s} {'reach s':>8} {a.law:>7} {'best baseline':>22} {'sat max':>8} {'locks':>6} "
          f"{'lock v':>6} {'down v':>6} faults")
    for m in spec.members:
        try:
            rate = torque_rate([r for s in spec.scenarios for r in cells[(m, s, a.law)]], m)
        except ValueError as exc:
            print(f"error: mismatched constants: {exc}", file=sys.stderr)
            return 1
        p = plant(m)
        for s, sc in spec.scenarios.items():
            torque = [peak_mu(sc) * w.normal_load_n * w.radius_m for w in (p.front, p.rear)]
            reach = max(torque) / (rate * 1000.0)
            goal = reach <= 0.5 and all(t < 0.95 * p.hydraulics.master_max_bar * w.brake_gain_nm_per_bar for t, w in zip(torque, (p.front, p.rear)))
            n_goal += goal
            rr = cells[(m, s, a.law)]
            eff = mean([r.get("efficiency") for r in rr])
            bases = {law: mean([r.get("efficiency") for r in cells[(m, s, law)]]) for law in BASELINES if cells[(m, s, law)]}
            best = max(bases, key=bases.get) if bases else None
            sat = max((r.get("duty_saturated_max") or 0.0) for r in rr)
            locks = sum(int(r.get("lock_events_active") or 0) for r in rr)
            lock_v = max((r["lock_speed_max_mps"] for r in rr if r.get("lock_speed_max_mps") is not None), default=None)
            down_v = down_speed(p, sc)
            faults = sorted({r["fault"] for r in rr if r.get("fault")})
            why, law_s = [], []
            if goal and eff < 0.97:
                bound = rise_bound(p, sc)
                if bound is not None and bound < 0.97:
                    why.append(f"efficiency < 0.97 (mu rise: full apply's bound {bound:.3f})")
                else:
                    why.append("efficiency < 0.97")
                    law_s.append(why[-1])
            if goal and best and eff < bases[best]:
                why.append("below the best baseline")
                law_s.append(why[-1])
            if sat > 0.10:
                why.append("saturated > 10 %")
                if reach <= 0.5:
                    law_s.append(why[-1])
            loss = drop_loss(p, sc)
            if locks:
                why.append("lock under control" + (f" (mu drop: speed loss before the release acts {loss:.2f} of the wheel's speed)" if loss is not None else ""))
                # the plant's own entry, only where a lock began above down v (down v explains the rest)
                entry = entry_lock(p, sc) if lock_v is not None and lock_v > down_v else None
                if not all(lock_explained(r, down_v, entry) for r in rr):
                    law_s.append("lock under control")
                elif entry is not None:
                    why[-1] += f" (the entry: the oracle's release at the peak locks {entry[0]} wheel{'s' * (entry[0] > 1)} too)"
            if faults:
                why.append("fault")
                law_s.append(why[-1])
            if why:
                failing.append({"member": m, "scenario": s, "why": why, "the_law_s": law_s, "efficiency": round(eff, 4), "saturated": round(sat, 3), "locks": locks})
            if why or a.all:
                b = f"{bases[best]:.4f} ({best})" if best else "-"
                lv = f"{lock_v:6.2f}" if lock_v is not None else f"{'-':>6}"
                whose = "" if not why else "  [the law's: " + ("; ".join(law_s) or "none") + "]"
                print(f"{m:15s} {s:14s} {reach:7.2f}{'*' if goal else ' '} {eff:7.4f} {b:>22} {sat:8.3f} {locks:6d} {lv} {down_v:6.2f} "
                      f"{','.join(faults) or '-'}  {'; '.join(why)}{whose}")
    faults_all = collections.Counter(f"{r['member']}: {r['fault']}" for r in rows if r.get("fault"))
    summary = {
        "benchmark": "campaign_criteria", "campaign": str(out), "law": a.law, "runs": len(rows),
        "cells": len(spec.members) * len(spec.scenarios), "efficiency_goal_cells": n_goal,
        "failing_cells": len(failing),
        "failing_by_reason": dict(collections.Counter(w for f in failing for w in f["why"])),
        "failing_cells_the_law_s": sum(1 for f in failing if f["the_law_s"]),
        "the_law_s_by_reason": dict(collections.Counter(w for f in failing for w in f["the_law_s"])),
        "faults_all_laws": dict(faults_all),
    }
    print("(* = the actuator reaches the peak within 0.5 s: the efficiency goal applies; lock v: the highest speed a lock "
          "under control began at, m/s; down v: below it a wheel at the peak is down before the fastest release acts)")
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
