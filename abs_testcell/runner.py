"""Closed-loop runs: plant-node and abs-node as two processes on one bus.

``run_scenario`` resolves and validates every config first (so a bad value
stops before anything starts), writes the resolved files into the output
directory, starts abs-node, waits until it listens, starts the recorder and
then plant-node, shows a progress line, and when the plant ends (standstill
or the scenario's end) stops the controller with SIGTERM (it sends a passive
command and exits 0) and closes the log.
"""

from __future__ import annotations

import ctypes
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import can
import yaml

from abs_common import config as cfgmod
from abs_common.bus import BusSpec, open_bus, resolve
from abs_common.dbc import load_contract
from abs_common.errors import UserError
from abs_node.config import AbsConfig, default_abs_path
from plant_node.config import PlantConfig, default_plant_path, load_scenario

from .recorder import Recorder


@dataclass
class RunResult:
    out_dir: Path
    log_path: Path
    plant_rc: int
    abs_rc: int
    wall_s: float
    bus: str
    lockstep: bool
    failure: str = ""  # what went wrong (a node exited non-zero or before the plant's end); "" if nothing

    @property
    def ok(self) -> bool:
        return not self.failure


def resolved_configs(
    scenario_name: str, plant_path: str | None, abs_path: str | None, law: str | None
) -> tuple[Any, Path, dict, dict]:
    """(scenario, scenario path, plant raw dict, controller raw dict), all validated."""
    scenario, spath = load_scenario(scenario_name)
    pp = Path(plant_path) if plant_path else default_plant_path()
    ap = Path(abs_path) if abs_path else default_abs_path()
    plant_raw = cfgmod.deep_merge(cfgmod.read_yaml(pp) or {}, scenario.plant)
    abs_raw = cfgmod.deep_merge(cfgmod.read_yaml(ap) or {}, scenario.controller)
    abs_raw["period_ms"] = scenario.period_ms
    if law:
        abs_raw.setdefault("controller", {})["law"] = law
    cfgmod.build(PlantConfig, plant_raw, f"{spath}: plant (on {pp})")
    cfgmod.build(AbsConfig, abs_raw, f"{spath}: controller (on {ap})")
    return scenario, spath, plant_raw, abs_raw


def bus_for_run(spec: BusSpec) -> tuple[str, str | None, dict[str, Any], str]:
    """Resolve the bus once for all processes; a private udp_multicast port unless one is given."""
    given_port = "port" in spec.kwargs
    interface, channel, kwargs, why = resolve(spec)
    if interface == "udp_multicast" and not given_port:
        kwargs["port"] = random.Random(os.getpid() ^ time.time_ns()).randint(44000, 60000)
        why = why.rsplit(" port ", 1)[0] + f" port {kwargs['port']}"
    return interface, channel, kwargs, why


