"""Every wrong input ends in one clear line or a documented behaviour: the table.

Each row is one case a user met (issue 12, section 3): the command, the exit code it
must give (2 usage or configuration error, 1 failed run, 0 a documented behaviour) and
a pattern its stderr (or stdout) must show. No row may print a traceback. The next case
is a line to add: ``Case(id, cli("abs-testcell", ...), rc, "pattern")``, or a small
function for the cases that need two processes at once.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest

from ..conftest import ROOT

MODULE = {"abs-testcell": "abs_testcell.cli", "abs-node": "abs_node.cli", "plant-node": "plant_node.cli"}


@dataclass
class Env:
    """Files the cases use, made once per module (see ``env``)."""

    tmp: Path
    log: Path  # a lock-step run's log (in-process run of fig5_dry_slip010)
    cfg: Path  # its controller config
    port: int

    def fmt(self, text: str) -> str:
        return text.format(T=self.tmp, LOG=self.log, CFG=self.cfg, PORT=self.port, ROOT=ROOT)


def _sigint_as_at_a_terminal() -> None:
    """In the child before exec: SIGINT back to its default. A test run started in the
    background of a non-interactive shell inherits SIGINT ignored (as every background job
    there does), and a Python started so keeps ignoring it; Ctrl-C at a terminal is not
    ignored, and that is what the interrupt cases play."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _popen(cmd: str, args: list[str], env: Env, extra_env: dict | None = None, **kw) -> subprocess.Popen:
    e = dict(os.environ, PYTHONUNBUFFERED="1", **(extra_env or {}))
    return subprocess.Popen([sys.executable, "-m", MODULE[cmd], *[env.fmt(a) for a in args]], cwd=ROOT, env=e,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_sigint_as_at_a_terminal, **kw)


def cli(cmd: str, *args: str, extra_env: dict | None = None, timeout: float = 120) -> Callable[[Env], tuple[int, str]]:
    def run(env: Env) -> tuple[int, str]:
        p = _popen(cmd, list(args), env, {k: env.fmt(v) for k, v in (extra_env or {}).items()})
        o, e = p.communicate(timeout=timeout)
        return p.returncode, e + o
    return run


