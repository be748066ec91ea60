"""Closed-loop runs: plant-node and abs-node as two processes on one bus.

``run_scenario`` resolves and validates every config first (so a bad value
stops before anything starts), takes the output directory for itself (a lock:
two runs never write into one directory), writes the resolved files into it,
checks that nobody else talks on the bus, starts the recorder and abs-node,
waits until it listens, starts plant-node, shows a progress line, and when the
plant ends (standstill or the scenario's end) stops the controller with SIGTERM
(it sends a passive command and exits 0), drains the bus into the log and
checks the log (``verdict``): a run whose log is incomplete, or that shows
what its scenario does not expect, is a failed run.
"""

from __future__ import annotations

import ctypes
import fcntl
import logging
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import yaml

from abs_common import config as cfgmod
from abs_common.bus import BusSpec, open_bus, resolve
from abs_common.cli import output_dir
from abs_common.dbc import Contract, load_contract
from abs_common.errors import ConfigError, UserError, sigterm_as_interrupt
from abs_node.config import AbsConfig, default_abs_path
from abs_node.node import require_contract as abs_require
from plant_node.config import PlantConfig, default_plant_path, load_scenario, plant_layers
from plant_node.plantcan import WIRE_FAULTS
from plant_node.plantcan import require_contract as plant_require

from . import verdict
from abs_common.logs import LogData, LogStats, iter_log, read_messages
from .recorder import RECORDER_RCVBUF, BusRecorder, Recorder

log = logging.getLogger(__name__)

QUIET_CHECK_S = 0.3  # the bus must be silent this long before a run starts
OUTPUTS = ("report.json", "report.png", "replay.json", "abs_node.stderr", "plant_node.stderr",
           "abs_node.summary.json", "plant_node.summary.json", ".abs_ready")


@dataclass
class RunResult:
    out_dir: Path
    log_path: Path
    plant_rc: int
    abs_rc: int
    wall_s: float
    bus: str
    lockstep: bool
    failure: str = ""  # what went wrong (a node failed, or the log says the run is invalid); "" if nothing
    problems: list[str] = field(default_factory=list)  # the verdict's findings on the log
    data: LogData | None = None  # the decoded log (when it could be read)

    @property
    def ok(self) -> bool:
        return not self.failure


def resolved_configs(
    scenario_name: str, plant_path: str | None, abs_path: str | None, law: str | None
) -> tuple[Any, Path, dict, dict]:
    """(scenario, scenario path, plant raw dict, controller raw dict), all validated,
    and checked against each other and the DBC."""
    scenario, spath = load_scenario(scenario_name)
    pp = Path(plant_path) if plant_path else default_plant_path()
    ap = Path(abs_path) if abs_path else default_abs_path()
    plant_file = cfgmod.read_yaml(pp) or {}
    abs_file = cfgmod.read_yaml(ap) or {}
    for p, raw in ((pp, plant_file), (ap, abs_file)):
        if not isinstance(raw, dict):
            raise ConfigError(f"{p}: (top level): expected a mapping")
    plant_raw = plant_layers(plant_file, scenario)
    abs_raw = cfgmod.deep_merge(abs_file, scenario.controller)
    given = abs_raw.get("period_ms")
    if given is not None and given != scenario.period_ms and (abs_path is not None or "period_ms" in scenario.controller):
        log.warning(
            "the scenario's period_ms %g overrides period_ms %g of the controller config (%s): both nodes run on the scenario's period",
            scenario.period_ms, given, ap if "period_ms" in abs_file else f"{spath}: controller",
        )
    abs_raw["period_ms"] = scenario.period_ms
    if law:
        abs_raw.setdefault("controller", {})["law"] = law
    plant_cfg = cfgmod.build(PlantConfig, plant_raw, f"{spath}: plant (on {pp})")
    abs_cfg = cfgmod.build(AbsConfig, abs_raw, f"{spath}: controller (on {ap})")
    plant_c = load_contract(plant_cfg.dbc)
    abs_c = load_contract(abs_cfg.dbc)
    plant_require(plant_c)
    abs_require(abs_c)
    same_contract(plant_c, abs_c)
    check_scenario(scenario, spath, plant_c)
    return scenario, spath, plant_raw, abs_raw


