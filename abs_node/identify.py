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
- the command-to-pressure delay: the dead time and the first-order lag that explain the
  ramp's rise from closed valves (command latency, solenoid);
- the rolling radius: the speed reference over the wheel speed, rolling free on the
  drum before the slow apply, and the speed reading's noise there;
- the tyre's peak slip: where the wheel's tyre force, (dw/dt / b3 + kb p + c w) / r,
  is largest on the slow apply, the slip taken against the speed reference (the drum
  speed in the test cell); not given where the slip never ran on past a peak (a brake
  too weak to lock the wheel).

``fragment`` turns the result into the controller's constants: ``b3_hat`` the wheels'
mean b3, ``ga_hat`` such that the largest beta is the paper's 1.2 (so ``beta_range``
spans the torque rates found, and the numbers of Eq. 13 hold), the solenoid lag and
(as measurement delay) the dead time for the gain design, the slip filter that keeps
the speed noise's share of the slowest valve's torque step small (``slip_filter``), the
target slip of each wheel its peak slip. ``kv_dt: optimal`` then designs the gain for
that identified loop (``abs_node.design``).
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
MIN_LAG_MS = 0.5  # a lag found as 0 is the fit's floor, not a perfect valve
MAX_DELAY = 2.0  # periods (controller.measurement_delay's upper bound)
NOISE_SHARE = 0.3  # of the valve's torque step per period, for the speed noise's 1 sigma (campaign-tuned: 0.35 held the duty at a limit in 0.12 of the cycles on the 1 N m/ms valve's 30 m/s low-mu stop, 0.25 cost the noisy sensor's 0.25 peak 0.975 -> 0.970)
NOISY_TORQUE_NM = 15.0  # a wheel's speed noise as road torque (1 sigma, one sample's central difference) beyond which the peak seeker band-limits and tests its slope (48-tooth sensors on the drum: 7-8 N m; 0.3 rad/s on each reading: 31 N m)
BAND_DITHERS = 4.0  # the band limit's corner in dither frequencies
SIGNIFICANCE = 1.5  # standard errors (campaign-tuned on sensor_noisy, twenty seeds: 2 cost the wet-to-dry jump 0.971 -> 0.966, 1 the low-mu stop)
MIN_FILTER = 0.01  # the slip filter's lowest factor (a time constant of 100 periods)


class IdentifyError(ValueError):
    """The log is no commissioning run (or a phase of it is missing)."""


@dataclass
class WheelFound:
    b3: float | None = None  # 1/(kg m^2)
    viscous_nms: float | None = None
    apply_nm_per_ms: tuple[float, float] | None = None  # (min, max) over the pressure range
    release_nm_per_ms: tuple[float, float] | None = None
    pressure_range_bar: tuple[float, float] | None = None
    delay_ms: tuple[float, float] | None = None  # (dead time, first-order lag) from command to pressure
    peak_slip: float | None = None  # magnitude
    radius_m: float | None = None  # rolling radius: the speed reference over the wheel speed, rolling free
    speed_delay_periods: float | None = None  # the speed's central difference against the pressure reading
    speed_noise_rad_s: float | None = None  # the speed reading's noise, rolling free: std of its first difference / sqrt(2)
    noise_speed_mps: float | None = None  # the drum's speed where that noise was measured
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


def _after(segs: list, start: float, pred) -> tuple[float, float, float] | None:
    for s in segs:
        if s[1] >= start - 1e-9 and pred(s[0]):
            return s
    return None


