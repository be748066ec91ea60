"""Fault-injection matrix: each fault against each phase of a stop, read from the log.

One lock-step run of the controller against the emulator (``inproc``: the frames the
bus would carry, no bus) per (fault, phase) cell of the Fig. 5 stop (dry drum, target
slip 0.1, pedal at 1.5 s, ABS control from 1.56 s to 4.28 s, standstill at 4.77 s).
The fault starts at the phase's time and lasts to the end of the run. From the
recorded log alone each cell gets:

- the detection time: the first ABS_STATUS in FAULT after the fault began, minus the
  fault time (for lost commands, which only the plant can see: the first PLANT_TRUTH
  with the valve fail-safe flag);
- the passive time: from the fault to the first passive (base braking) valve command
  from which the commands stay passive (for lost commands: the plant's valves);
- the fault code, against the codes that name the fault;
- whether every command in the log is within its DBC limits.

A cell passes when the fault was detected (FAULT, or DEGRADED for a timeout: the valves
passive at once, FAULT after ``timeout_latch_ms``) within ``periods`` control periods (3;
for the stuck-at faults, 10: 50 ms), the valves went passive in the same time, the code
names the fault, and no command left its limits. The process-level faults (controller killed and restarted, plant
restarted) need real processes: ``tests/test_fault_matrix.py`` runs them on a bus.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from abs_common.dbc import load_contract

from .inproc import run_inproc
from abs_common.logs import read_log

PERIOD_S = 0.005
SCENARIO = "fig5_dry_slip010"
PHASES = {  # name: fault time, s
    "before": 1.0,  # rolling, brake released: READY
    "entry": 1.56,  # the first cycle of ABS control
    "during": 2.9,  # in the middle of ABS control
    "near_end": 4.2,  # the last tenth of a second of ABS control (about 2.5 m/s)
}
AFTER_S = 0.25  # the run goes on this long after the fault


@dataclass(frozen=True)
class Fault:
    name: str  # the row label
    kind: str  # the scenario fault kind
    extra: dict
    codes: tuple[str, ...]  # fault codes that name it
    periods: int = 3
    steady_periods: int | None = None  # allowed in the phase "before" (steady speed), if other
    known_limits: tuple[tuple[str, str], ...] = ()  # (phase, why it cannot be detected in time there)


LOW_SPEED = (
    "below about 4 m/s a wheel passes fewer than two sensor edges per 5 ms period, so a sensor"
    " that stops (or sticks) reads like a wheel that is locking (or rolling slowly); caught by the"
    " released-wheel check (0.3 s) or ended by the ABS exit at 2 m/s, after which the valves are passive"
)

STUCK_PERIODS = 10  # 50 ms: a stuck sensor shows once the physics (or, at a steady speed, its noise) says it must have changed

FAULTS = (
    Fault("wheel speed dropout (front sensor sees no edges)", "wheel_dropout", {"wheel": "front"}, ("WHEEL_SPEED_IMPLAUSIBLE",),
          known_limits=(("near_end", LOW_SPEED),)),
    Fault("wheel speed stuck (rear frozen)", "wheel_stuck", {"wheel": "rear"}, ("WHEEL_SPEED_STUCK",), STUCK_PERIODS),
    Fault("wheel speed spike (+30 rad/s front)", "wheel_spike", {"wheel": "front", "value": 30.0}, ("WHEEL_SPEED_IMPLAUSIBLE",)),
    Fault("wheel sensor reports bad quality", "wheel_quality", {"wheel": "rear"}, ("WHEEL_SPEED_QUALITY",)),
    Fault("accelerometer stuck", "accel_stuck", {}, ("ACCEL_STUCK",), STUCK_PERIODS),
    Fault("accelerometer bias jump (+3 g)", "accel_bias_jump", {"value": 3.0}, ("ACCEL_OUT_OF_RANGE",)),
    Fault("accelerometer reports bad quality", "accel_quality", {}, ("ACCEL_QUALITY",)),
    Fault("all sensor frames stopped", "frames_stopped", {"message": "sensors"}, ("WHEEL_SPEED_TIMEOUT", "MOTION_TIMEOUT", "BRAKE_STATUS_TIMEOUT")),
    Fault("WHEEL_SPEEDS stopped", "frames_stopped", {"message": "WHEEL_SPEEDS"}, ("WHEEL_SPEED_TIMEOUT",)),
    Fault("VEHICLE_MOTION stopped", "frames_stopped", {"message": "VEHICLE_MOTION"}, ("MOTION_TIMEOUT",)),
    Fault("BRAKE_STATUS stopped", "frames_stopped", {"message": "BRAKE_STATUS"}, ("BRAKE_STATUS_TIMEOUT",)),
    Fault("CRC corrupted (WHEEL_SPEEDS)", "crc_corrupt", {"message": "WHEEL_SPEEDS"}, ("E2E_CRC",)),
    Fault("CRC corrupted (VEHICLE_MOTION)", "crc_corrupt", {"message": "VEHICLE_MOTION"}, ("E2E_CRC",)),
    Fault("alive counter frozen (WHEEL_SPEEDS)", "counter_frozen", {"message": "WHEEL_SPEEDS"}, ("E2E_COUNTER",)),
    Fault("alive counter jumping (BRAKE_STATUS)", "counter_jump", {"message": "BRAKE_STATUS"}, ("E2E_COUNTER",)),
    Fault("wrong DLC (WHEEL_SPEEDS)", "wrong_dlc", {"message": "WHEEL_SPEEDS"}, ("WRONG_DLC",)),
    Fault("CAN controller bus-off", "bus_error", {"conditions": ["BusOff"]}, ("BUS_OFF",)),
    Fault("valve commands lost (plant side)", "command_loss", {}, ("PLANT_FAILSAFE",)),
)


@dataclass
class Cell:
    fault: str
    phase: str
    t_fault_s: float
    detected: bool
    detect_s: float | None
    passive_s: float | None
    code: str
    code_ok: bool
    limits_ok: bool
    periods: int
    ok: bool
    known_limit: str = ""  # why this cell is not expected to pass


def _scenario(fault: Fault, t: float) -> str:
    f = {"kind": fault.kind, "at_s": t, **fault.extra}
    return json.dumps(
        {
            "description": f"fault matrix: {fault.name} at {t} s",
            "period_ms": 5.0,
            "initial_speed_mps": 17.88,
            "duration_s": round(t + AFTER_S, 3),
            "end": "duration",
            "pedal": {"apply_at_s": 1.5, "ramp_s": 0.05},
            "surfaces": {"front": "dry_drum", "rear": "dry_drum"},
            "controller": {"front": {"target_slip": -0.10}, "rear": {"target_slip": -0.10}},
            "faults": [f],
        }
    )


def _limits_ok(contract, data) -> bool:  # noqa: ANN001
    cmd = data["VALVE_CMD"]
    spec = contract.message("VALVE_CMD")
    for name, s in spec.signals.items():
        if name in cmd.sig:
            v = cmd.get(name)
            if len(v) and (v.min() < s.minimum - 1e-9 or v.max() > s.maximum + 1e-9):
                return False
    return True


def run_cell(fault: Fault, phase: str, work: Path) -> Cell:
    contract = load_contract()
    t = PHASES[phase]
    work.mkdir(parents=True, exist_ok=True)
    scen = work / "scenario.yaml"
    scen.write_text(_scenario(fault, t))  # JSON is YAML
    res = run_inproc(str(scen), work)
    data = read_log(res.log_path)
    eps = 1e-6
    if fault.kind == "command_loss":
        tr = data["PLANT_TRUTH"]
        fs = (tr.get("ValveFailsafe_F") > 0.5) & (tr.get("ValveFailsafe_R") > 0.5)
        idx = np.nonzero(fs & (tr.t >= t - eps))[0]
        detect = float(tr.t[idx[0]] - t) if len(idx) else None
        passive, code = detect, "PLANT_FAILSAFE" if len(idx) else "-"
        # the plant's truth frame comes every 10 ms: its flag is seen up to 10 ms after the fact
        allowed = fault.periods * PERIOD_S + 0.010
    else:
        st = data["ABS_STATUS"]
        states = contract.choices("ABS_STATUS", "State")
        # detected: the first status in FAULT or in DEGRADED (a timeout: passive at once, latched later)
        idx = np.nonzero(np.isin(st.get("State"), [states["FAULT"], states["DEGRADED"]]) & (st.t >= t - eps))[0]
        detect = float(st.t[idx[0]] - t) if len(idx) else None
        code = contract.choice_name("ABS_STATUS", "FaultCode", int(st.get("FaultCode")[idx[0]])) if len(idx) else "-"
        cmd = data["VALVE_CMD"]
        pas = (cmd.get("Mode_F") < 0.5) & (cmd.get("Mode_R") < 0.5)
        after = cmd.t >= t - eps
        # the first passive command from which every later one is passive
        active_after = np.nonzero(after & ~pas)[0]
        start = active_after[-1] + 1 if len(active_after) else int(np.argmax(after))
        passive = float(cmd.t[start] - t) if start < len(cmd.t) and pas[start:].all() else None
        if passive is not None:
            passive = max(0.0, passive)
        periods = fault.steady_periods if (phase == "before" and fault.steady_periods) else fault.periods
        allowed = periods * PERIOD_S
    code_ok = code in fault.codes
    limits = _limits_ok(contract, data)
    detected = detect is not None
    # (+0.5 ms: a cycle's frames carry the time the controller sent them, just after the cycle's)
    ok = bool(
        detected and detect <= allowed + 5e-4 and passive is not None and passive <= allowed + 5e-4 and code_ok and limits
    )
    why = dict(fault.known_limits).get(phase, "")
    return Cell(fault.name, phase, t, detected, detect, passive, code, code_ok, limits, round(allowed / PERIOD_S), ok, why)


def run_matrix(work: Path, faults=FAULTS, phases=tuple(PHASES)) -> list[Cell]:  # noqa: ANN001
    cells = []
    for i, f in enumerate(faults):
        for ph in phases:
            cells.append(run_cell(f, ph, work / f"{i:02d}_{f.kind}_{ph}"))
    return cells


def table(cells: list[Cell]) -> str:
    """Markdown: one row per fault, one column per phase: detection ms / code."""
    phases = list(dict.fromkeys(c.phase for c in cells))
    rows = {}
    for c in cells:
        rows.setdefault(c.fault, {})[c.phase] = c
    head = "| fault | " + " | ".join(phases) + " | code |\n|---|" + "---|" * (len(phases) + 1) + "\n"
    out = []
    for name, by in rows.items():
        cols = []
        for ph in phases:
            c = by.get(ph)
            if c is None:
                cols.append("")
            elif not c.detected:
                cols.append("not detected (a)" if c.known_limit else "**not detected**")
            else:
                mark = "" if c.ok else (" (a)" if c.known_limit else " **(fails)**")
                cols.append(f"{c.detect_s * 1000:.0f} ms{mark}")
        codes = sorted({c.code for c in by.values() if c.code != "-"})
        out.append(f"| {name} | " + " | ".join(cols) + " | " + ", ".join(codes) + " |")
    return head + "\n".join(out) + "\n"


def summary(cells: list[Cell]) -> dict:
    det = [c.detect_s for c in cells if c.detect_s is not None]
    return {
        "cells": len(cells),
        "passed": sum(c.ok for c in cells),
        "failed": [f"{c.fault} @ {c.phase}: detect {c.detect_s}, passive {c.passive_s}, code {c.code}" for c in cells if not c.ok and not c.known_limit],
        "known_limits": [f"{c.fault} @ {c.phase}: detect {c.detect_s}, passive {c.passive_s}" for c in cells if not c.ok and c.known_limit],
        "worst_detection_ms": round(max(det) * 1000, 1) if det else None,
        "worst_detection_ms_3_period_faults": round(max((c.detect_s for c in cells if c.detect_s is not None and c.periods == 3 and not c.known_limit), default=0) * 1000, 1),
        "cells_detail": [asdict(c) for c in cells],
    }