def _layout(contract: Contract, name: str) -> tuple:
    m = contract.message(name)
    sig = tuple(
        (s.name, s.start, s.length, s.byte_order, s.is_signed, float(s.scale), float(s.offset))
        for s in sorted(m.cantools_message.signals, key=lambda s: s.name)
    )
    return (m.frame_id, m.dlc, m.data_id, sig)


def same_contract(plant: Contract, ctrl: Contract) -> None:
    """The two nodes must speak the same frames: every message both DBCs hold has the
    same ID, DLC, Data ID and signal layout (else: one line naming the first that differs)."""
    if plant.path == ctrl.path:
        return
    for name in sorted(set(plant.messages) & set(ctrl.messages)):
        a, b = _layout(plant, name), _layout(ctrl, name)
        if a != b:
            what = ("ID", "DLC", "E2EDataID", "signal layout")
            i = next(k for k in range(4) if a[k] != b[k])
            detail = f": {b[i]} against {a[i]}" if i < 3 else ""
            raise ConfigError(
                f"the controller's DBC ({ctrl.path}) and the plant's ({plant.path}) disagree on {name}: {what[i]}{detail}"
            )


def check_scenario(scenario: Any, spath: Path, contract: Contract) -> None:
    """What a scenario names must exist: a wire fault's message, an expected fault code."""
    plant_msgs = [m.name for m in contract.sent_by("PLANT")]
    for i, f in enumerate(scenario.faults):
        if f.kind in WIRE_FAULTS:
            if f.message not in ("sensors", "all") and f.message not in plant_msgs:
                raise ConfigError(
                    f"{spath}: faults[{i}].message: {f.message!r} is no message the plant sends "
                    f"(expected sensors, all, or one of: {', '.join(plant_msgs)})"
                )
    codes = set(contract.message("ABS_STATUS").signals["FaultCode"].choices.values()) - {"NONE"}
    for code in scenario.expect_faults:
        if code not in codes:
            raise ConfigError(f"{spath}: expect_faults: {code!r} is no fault code of the DBC (one of: {', '.join(sorted(codes))})")


def check_fault_codes(codes: list[str] | tuple[str, ...], contract: Contract, option: str = "--expect-fault") -> None:
    known = set(contract.message("ABS_STATUS").signals["FaultCode"].choices.values()) - {"NONE"}
    for c in codes:
        if c not in known:
            raise UserError(f"{option} {c!r}: no such fault code (one of: {', '.join(sorted(known))})")


def bus_for_run(spec: BusSpec) -> tuple[str, str | None, dict[str, Any], str]:
    """Resolve the bus once for all processes; a private udp_multicast port unless one is given."""
    given_port = "port" in spec.kwargs
    interface, channel, kwargs, why = resolve(spec)
    if interface == "virtual":
        raise UserError(
            "-i virtual: python-can's virtual bus joins buses inside one process only, and a run has two "
            "(plant-node and abs-node): use udp_multicast or socketcan (abs-testcell compare runs in one process)"
        )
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


class OutputLock:
    """An exclusive lock on an output directory for the length of a run (``flock`` on
    ``DIR/.lock``, released by the kernel if the run dies)."""

    def __init__(self, out: Path) -> None:
        self.path = out / ".lock"
        self.fh = open(self.path, "a+", encoding="utf-8")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.seek(0)
            holder = self.fh.read().strip() or "?"
            self.fh.close()
            raise UserError(f"--out {out}: another run (pid {holder}) is writing into it; use another directory", 1) from None
        self.fh.seek(0)
        self.fh.truncate()
        self.fh.write(f"{os.getpid()}\n")
        self.fh.flush()

    def release(self) -> None:
        try:
            self.fh.seek(0)
            self.fh.truncate()
        finally:
            self.fh.close()  # closing drops the flock


def clear_outputs(out: Path) -> None:
    """Remove what an earlier run left in ``out`` (logs of any format, report, plot,
    summaries), so nothing stale is taken for this run's."""
    for name in OUTPUTS:
        (out / name).unlink(missing_ok=True)
    for p in out.glob("run.*"):
        if p.is_file():
            p.unlink()