def _wait_for(pred: Callable[[], bool], timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _log_lines(path: Path) -> int:
    try:
        return path.read_text().count("\n")
    except OSError:
        return 0


UDP = ["-i", "udp_multicast", "--bus-kwargs", "port={PORT}"]
LONG = "{T}/long.yaml"  # a 30 s lock-step scenario (stop, then standing)
ENDLESS = "{T}/endless.yaml"  # 600 s: a lock-step run that is certainly still going when it is interrupted


def _second_run_beside_a_first(env: Env, first_out: str, second_out: str, bus: list[str]) -> tuple[int, str]:
    """A second ``abs-testcell run`` started while a first one is recording: the second's result."""
    a = _popen("abs-testcell", ["run", LONG, "--out", "{T}/" + first_out, "--no-plot", *bus], env)
    try:
        _wait_for(lambda: _log_lines(env.tmp / first_out / "run.log") > 100, 60, "the first run's log")
        rc, err = cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/" + second_out, "--no-plot", *bus)(env)
    finally:
        a.send_signal(signal.SIGINT)
        a.communicate(timeout=60)
    return rc, err


def two_runs_into_one_out(env: Env) -> tuple[int, str]:
    return _second_run_beside_a_first(env, "shared", "shared", [])


def two_cells_on_one_port(env: Env) -> tuple[int, str]:
    return _second_run_beside_a_first(env, "cell_a", "cell_b", UDP)


def second_plant_joins_a_run(env: Env) -> tuple[int, str]:
    """Started at the same moment, both cells pass the quiet-bus check: the log tells."""
    a = _popen("abs-testcell", ["run", LONG, "--out", "{T}/joined", "--no-plot", *UDP], env)
    _wait_for(lambda: _log_lines(env.tmp / "joined" / "run.log") > 50 or a.poll() is not None, 60, "the run's log")
    b = _popen("plant-node", ["run", "fig5_dry_slip010", "--realtime", "--quiet", *UDP], env)
    o, e = a.communicate(timeout=120)
    b.send_signal(signal.SIGTERM)
    b.communicate(timeout=30)
    return a.returncode, e + o


def _interrupted_run(env: Env, out: str, sig: int, rc: int, line: str) -> None:
    """An endless lock-step run stopped by ``sig``: exit ``rc`` and the one line ``line``, on a
    line of its own (the progress line closed before it)."""
    a = _popen("abs-testcell", ["run", ENDLESS, "--out", "{T}/" + out, "--no-plot"], env)
    _wait_for(lambda: _log_lines(env.tmp / out / "run.log") > 3000, 90, "the run's log")
    a.send_signal(sig)
    o, e = a.communicate(timeout=60)
    assert a.returncode == rc and e.rstrip().endswith("\n" + line), e[-500:]


def interrupted_run_replays_agree(env: Env) -> tuple[int, str]:
    _interrupted_run(env, "ctrlc", signal.SIGINT, 130, "error: interrupted")
    return cli("abs-node", "replay", "{T}/ctrlc/run.log", "--config", "{T}/ctrlc/abs_node.yaml", "--bit-exact")(env)


def terminated_run_replays_agree(env: Env) -> tuple[int, str]:
    _interrupted_run(env, "sigterm", signal.SIGTERM, 143, "error: terminated (SIGTERM)")
    return cli("abs-node", "replay", "{T}/sigterm/run.log", "--config", "{T}/sigterm/abs_node.yaml", "--bit-exact")(env)


def no_plot_run_leaves_no_stale_plot(env: Env) -> tuple[int, str]:
    out = env.tmp / "stale"
    out.mkdir(exist_ok=True)
    (out / "report.png").write_bytes(b"an old plot")
    rc, err = cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/stale", "--no-plot")(env)
    return rc, err + ("\nreport.png still there" if (out / "report.png").exists() else "\nreport.png gone")


def replay_two_logs_keeps_both(env: Env) -> tuple[int, str]:
    for d in ("a", "b"):
        (env.tmp / d).mkdir(exist_ok=True)
        (env.tmp / d / "run.log").write_bytes(env.log.read_bytes())
    rc, err = cli("abs-node", "replay", "{T}/a/run.log", "{T}/b/run.log", "--config", "{CFG}", "--out", "{T}/two", "--no-report")(env)
    made = sorted(p.parent.name for p in (env.tmp / "two").glob("*/replay.json"))
    return rc, err + f"\nreplays: {made}"


@dataclass
class Case:
    id: str
    run: Callable[[Env], tuple[int, str]]
    rc: int
    pattern: str


CASES = [
    # ---- runs that must not pass silently
    Case("two runs into one --out", two_runs_into_one_out, 1, r"error: --out .*shared: another run \(pid \d+\) is writing into it"),
    Case("two test cells on one bus port", two_cells_on_one_port, 1, r"error: the bus already carries traffic \(\d+ frames"),
    Case("a second plant joins a running cell", second_plant_joins_a_run, 1, r"frames of a second sender"),
    Case("authenticated lock-step runs at lock-step speed",
         cli("abs-testcell", "run", "authenticated", "--out", "{T}/auth", "--no-plot", timeout=150), 0, r"efficiency 0\.9"),
    Case("plant key differs from the controller's",
         cli("abs-testcell", "run", "{T}/wrong_key.yaml", "--out", "{T}/key", "--no-plot", timeout=150), 1,
         r"error: .*the plant rejected (\d+) of \1 valve commands \(authentication failures \1\)"),
    Case("DBC without a signal the node reads (ABS_DBC)",
         cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/o1", extra_env={"ABS_DBC": "{T}/nosig.dbc"}), 2,
         r"error: .*nosig\.dbc: message WHEEL_SPEEDS has no signal WheelSpeed_F, which \S+ (reads|sends)"),
    Case("DBC without a signal, the node alone",
         cli("abs-node", "run", "--config", "{T}/abs_nosig.yaml", "-i", "virtual"), 2,
         r"error: .*nosig\.dbc: message WHEEL_SPEEDS has no signal WheelSpeed_F, which abs-node reads"),
    Case("controller DBC with another DLC than the plant's",
         cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/o2", "--abs-config", "{T}/abs_dlc8.yaml"), 2,
         r"error: the controller's DBC .* disagree on WHEEL_SPEEDS: DLC: 8 against 6"),
    Case("fault naming no message", cli("abs-testcell", "run", "{T}/typo_fault.yaml", "--out", "{T}/o3"), 2,
         r"error: .*faults\[0\]\.message: 'WHEEL_SPEDS' is no message the plant sends"),
    Case("fault the scenario does not expect",
         cli("abs-testcell", "run", "{T}/undeclared_fault.yaml", "--out", "{T}/o4", "--no-plot"), 1,
         r"error: the controller latched a fault the scenario does not expect: WHEEL_SPEED_QUALITY at 2\.\d+ s \(expect_faults: none\)"),
    Case("the same fault, declared", cli("abs-testcell", "run", "{T}/declared_fault.yaml", "--out", "{T}/o5", "--no-plot"), 0,
         r"fault\s+WHEEL_SPEED_QUALITY at 2\.\d+ s"),
    Case("real-time deadlines missed",
         cli("abs-testcell", "run", "{T}/rt_short.yaml", "--realtime", "--out", "{T}/o6", "--no-plot", "--abs-config", "{T}/abs_tight.yaml"), 1,
         r"error: .*\d+ late controller cycles \(worst \d+ us; allowed 0: --max-late\)"),
    Case("scenario period over the controller config's", cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/o7", "--no-plot",
         "--abs-config", "{T}/abs_10ms.yaml"), 0, r"WARNING: the scenario's period_ms 5 overrides period_ms 10 of the controller config"),
    Case("a --no-plot run into a reused --out", no_plot_run_leaves_no_stale_plot, 0, r"report\.png gone"),
    Case("-i virtual for two processes", cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/o8", "-i", "virtual"), 2,
         r"error: -i virtual: python-can's virtual bus joins buses inside one process only"),
    Case("plant-node alone in lock-step", cli("plant-node", "run", "fig5_dry_slip010", "--config", "{T}/plant_short_wait.yaml", *UDP), 1,
         r"error: no controller on the bus: not one VALVE_CMD in 3 lock-step cycles"),
    Case("--sched-fifo without --realtime", cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/o9", "--sched-fifo"), 2,
         r"error: --sched-fifo: real-time options need --realtime"),
    Case("--cpu without --realtime (plant-node)", cli("plant-node", "run", "fig5_dry_slip010", "--cpu", "0"), 2,
         r"error: --cpu: real-time options need --realtime"),
    Case("--cpu without --realtime", cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/o14", "--cpu", "0"), 2,
         r"error: --cpu: real-time options need --realtime"),
    Case("--sched-fifo without --realtime (plant-node)", cli("plant-node", "run", "fig5_dry_slip010", "--sched-fifo", "20"), 2,
         r"error: --sched-fifo: real-time options need --realtime"),
    Case("--expect-fault: the fault the scenario does not declare, allowed",
         cli("abs-testcell", "run", "{T}/undeclared_fault.yaml", "--out", "{T}/o15", "--no-plot", "--expect-fault", "WHEEL_SPEED_QUALITY"), 0,
         r"fault\s+WHEEL_SPEED_QUALITY at 2\.\d+ s"),
    Case("--log-format xyz", cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/o10", "--log-format", "xyz"), 2,
         r"error: --log-format 'xyz': expected one of log, asc, blf"),
    Case("pedal release before the apply", cli("abs-testcell", "run", "{T}/early_release.yaml", "--out", "{T}/o11"), 2,
         r"error: .*pedal\.release_at_s: 1 s comes before the pedal is fully applied"),
    Case("deadline_ms longer than the period", cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/o12", "--abs-config", "{T}/abs_deadline.yaml"), 2,
         r"error: .*deadline_ms: 9 ms is longer than the period \(5 ms\)"),
    Case("a beta range and kv that violate Eq. 13 (the node refuses to start)", cli("abs-node", "run", "--config", "{T}/abs_unstable.yaml", "-i", "virtual"), 2,
         r"error: .*kv\*dt = 0\.5 is outside the stability bound of Eq\. 13b for beta up to 1\.9: 0 < kv\*dt < 0\.1053"),
    Case("YAML nested 5000 deep", cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/o13", "--abs-config", "{T}/deep.yaml"), 2,
         r"error: .*deep\.yaml: nested too deeply to be a configuration"),
    # ---- output directories
    Case("run --out is a file", cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/afile"), 2, r"error: --out .*afile: is a file, expected a directory"),
    Case("run --out under a file", cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "{T}/afile/sub"), 2, r"error: --out .*afile/sub: .*afile is a file"),
    Case("run --out unwritable", cli("abs-testcell", "run", "fig5_dry_slip010", "--out", "/proc/abs-out"), 2, r"error: --out /proc/abs-out: cannot create"),
    Case("report --out is a file", cli("abs-testcell", "report", "{LOG}", "--out", "{T}/afile"), 2, r"error: --out .*afile: is a file"),
    Case("report --out unwritable", cli("abs-testcell", "report", "{LOG}", "--out", "/proc/abs-out"), 2, r"error: --out /proc/abs-out: cannot create"),
    Case("report --out under a file", cli("abs-testcell", "report", "{LOG}", "--out", "{T}/afile/sub"), 2, r"error: --out .*afile is a file"),
    Case("compare --out under a file", cli("abs-testcell", "compare", "--out", "{T}/afile/sub", "--scenarios", "fig5_dry_slip010"), 2, r"error: --out .*afile is a file"),
    Case("compare --out is a file", cli("abs-testcell", "compare", "--out", "{T}/afile", "--scenarios", "fig5_dry_slip010"), 2, r"error: --out .*afile: is a file"),
    Case("compare --out unwritable", cli("abs-testcell", "compare", "--out", "/proc/abs-out", "--scenarios", "fig5_dry_slip010"), 2, r"error: --out /proc/abs-out: cannot create"),
    Case("replay --out is a file", cli("abs-node", "replay", "{LOG}", "--config", "{CFG}", "--out", "{T}/afile"), 2, r"error: --out .*afile: is a file"),
    Case("replay --out unwritable", cli("abs-node", "replay", "{LOG}", "--config", "{CFG}", "--out", "/proc/abs-out"), 2, r"error: --out /proc/abs-out: cannot create"),
    Case("replay --out under a file", cli("abs-node", "replay", "{LOG}", "--config", "{CFG}", "--out", "{T}/afile/sub"), 2, r"error: --out .*afile is a file"),
    # ---- replays that compared (almost) nothing
    Case("replay --map on the test cell's own log", cli("abs-node", "replay", "{LOG}", "--config", "{CFG}", "--map", "{ROOT}/tests/data/sedan_map.yaml"), 1,
         r"error: .*the controller ran no control step on the log's \d+ frames"),
    Case("replay of a time-reversed log", cli("abs-node", "replay", "{T}/reversed.log", "--config", "{CFG}"), 1,
         r"error: .*compared only 1 of \d+ commands"),
    Case("replay of a huge single-line log", cli("abs-node", "replay", "{T}/one_line.log", "--config", "{CFG}"), 1,
         r"error: .*(ran no control step|holds no frames)"),
    Case("replay of a run stopped with Ctrl-C", interrupted_run_replays_agree, 0, r"AGREE: \d+ commands, .*bit-exact yes"),
    Case("replay of a run stopped with SIGTERM", terminated_run_replays_agree, 0, r"AGREE: \d+ commands, .*bit-exact yes"),
    Case("replay of two logs of one name into one --out", replay_two_logs_keeps_both, 0, r"replays: \['a-run', 'b-run'\]"),
    Case("replay honours the config's dbc: (missing file)", cli("abs-node", "replay", "{LOG}", "--config", "{T}/abs_missing_dbc.yaml"), 2,
         r"error: .*no_such\.dbc: DBC file not found"),
    Case("replay --tolerance -1", cli("abs-node", "replay", "{LOG}", "--tolerance", "-1"), 2, r"--tolerance: expected a percentage >= 0, got -1"),
    Case("replay --tolerance nan", cli("abs-node", "replay", "{LOG}", "--tolerance", "nan"), 2, r"--tolerance: expected a percentage >= 0, got nan"),
    Case("replay --to-bus --channel-map 0=", cli("abs-node", "replay", "{LOG}", "--to-bus", "--channel-map", "0=", *UDP), 2,
         r"error: --channel-map '0=': expected LOG=BUS, both non-empty"),
    # ---- option values
    Case("monitor --interval -1", cli("abs-node", "monitor", "--interval", "-1"), 2, r"error: --interval -1: expected 0\.01 to 3600 s"),
    Case("monitor --interval 0", cli("abs-node", "monitor", "--interval", "0"), 2, r"error: --interval 0: expected 0\.01 to 3600 s"),
    Case("errsim --gap -5", cli("abs-testcell", "errsim", "BusOff", "--gap", "-5", *UDP), 2, r"error: --gap -5: expected 0 to 3600 s"),
    Case("errsim --repeat 0", cli("abs-testcell", "errsim", "BusOff", "--repeat", "0", *UDP), 2, r"error: --repeat 0: expected 1 or more"),
]