def identify(data: LogData, cfg: AbsConfig, contract: Any = None) -> Identification:
    for name in ("WHEEL_SPEEDS", "BRAKE_STATUS", "VALVE_CMD"):
        if not data.has(name):
            raise IdentifyError(f"no {name} frames in the log")
    diag = data.series.get("ABS_DIAG")
    if contract is not None and diag is not None and len(diag):
        laws = {contract.choice_name("ABS_DIAG", "ControllerType", int(v)) for v in set(diag.get("ControllerType"))}
        if "COMMISSION" not in laws:
            raise IdentifyError(f"no commissioning run: the controller ran the {', '.join(sorted(laws)).lower()} law (controller.law: commission)")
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
    coast = segs[segs.index(step) - 1] if segs.index(step) > 0 and segs[segs.index(step) - 1][0] == -1.0 else None
    hold = _after(segs, step[2], lambda x: x == 0.0)
    rel2 = _after(segs, hold[2], lambda x: x == -1.0) if hold else None
    ramp_up = _after(segs, rel2[2], lambda x: x == 1.0) if rel2 else None
    ramp_down = _after(segs, ramp_up[2], lambda x: x == -1.0) if ramp_up else None
    slow = _after(segs, ramp_down[2], lambda x: x > 0.0) if ramp_down else None
    tp, p = bs.t, bs.get("CaliperPressure" + sfx)
    tw, w = ws.t, ws.get("WheelSpeed" + sfx)
    dt = float(np.median(np.diff(tw)))
    # ---- b3 and viscous friction: the free wheel while it coasts released and during the
    # hold (the pressure settled)
    if hold and rel2:
        m = (tw >= hold[1] + 3 * dt) & (tw <= hold[2])
        if coast:
            m |= (tw >= coast[1] + 0.1) & (tw <= coast[2])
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
        else:
            t_end = rel2[2]  # the step, the hold and the release after it
            found.speed_delay_periods = _speed_delay(tw, w, tp, p, step[1], t_end, found.b3 * kb, found.b3 * (found.viscous_nms or 0.0), dt)
    # ---- torque rates at full duty over the pressure range
    if ramp_up:
        top = float(np.max(p[(tp >= ramp_up[1]) & (tp <= ramp_up[2] + 0.02)]))
        lo, hi = 0.1 * top, 0.9 * top
        found.pressure_range_bar = (round(lo, 2), round(hi, 2))
        found.apply_nm_per_ms, d_eq = _rate(tp, p, ramp_up, lo, hi, kb, rising=True)
        found.delay_ms = d_eq
        if ramp_down:
            found.release_nm_per_ms, _ = _rate(tp, p, ramp_down, lo, hi, kb, rising=False)
    # ---- the rolling radius: the last 0.3 s before the slow apply, back on the drum, released
    vm = data.series.get("VEHICLE_MOTION")
    if slow and vm is not None and len(vm):
        m = (tw >= slow[1] - 0.3) & (tw < slow[1]) & (w > 5.0)
        if np.count_nonzero(m) >= 10:
            found.radius_m = float(np.median(np.interp(tw[m] - 0.5 * dt, vm.t, vm.get("DrumSpeed")) / w[m]))
            r = found.radius_m
            # white noise on each reading: its first difference has twice the variance (the
            # drum's own deceleration is the difference's mean)
            found.speed_noise_rad_s = float(np.std(np.diff(w[m])) / math.sqrt(2.0))
            found.noise_speed_mps = float(np.mean(np.interp(tw[m], vm.t, vm.get("DrumSpeed"))))
    # ---- the peak slip, on the slow apply with the wheel on the drum
    if slow and found.b3 and vm is not None and len(vm):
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
                j = int(np.argmax(np.where(band, f_s, -np.inf)))
                past = slip[j:] < 1.5 * slip[j]  # the slip ran on beyond the peak: the force fell
                if np.any(past) and np.min(f_s[j:][past]) < 0.97 * f_s[j]:
                    found.peak_slip = float(-slip[j])
                else:
                    found.notes.append(f"peak slip: not passed (the slip reached {-slip.min():.3f}; the brake could not lock the wheel?)")
    return found


def _speed_delay(tw, w, tp, p, t0: float, t1: float, gain: float, visc: float, dt: float) -> float | None:  # noqa: ANN001
    """How much older (in periods) the speed's central difference is than the pressure
    reading of the same frame: the delay d that best explains the lifted wheel's
    deceleration through the pressure step, dw/dt(t) = -gain p(t - d) - visc w (a toothed
    sensor's reading, its speed's mean over the period before it: about 0.5; an
    instantaneous one: about 0)."""
    k = np.nonzero((tw >= t0) & (tw <= t1))[0]
    k = k[(k > 0) & (k < len(w) - 1)]
    k = k[w[k] > max(2.0, 0.15 * float(np.max(w[k])))] if len(k) else k  # turning: its speed tells its torque
    if len(k) < 8:
        return None
    wdot = (w[k + 1] - w[k - 1]) / (tw[k + 1] - tw[k - 1])
    best = None
    for d in np.arange(0.0, 1.0001, 0.05):
        r = wdot + gain * np.interp(tw[k] - d * dt, tp, p) + visc * w[k]
        err = float(r @ r)
        if best is None or err < best[0]:
            best = (err, float(d))
    return round(best[1], 2)