def _bus_args(interface: str, channel: str | None, kwargs: dict[str, Any]) -> list[str]:
    args = ["-i", interface]
    if channel:
        args += ["-c", str(channel)]
    if kwargs:
        args += ["--bus-kwargs"] + [f"{k}={v}" for k, v in kwargs.items()]
    return args


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM it when the runner dies, even by SIGKILL, so
    that no orphaned node keeps talking on the bus (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # not Linux: best effort
        pass


def _terminate(proc: subprocess.Popen, grace: float = 10.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def run_scenario(
    scenario_name: str,
    out_dir: str | Path,
    *,
    realtime: bool = False,
    bus: BusSpec | None = None,
    log_name: str = "run.log",
    law: str | None = None,
    plant_config: str | None = None,
    abs_config: str | None = None,
    progress: TextIO | None = None,
    startup_timeout: float = 120.0,
    rt_args: tuple[list[str], list[str]] = ([], []),
) -> RunResult:
    """``rt_args``: extra real-time flags for (abs-node, plant-node), e.g. SCHED_FIFO."""
    scenario, spath, plant_raw, abs_raw = resolved_configs(scenario_name, plant_config, abs_config, law)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lockstep = not realtime
    abs_raw["clock"] = "sim" if lockstep else "wall"
    (out / "plant.yaml").write_text(yaml.safe_dump(plant_raw, sort_keys=False), encoding="utf-8")
    (out / "abs_node.yaml").write_text(yaml.safe_dump(abs_raw, sort_keys=False), encoding="utf-8")
    scen_raw = cfgmod.read_yaml(spath) or {}
    scen_raw.pop("plant", None)
    scen_raw.pop("controller", None)
    (out / "scenario.yaml").write_text(yaml.safe_dump(scen_raw, sort_keys=False), encoding="utf-8")
    interface, channel, kwargs, why = bus_for_run(bus or BusSpec())
    busargs = _bus_args(interface, channel, kwargs)
    contract = load_contract()
    log_path = out / log_name
    ready = out / ".abs_ready"
    ready.unlink(missing_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    t_start = time.monotonic()
    previous = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)  # SIGTERM also closes the log
    abs_err = open(out / "abs_node.stderr", "w", encoding="utf-8")
    plant_err = open(out / "plant_node.stderr", "w", encoding="utf-8")
    abs_proc = subprocess.Popen(
        [sys.executable, "-m", "abs_node.cli", "run", "--config", str(out / "abs_node.yaml"), "--ready-file", str(ready)]
        + busargs
        + (rt_args[0] if realtime else []),
        stdout=subprocess.DEVNULL,
        stderr=abs_err,
        env=env,
        preexec_fn=_die_with_parent,
    )
    plant_proc: subprocess.Popen | None = None
    failure = ""
    recorder: Recorder | None = None
    notifier = None
    rec_bus = None
    try:
        deadline = time.monotonic() + startup_timeout
        while not ready.exists():
            if abs_proc.poll() is not None:
                raise UserError(f"abs-node exited ({abs_proc.returncode}) before it was ready: {_tail(out / 'abs_node.stderr')}", 1)
            if time.monotonic() > deadline:
                raise UserError(f"abs-node not ready after {startup_timeout:.0f} s", 1)
            time.sleep(0.02)
        rec_bus, _ = open_bus(BusSpec(interface, channel, None, kwargs))
        recorder = Recorder(log_path, contract, lockstep)
        notifier = can.Notifier(rec_bus, [recorder], timeout=0.05)
        plant_cmd = [
            sys.executable, "-m", "plant_node.cli", "run",
            "--config", str(out / "plant.yaml"), "--scenario", str(out / "scenario.yaml"),
            "--realtime" if realtime else "--lockstep",
        ] + busargs + (rt_args[1] if realtime else [])
        plant_proc = subprocess.Popen(plant_cmd, stdout=subprocess.DEVNULL, stderr=plant_err, env=env, preexec_fn=_die_with_parent)
        limit = time.monotonic() + startup_timeout + scenario.duration_s * (1.5 if realtime else 60.0)
        last = 0.0
        while plant_proc.poll() is None:
            time.sleep(0.05)
            if abs_proc.poll() is not None:
                # the controller is gone: a lock-step plant would wait out every cycle for
                # its command, so the run ends here, as a failure
                failure = f"abs-node exited ({abs_proc.returncode}) during the run: {_tail(out / 'abs_node.stderr')}"
                _terminate(plant_proc)
                break
            if time.monotonic() > limit:
                _terminate(plant_proc)
                raise UserError("the run did not finish in time", 1)
            if progress is not None and time.monotonic() - last > 0.25:
                pg = recorder.progress
                progress.write(f"\r  t = {pg.sim_time:6.3f} s   v = {pg.speed:6.2f} m/s   ABS {pg.abs_state:<8} {pg.frames:7d} frames")
                progress.flush()
                last = time.monotonic()
        plant_rc = plant_proc.wait()
        if plant_rc != 0 and not failure:
            failure = f"plant-node exited ({plant_rc}): {_tail(out / 'plant_node.stderr')}"
        abs_rc = _terminate(abs_proc)
        if abs_rc != 0 and not failure:
            failure = f"abs-node exited ({abs_rc}): {_tail(out / 'abs_node.stderr')}"
        time.sleep(0.2)  # let the controller's last (passive) frame reach the recorder
        if progress is not None:
            pg = recorder.progress
            progress.write(f"\r  t = {pg.sim_time:6.3f} s   v = {pg.speed:6.2f} m/s   ABS {pg.abs_state:<8} {pg.frames:7d} frames\n")
    finally:
        if plant_proc is not None and plant_proc.poll() is None:
            _terminate(plant_proc)
        if abs_proc.poll() is None:
            _terminate(abs_proc)
        if notifier is not None:
            notifier.stop()
        if recorder is not None:
            recorder.stop()
        if rec_bus is not None:
            rec_bus.shutdown()
        abs_err.close()
        plant_err.close()
        ready.unlink(missing_ok=True)
        signal.signal(signal.SIGTERM, previous)
    return RunResult(out, log_path, plant_rc, abs_rc, time.monotonic() - t_start, why, lockstep, failure)


def _sigterm_as_interrupt(signum: int, frame: Any) -> None:  # noqa: ARG001
    raise KeyboardInterrupt


def _tail(path: Path, n: int = 3) -> str:
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])
