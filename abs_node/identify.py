"""Commissioning: the rig's constants from a recorded commissioning run.

A commissioning run (``controller.law: commission``; the test cell's scenario
``commissioning``) drives each wheel's valves through a fixed sequence (see
``control.Excitation``): with the wheel lifted, a pressure step and hold, a full-apply
and a full-release ramp; back on the drum (or the road), a slow apply through the
friction peak. From its log this module estimates, per wheel:

- ``b3`` = 1/Jw: the free wheel obeys Jw dw/dt = -(kb p + c w), so a least-squares fit
  of dw/dt on the pressure p and the speed w over the step, hold and release gives
  b3 kb and b3 c (kb, the brake gain, is the controller config's);
- the actuator's torque rate at full duty, kb dp/dt, on the ramps, over the pressure
  range from 10 % to 90 % of the ramp's top: its minimum and maximum, apply and release;
- the command-to-pressure delay: the dead time that explains the ramp's first rise
  (latency, solenoid lag and sampling together);
- the tyre's peak slip: where the wheel's tyre force, (dw/dt / b3 + kb p + c w) / r,
  is largest on the slow apply, the slip taken against the speed reference (the drum
  speed in the test cell).

``fragment`` turns the result into the controller's constants: ``b3_hat`` the wheels'
mean b3, ``ga_hat`` such that the largest beta is the paper's 1.2 (so ``beta_range``
spans the torque rates found, and the numbers of Eq. 13 hold), the target slip of each
wheel its peak slip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from abs_common.logs import LogData

from .config import AbsConfig

SUFFIX = ("_F", "_R")
WHEELS = ("front", "rear")
BETA_HI = 1.2  # the paper's upper beta, where the gain is designed


class IdentifyError(ValueError):
    """The log is no commissioning run (or a phase of it is missing)."""


@dataclass
class WheelFound:
    b3: float | None = None  # 1/(kg m^2)
    viscous_nms: float | None = None
    apply_nm_per_ms: tuple[float, float] | None = None  # (min, max) over the pressure range
    release_nm_per_ms: tuple[float, float] | None = None
    pressure_range_bar: tuple[float, float] | None = None
    delay_ms: float | None = None
    peak_slip: float | None = None  # magnitude
    notes: list[str] = field(default_factory=list)

    def rates(self) -> tuple[float, float] | None:
        r = [x for x in (self.apply_nm_per_ms, self.release_nm_per_ms) if x is not None]
        return (min(a for a, _ in r), max(b for _, b in r)) if r else None


@dataclass
class Identification:
    wheels: list[WheelFound]

    def b3_hat(self) -> float | None:
        b = [w.b3 for w in self.wheels if w.b3]
        return float(np.mean(b)) if b else None

    def ga(self) -> tuple[float, float] | None:
        r = [w.rates() for w in self.wheels if w.rates()]
        return (min(a for a, _ in r), max(b for _, b in r)) if r else None


def _segments(t: np.ndarray, u: np.ndarray) -> list[tuple[float, float, float]]:
    """(command, start, end) of each run of one valve command."""
    out = []
    k0 = 0
    for k in range(1, len(u) + 1):
        if k == len(u) or u[k] != u[k0]:
            out.append((float(u[k0]), float(t[k0]), float(t[k]) if k < len(u) else float(t[-1])))
            k0 = k
    return out


def _after(segs: list, start: float, pred) -> tuple[float, float, float] | None:  # noqa: ANN001
    for s in segs:
        if s[1] >= start - 1e-9 and pred(s[0]):
            return s
    return None


def identify(data: LogData, cfg: AbsConfig) -> Identification:
    for name in ("WHEEL_SPEEDS", "BRAKE_STATUS", "VALVE_CMD"):
        if not data.has(name):
            raise IdentifyError(f"no {name} frames in the log")
    return Identification([_wheel(data, cfg, i) for i in range(2)])


def _wheel(data: LogData, cfg: AbsConfig, i: int) -> WheelFound:
    sfx = SUFFIX[i]
    wp = (cfg.front, cfg.rear)[i]
    kb, r = wp.brake_gain_nm_per_bar, wp.radius_m
    cmd, bs, ws = data["VALVE_CMD"], data["BRAKE_STATUS"], data["WHEEL_SPEEDS"]
    active = cmd.get("Mode" + sfx) > 0.5
    u = np.where(active, (cmd.get("ApplyDuty" + sfx) - cmd.get("ReleaseDuty" + sfx)) / 100.0, np.nan)
    u = np.round(u, 3)
    segs = [s for s in _segments(cmd.t, u) if not math.isnan(s[0])]
    found = WheelFound()
    step = _after(segs, -1.0, lambda x: x == 1.0)
    if step is None:
        raise IdentifyError(f"{WHEELS[i]} wheel: no commissioning sequence in the log (controller.law: commission)")
    hold = _after(segs, step[2], lambda x: x == 0.0)
    rel2 = _after(segs, hold[2], lambda x: x == -1.0) if hold else None
    ramp_up = _after(segs, rel2[2], lambda x: x == 1.0) if rel2 else None
    ramp_down = _after(segs, ramp_up[2], lambda x: x == -1.0) if ramp_up else None
    slow = _after(segs, ramp_down[2], lambda x: 0.0 < x < 1.0) if ramp_down else None
    tp, p = bs.t, bs.get("CaliperPressure" + sfx)
    tw, w = ws.t, ws.get("WheelSpeed" + sfx)
    dt = float(np.median(np.diff(tw)))
    # ---- b3 and viscous friction: the free wheel, from the step to the end of the release
    if hold and rel2:
        m = (tw >= step[1]) & (tw <= rel2[2])
        k = np.nonzero(m)[0]
        k = k[(k > 0) & (k < len(w) - 1)]
        wdot = (w[k + 1] - w[k - 1]) / (tw[k + 1] - tw[k - 1])
        # the reading of a toothed-wheel sensor is the mean over the last period: half a period old
        pk = np.interp(tw[k] - 0.5 * dt, tp, p)
        ok = w[k] > max(2.0, 0.15 * np.max(w[k])) if len(k) else np.array([], bool)
        if np.count_nonzero(ok) >= 8:
            a = np.column_stack([pk[ok], w[k][ok]])
            coef, *_ = np.linalg.lstsq(a, wdot[ok], rcond=None)
            if coef[0] < 0:
                found.b3 = float(-coef[0] / kb)
                found.viscous_nms = float(max(0.0, coef[1] / coef[0] * kb))
        if found.b3 is None:
            found.notes.append("b3: the free wheel's deceleration could not be fitted")
    # ---- torque rates at full duty over the pressure range
    if ramp_up:
        top = float(np.max(p[(tp >= ramp_up[1]) & (tp <= ramp_up[2] + 0.02)]))
        lo, hi = 0.1 * top, 0.9 * top
        found.pressure_range_bar = (round(lo, 2), round(hi, 2))
        found.apply_nm_per_ms, d_eq = _rate(tp, p, ramp_up, lo, hi, kb, rising=True)
        found.delay_ms = d_eq
        if ramp_down:
            found.release_nm_per_ms, _ = _rate(tp, p, ramp_down, lo, hi, kb, rising=False)
    # ---- the peak slip, on the slow apply with the wheel on the drum
    if slow and found.b3 and data.has("VEHICLE_MOTION"):
        vm = data["VEHICLE_MOTION"]
        m = (tw >= slow[1]) & (tw <= slow[2] + 0.05)
        k = np.nonzero(m)[0]
        k = k[(k > 0) & (k < len(w) - 1)]
        if len(k) > 10:
            wdot = (w[k + 1] - w[k - 1]) / (tw[k + 1] - tw[k - 1])
            pk = np.interp(tw[k] - 0.5 * dt, tp, p)
            v = np.interp(tw[k] - 0.5 * dt, vm.t, vm.get("DrumSpeed"))
            force = (wdot / found.b3 + kb * pk + (found.viscous_nms or 0.0) * w[k]) / r
            slip = np.where(v > 0.5, (w[k] * r - v) / np.maximum(v, 1e-6), 0.0)
            f_s = np.convolve(force, np.ones(5) / 5, mode="same")
            band = (slip < -0.005) & (slip > -0.45)
            if np.any(band):
                j = np.argmax(np.where(band, f_s, -np.inf))
                found.peak_slip = float(-slip[j])
    return found


def _rate(tp, p, seg, lo: float, hi: float, kb: float, rising: bool) -> tuple[tuple[float, float] | None, float | None]:  # noqa: ANN001
    """(min, max) of kb |dp/dt| in N m/ms where lo <= p <= hi on a ramp, and (rising) the
    equivalent dead time in ms."""
    m = (tp >= seg[1]) & (tp <= seg[2] + 0.02)
    t, q = tp[m], p[m]
    if len(t) < 4:
        return None, None
    slope = np.diff(q) / np.diff(t)
    mid = 0.5 * (q[1:] + q[:-1])
    tm = 0.5 * (t[1:] + t[:-1])
    keep = (mid >= lo) & (mid <= hi) & (tm >= seg[1] + 0.012)  # past the solenoid's first response
    if rising:
        keep &= slope > 0
    else:
        keep &= slope < 0
    if np.count_nonzero(keep) < 2:
        return None, None
    rates = np.abs(slope[keep]) * kb / 1000.0
    delay = None
    if rising:
        # the dead time that explains the rise: t - (p - p0) / rate at the first kept sample
        k = int(np.nonzero(keep)[0][0]) + 1
        rate0 = float(np.abs(slope[keep][0]))
        delay = max(0.0, (t[k] - seg[1]) - (q[k] - q[0]) / rate0) * 1000.0 if rate0 > 0 else None
    return (float(rates.min()), float(rates.max())), (round(delay, 2) if delay is not None else None)


def fragment(found: Identification, cfg: AbsConfig) -> dict[str, Any]:
    """The controller config fragment of the constants found."""
    out: dict[str, Any] = {"controller": {}}
    b3 = found.b3_hat()
    ga = found.ga()
    c = out["controller"]
    if b3:
        c["b3_hat"] = round(b3, 4)
    if ga:
        b3s = [w.b3 for w in found.wheels if w.b3] or [b3 or cfg.controller.b3_hat]
        ga_hat = ga[1] * max(b3s) / (b3 or cfg.controller.b3_hat) / BETA_HI
        lo = ga[0] * min(b3s) / ((b3 or cfg.controller.b3_hat) * ga_hat)
        c["ga_hat_nm_per_ms"] = round(ga_hat, 4)
        c["beta_range"] = [round(max(lo, 0.001), 4), BETA_HI]
    for name, w in zip(WHEELS, found.wheels):
        if w.peak_slip:
            out[name] = {"target_slip": round(-w.peak_slip, 4)}
    return out


def table(found: Identification) -> str:
    def f(x, fmt="{:.3f}"):  # noqa: ANN001
        if x is None:
            return "-"
        if isinstance(x, tuple):
            return "-".join(fmt.format(v) for v in x)
        return fmt.format(x)

    lines = [f"{'wheel':<7}{'b3 1/(kg m^2)':>14}{'viscous N m s':>14}{'apply N m/ms':>15}{'release N m/ms':>16}{'over bar':>13}{'delay ms':>10}{'peak slip':>10}"]
    for name, w in zip(WHEELS, found.wheels):
        lines.append(
            f"{name:<7}{f(w.b3):>14}{f(w.viscous_nms, '{:.3f}'):>14}{f(w.apply_nm_per_ms, '{:.2f}'):>15}{f(w.release_nm_per_ms, '{:.2f}'):>16}"
            f"{f(w.pressure_range_bar, '{:.0f}'):>13}{f(w.delay_ms, '{:.1f}'):>10}{f(w.peak_slip):>10}"
        )
        lines += [f"  {name}: {n}" for n in w.notes]
    return "\n".join(lines)