def _quiet_bus(bus: Any, seconds: float) -> None:
    """Refuse to start a run on a bus that already carries frames (a second test cell)."""
    end = time.monotonic() + seconds
    seen: dict[int, int] = {}
    while True:
        left = end - time.monotonic()
        if left <= 0:
            break
        m = bus.recv(timeout=left)
        if m is not None and not m.is_error_frame:
            seen[m.arbitration_id] = seen.get(m.arbitration_id, 0) + 1
    if seen:
        ids = ", ".join(f"0x{i:03X}" for i in sorted(seen)[:6])
        raise UserError(
            f"the bus already carries traffic ({sum(seen.values())} frames in {seconds:g} s, IDs {ids}): "
            "another test cell or node is on it; pick another channel or port", 1,
        )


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
    expect_faults: tuple[str, ...] = (),
    max_late: int = 0,
) -> RunResult:
    """``rt_args``: extra real-time flags for (abs-node, plant-node), e.g. SCHED_FIFO;
    ``expect_faults``: controller faults accepted besides the scenario's; ``max_late``:
    late cycles (and plant cycles without a command) a real-time run may have."""
    scenario, spath, plant_raw, abs_raw = resolved_configs(scenario_name, plant_config, abs_config, law)
    plant_contract = load_contract(cfgmod.build(PlantConfig, plant_raw, "plant").dbc)
    check_fault_codes(expect_faults, plant_contract)
    spec = bus or BusSpec()
    interface, channel, kwargs, why = bus_for_run(spec)
    out = output_dir(out_dir)
    lock = OutputLock(out)
    try:
        clear_outputs(out)
        return _run(scenario, spath, plant_raw, abs_raw, out, realtime, (interface, channel, kwargs, why), log_name,
                    progress, startup_timeout, rt_args, plant_contract,
                    verdict.Expectations.of(scenario, plant_contract, realtime, expect_faults, max_late),
                    rcvbuf=spec.receive_buffer)
    finally:
        lock.release()