@pytest.fixture(scope="module")
def env(tmp_path_factory) -> Env:
    from abs_testcell.inproc import run_inproc

    import random

    tmp = tmp_path_factory.mktemp("bad")
    res = run_inproc("fig5_dry_slip010", tmp / "run")
    dbc = (ROOT / "dbc" / "abs_testcell.dbc").read_text()
    (tmp / "nosig.dbc").write_text(dbc.replace(" SG_ WheelSpeed_F ", " SG_ WheelSpeedF "))
    (tmp / "dlc8.dbc").write_text(dbc.replace("BO_ 256 WHEEL_SPEEDS: 6 PLANT", "BO_ 256 WHEEL_SPEEDS: 8 PLANT"))
    files = {
        "abs_nosig.yaml": f"dbc: {tmp}/nosig.dbc\n",
        "abs_dlc8.yaml": f"dbc: {tmp}/dlc8.dbc\n",
        "abs_missing_dbc.yaml": f"dbc: {tmp}/no_such.dbc\n",
        "abs_10ms.yaml": "period_ms: 10.0\n",
        "abs_deadline.yaml": "deadline_ms: 9.0\n",
        "abs_tight.yaml": "deadline_ms: 0.001\n",
        "abs_unstable.yaml": "controller: {beta_range: [0.2, 1.9], kv_dt: 0.5}\n",
        "plant_short_wait.yaml": "timing: {lockstep_wait_ms: 300}\n",
        "deep.yaml": "[" * 5000 + "]" * 5000 + "\n",
        "long.yaml": "duration_s: 30\nend: duration\npedal: {apply_at_s: 1.5, ramp_s: 0.05}\n",
        "endless.yaml": "duration_s: 600\nend: duration\npedal: {apply_at_s: 1.5, ramp_s: 0.05}\n",
        "typo_fault.yaml": "faults:\n  - {kind: counter_frozen, message: WHEEL_SPEDS, at_s: 2.0}\n",
        "undeclared_fault.yaml": "pedal: {apply_at_s: 1.5}\nfaults:\n  - {kind: wheel_quality, at_s: 2.2, duration_s: 0.1}\n",
        "declared_fault.yaml": "pedal: {apply_at_s: 1.5}\nfaults:\n  - {kind: wheel_quality, at_s: 2.2, duration_s: 0.1}\nexpect_faults: [WHEEL_SPEED_QUALITY]\n",
        "early_release.yaml": "pedal: {apply_at_s: 1.5, release_at_s: 1.0}\n",
        "rt_short.yaml": "duration_s: 2.0\nend: duration\n",
        "other.key": "00112233445566778899aabbccddeeff\n",
        "afile": "not a directory\n",
    }
    for name, text in files.items():
        (tmp / name).write_text(text)
    auth = (ROOT / "configs" / "scenarios" / "authenticated.yaml").read_text()
    (tmp / "wrong_key.yaml").write_text(
        auth.replace("plant:\n  security: {authenticate_commands: true, key_file: configs/keys/demo_cmd.key}",
                     f"plant:\n  security: {{authenticate_commands: true, key_file: {tmp}/other.key}}")
    )
    assert "other.key" in (tmp / "wrong_key.yaml").read_text()
    lines = res.log_path.read_text().splitlines(keepends=True)
    (tmp / "reversed.log").write_text("".join(reversed(lines)))
    (tmp / "one_line.log").write_text(lines[0].rstrip("\n") + " " + "ab" * 500_000 + "\n")
    port = random.Random(os.getpid() * 31 + 7).randint(40000, 60000)
    return Env(tmp, res.log_path, res.log_path.parent / "abs_node.yaml", port)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, env: Env) -> None:
    rc, out = case.run(env)
    assert "Traceback" not in out, out[-3000:]
    assert rc == case.rc, f"exit {rc}, expected {case.rc}:\n{out[-3000:]}"
    assert re.search(case.pattern, out), f"{case.pattern!r} not in:\n{out[-3000:]}"