def _rate(tp, p, seg, lo: float, hi: float, kb: float, rising: bool) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
    """(min, max) of kb |dp/dt| in N m/ms where lo <= p <= hi on a full-duty ramp, and
    (rising) the equivalent dead time in ms (latency and solenoid lag: the pressure's
    asymptote p0 + R (t - d)).

    Slopes are least-squares fits over windows spanning at least 3 bar (a slow actuator
    moves less than the sensor's resolution per period), past the solenoid's lag (from
    where the rate first comes within 10 % of its largest)."""
    m = (tp >= seg[1]) & (tp <= seg[2] + 0.02)
    t, q = tp[m], p[m]
    if len(t) < 5:
        return None, None
    p0 = float(np.interp(seg[1], tp, p))  # the pressure when the command changed
    mid = (q >= lo) & (q <= hi)
    if np.count_nonzero(mid) < 3:
        return None, None
    r_avg = abs(np.polyfit(t[mid], q[mid], 1)[0])
    dt = float(np.median(np.diff(t)))
    n = int(min(max(3, math.ceil(3.0 / max(r_avg * dt, 1e-9))), max(3, len(t) // 3)))
    half = n // 2
    centres, slopes, levels = [], [], []
    for c in range(half, len(t) - half):
        sl = np.polyfit(t[c - half:c + half + 1], q[c - half:c + half + 1], 1)[0]
        centres.append(t[c])
        slopes.append(sl)
        levels.append(q[c])
    if not slopes:
        return None, None
    tc, sl, lv = np.asarray(centres), np.asarray(slopes), np.asarray(levels)
    mag = np.abs(sl) * (1.0 if rising else 1.0)
    good_sign = sl > 0 if rising else sl < 0
    settled = tc >= tc[int(np.argmax(mag >= 0.9 * mag[good_sign].max()))] if np.any(good_sign) else np.zeros(len(tc), bool)
    keep = settled & good_sign & (lv >= lo) & (lv <= hi)
    if np.count_nonzero(keep) < 1:
        return None, None
    rates = mag[keep] * kb / 1000.0
    delay = None
    if rising:
        delay = _dead_time_and_lag(t, q, seg[1], p0)
    return (float(rates.min()), float(rates.max())), delay


def _dead_time_and_lag(t: np.ndarray, q: np.ndarray, t_cmd: float, p0: float) -> tuple[float, float] | None:
    """(dead time, lag) in ms of the ramp's rise from closed valves: the best fit of
    p0 + R g(t - t_cmd - d), g(s) = s - tau (1 - exp(-s/tau)) (a rate R behind a
    first-order lag tau and a pure delay d), over the ramp's first half (a valve's rate
    falls with the pressure beyond)."""
    top = float(q.max())
    e = q <= p0 + 0.5 * (top - p0)
    s_all, y = t[e] - t_cmd, q[e] - p0
    if len(y) < 3:
        return None
    best = None
    for tau in np.arange(0.0, 0.0505, 0.0005):
        for d in np.arange(0.0, 0.0205, 0.0005):
            s = np.maximum(s_all - d, 0.0)
            g = s - tau * (1.0 - np.exp(-s / tau)) if tau > 0 else s
            gg = float(g @ g)
            if gg <= 0:
                continue
            rate = float(g @ y) / gg
            err = float(np.sum((y - rate * g) ** 2))
            if best is None or err < best[0]:
                best = (err, d, tau)
    if best is None:
        return None
    return round(float(best[1]) * 1000.0, 2), round(float(best[2]) * 1000.0, 2)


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
    delays = [w.delay_ms for w in found.wheels if w.delay_ms]
    if delays:
        # the solenoid's lag for the design's plant and the lag model; the dead time (command
        # latency) trails the loop like a late measurement, so it adds to measurement_delay
        c["actuator"] = {"lag_ms": round(float(max(max(d[1] for d in delays), MIN_LAG_MS)), 2)}
        dead = max(d[0] for d in delays)
        c["measurement_delay"] = round(float(min(cfg.controller.measurement_delay + dead / cfg.period_ms, MAX_DELAY)), 3)
    delays = [w.speed_delay_periods for w in found.wheels if w.speed_delay_periods is not None]
    if delays:  # the peak seeker pairs the brake torque with the speed's difference at this offset
        c["peak_seeking"] = {"torque_align": round(float(min(max(np.mean(delays), 0.0), 1.0)), 2)}
    noise = [w.speed_noise_rad_s for w in found.wheels if w.speed_noise_rad_s]
    torque_noise = [w.speed_noise_rad_s / ((w.b3 or b3 or cfg.controller.b3_hat) * cfg.dt * math.sqrt(2.0)) for w in found.wheels if w.speed_noise_rad_s]
    if torque_noise and max(torque_noise) > NOISY_TORQUE_NM:
        # the road torque the seeker differentiates from the speed is mostly this noise: its
        # slope is measured within a band about the dither, and moves only where it is not noise
        c.setdefault("peak_seeking", {}).update(band_hz=round(BAND_DITHERS * cfg.controller.peak_seeking.dither_hz, 2), significance=SIGNIFICANCE)
    if noise and ga and (b3 or cfg.controller.b3_hat):
        c["slip_filter"] = round(slip_filter(max(noise), 0.5 * (ga[0] + ga[1]), b3 or cfg.controller.b3_hat, cfg.dt, cfg.controller.slip_filter), 4)
        speeds = [w.noise_speed_mps for w in found.wheels if w.noise_speed_mps]
        if speeds:  # sized at this speed; the noise grows with it (edge-timing jitter)
            c["slip_filter_speed_mps"] = round(min(speeds), 2)
    for name, w in zip(WHEELS, found.wheels):
        wheel: dict[str, Any] = {}
        if w.radius_m:
            wheel["radius_m"] = round(w.radius_m, 4)
        if w.peak_slip:
            wheel["target_slip"] = round(-w.peak_slip, 4)
        if wheel:
            out[name] = wheel
    return out


def slip_filter(noise_rad_s: float, ga_nm_per_ms: float, b3: float, dt: float, default: float) -> float:
    """The slip filter's factor for a wheel-speed noise ``noise_rad_s`` (1 sigma): the law's
    derivative term turns the filtered noise, about alpha sigma per period, into a torque
    demand of alpha sigma / (b3 dt) per period; it may take NOISE_SHARE of what the valve
    can do in a period (ga dt, ga the middle of the rates found), so the duty follows the
    slip and not the sensor's noise. Never above the configured factor (the drum's 0.5),
    never below MIN_FILTER."""
    alpha = NOISE_SHARE * ga_nm_per_ms * 1000.0 * b3 * dt * dt / max(noise_rad_s, 1e-6)
    return float(min(max(alpha, MIN_FILTER), default))


def table(found: Identification) -> str:
    def f(x, fmt="{:.3f}"):
        if x is None:
            return "-"
        if isinstance(x, tuple):
            return "-".join(fmt.format(v) for v in x)
        return fmt.format(x)

    lines = [f"{'wheel':<7}{'b3 1/(kg m^2)':>14}{'viscous N m s':>14}{'apply N m/ms':>15}{'release N m/ms':>16}{'over bar':>13}{'delay+lag ms':>14}{'radius m':>10}{'noise rad/s':>12}{'peak slip':>10}"]
    for name, w in zip(WHEELS, found.wheels):
        lines.append(
            f"{name:<7}{f(w.b3):>14}{f(w.viscous_nms, '{:.3f}'):>14}{f(w.apply_nm_per_ms, '{:.2f}'):>15}{f(w.release_nm_per_ms, '{:.2f}'):>16}"
            f"{f(w.pressure_range_bar, '{:.0f}'):>13}{f(w.delay_ms, '{:.1f}'):>14}{f(w.radius_m, '{:.4f}'):>10}{f(w.speed_noise_rad_s, '{:.4f}'):>12}{f(w.peak_slip):>10}"
        )
        lines += [f"  {name}: {n}" for n in w.notes]
    return "\n".join(lines)