def _run(scenario, spath, plant_raw, abs_raw, out, realtime, resolved, log_name, progress, startup_timeout,  # noqa: ANN001, PLR0913
         rt_args, contract, expect, rcvbuf: int | None = None) -> RunResult:
    """``rcvbuf``: the receive buffer (bytes) of every socket of the run, the two nodes' and
    the recorder's (default: the system's for the nodes, RECORDER_RCVBUF for the recorder)."""
    interface, channel, kwargs, why = resolved
    lockstep = not realtime
    abs_raw["clock"] = "sim" if lockstep else "wall"
    (out / "plant.yaml").write_text(yaml.safe_dump(plant_raw, sort_keys=False), encoding="utf-8")
    (out / "abs_node.yaml").write_text(yaml.safe_dump(abs_raw, sort_keys=False), encoding="utf-8")
    scen_raw = cfgmod.read_yaml(spath) or {}
    scen_raw.pop("plant", None)
    scen_raw.pop("controller", None)
    (out / "scenario.yaml").write_text(yaml.safe_dump(scen_raw, sort_keys=False), encoding="utf-8")
    busargs = _bus_args(interface, channel, kwargs) + (["--rcvbuf", str(rcvbuf)] if rcvbuf else [])
    log_path = out / log_name
    ready = out / ".abs_ready"
    summaries = {"ABS": out / "abs_node.summary.json", "PLANT": out / "plant_node.summary.json"}
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    t_start = time.monotonic()
    previous = sigterm_as_interrupt()  # SIGTERM also stops the nodes and closes the log
    abs_err = open(out / "abs_node.stderr", "w", encoding="utf-8")
    plant_err = open(out / "plant_node.stderr", "w", encoding="utf-8")
    abs_proc: subprocess.Popen | None = None
    plant_proc: subprocess.Popen | None = None
    failure = ""
    plant_rc = abs_rc = -1
    recorder: BusRecorder | None = None
    rec_bus = None

    def show(end: str = "") -> None:
        if progress is None or recorder is None:
            return
        pg = recorder.progress
        progress.write(f"\r  t = {pg.sim_time:6.3f} s   v = {pg.speed:6.2f} m/s   ABS {pg.abs_state:<8} {pg.frames:7d} frames{end}")
        progress.flush()

    try:
        rec_bus, _ = open_bus(BusSpec(interface, channel, None, kwargs))
        _quiet_bus(rec_bus, QUIET_CHECK_S)
        recorder = BusRecorder(rec_bus, interface, Recorder(log_path, contract, lockstep), rcvbuf or RECORDER_RCVBUF)
        abs_proc = subprocess.Popen(
            [sys.executable, "-m", "abs_node.cli", "run", "--config", str(out / "abs_node.yaml"), "--ready-file", str(ready),
             "--summary", str(summaries["ABS"])]
            + busargs
            + (rt_args[0] if realtime else []),
            stdout=subprocess.DEVNULL, stderr=abs_err, env=env, preexec_fn=_die_with_parent,
        )
        deadline = time.monotonic() + startup_timeout
        while not ready.exists():
            if abs_proc.poll() is not None:
                raise UserError(f"abs-node exited ({abs_proc.returncode}) before it was ready: {_tail(out / 'abs_node.stderr')}", 1)
            if time.monotonic() > deadline:
                raise UserError(f"abs-node not ready after {startup_timeout:.0f} s", 1)
            time.sleep(0.02)
        plant_cmd = [
            sys.executable, "-m", "plant_node.cli", "run", str(out / "scenario.yaml"),
            "--config", str(out / "plant.yaml"), "--summary", str(summaries["PLANT"]),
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
            if time.monotonic() - last > 0.25:
                show()
                last = time.monotonic()
        plant_rc = plant_proc.wait()
        if plant_rc != 0 and not failure:
            failure = f"plant-node exited ({plant_rc}): {_tail(out / 'plant_node.stderr')}"
        abs_rc = _terminate(abs_proc)
        if abs_rc != 0 and not failure:
            failure = f"abs-node exited ({abs_rc}): {_tail(out / 'abs_node.stderr')}"
        recorder.finish()
        show("\n")
    finally:
        for proc in (plant_proc, abs_proc):
            if proc is not None and proc.poll() is None:
                _terminate(proc)
        if recorder is not None:
            try:
                recorder.finish(quiet_s=0.0)  # no-op once finished; after an error: close the file
            except UserError:
                pass
        if rec_bus is not None:
            rec_bus.shutdown()
        abs_err.close()
        plant_err.close()
        ready.unlink(missing_ok=True)
        signal.signal(signal.SIGTERM, previous)
    res = RunResult(out, log_path, plant_rc, abs_rc, time.monotonic() - t_start, why, lockstep, failure)
    if failure:
        return res
    # ---- the log is the record: is it complete and does it show a valid run?
    sent = {who: (verdict.read_summary(p) or {}).get("sent") for who, p in summaries.items()}
    plant_summary = verdict.read_summary(summaries["PLANT"])
    res.data, res.problems = check_log(log_path, contract, expect, scenario.period_ms,
                                       {k: v for k, v in sent.items() if v is not None}, plant_summary)
    if recorder is not None and recorder.receive_errors:
        res.problems.insert(0, f"the recorder's socket failed {recorder.receive_errors} times")
    if res.problems:
        res.failure = "; ".join(res.problems)
    return res


def check_log(
    log_path: Path,
    contract: Contract,
    expect: verdict.Expectations,
    period_ms: float,
    sent: dict[str, dict[str, int]] | None = None,
    plant_summary: dict[str, Any] | None = None,
) -> tuple[LogData | None, list[str]]:
    """Read the run's log once: its decoded series and the verdict's problems."""
    tracker = verdict.CounterTrack(contract)
    data = LogData(str(log_path))
    try:
        read_messages(verdict.track(iter_log(log_path, data.stats), tracker, period_ms), str(log_path), contract, True, data)
    except UserError as exc:
        return None, [str(exc)]
    problems = []
    if data.stats.read_error or data.stats.corrupt_lines:
        problems.append(f"the log cannot be read whole: {data.stats.read_error or f'{data.stats.corrupt_lines} corrupt lines'}")
    problems += verdict.check(data, tracker, contract, expect, sent, plant_summary)
    return data, problems


def _tail(path: Path, n: int = 3) -> str:
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


__all__ = ["LogStats", "RunResult", "check_log", "resolved_configs", "run_scenario"]
