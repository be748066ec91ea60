"""A robustness campaign: every law on every member of the plant family, at scale.

The cells are the product of the spec's family members, scenarios, laws and seeds; each
is one in-process lock-step run (the same frames as on a bus), reported from its own
log. Every law of a member gets the same constants: by default those that commissioning
finds on that member (``abs-node identify`` on a ``commissioning`` run, once per member),
so the campaign measures the laws, not how well the shipped constants happen to fit.

The runs are tasks of a Dask cluster (``dask.distributed``): a local cluster of worker
processes by default, or an existing one (``scheduler="tcp://host:port"``). Results go to
``results.jsonl`` as each run finishes, so a campaign that stops is resumed by running it
again (finished cells are not rerun). ``campaign.json`` records what the runs' figures
follow from: a digest of the product's code and data (the packages' sources, the DBC, the
plant family and the shipped configs), of the controller overrides and of each scenario.
A resume with any of them changed is refused, since the old rows would be another
campaign's figures (more members, laws, seeds or scenarios extend it). ``results.csv`` holds one row per run with every
metric, ``summary.md`` the tables, ``heatmap.png`` the efficiency by member and scenario,
one panel per law.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import itertools
import json
import logging
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import yaml

from abs_common import config as cfgmod
from abs_common.config import ConfigError
from abs_common.dbc import data_dir
from abs_common.errors import UserError
from abs_common.logs import read_log
from abs_node.config import CONTROL_LAWS

COLUMNS = (
    "member", "scenario", "law", "seed", "ok", "efficiency", "efficiency_full", "stopped", "stopping_distance_m",
    "slip_rms_error", "lock_events", "lock_events_active", "lock_events_failsafe", "lock_speed_max_mps", "duty_saturated_share", "duty_saturated_max", "duty_tv_per_s",
    "pressure_tv_bar_per_s", "estimate_max_error_mps", "estimate_exit_error_mps", "estimate_exit_relative_error",
    "exit_speed_mps", "fault", "fault_time_s", "degraded_episodes", "kv_dt", "b3_hat", "ga_hat_nm_per_ms", "beta_lo", "beta_hi",
    "cycles", "wall_s", "worker_pid", "error",
)


@dataclass(frozen=True)
class CampaignSpec:
    description: str = ""
    members: tuple[str, ...] = cfgmod.field((), doc="plant family members (configs/plants/)")
    scenarios: dict[str, dict[str, Any]] = cfgmod.field(default_factory=dict, doc="name -> scenario (as a scenario file's keys)")
    laws: tuple[str, ...] = ("robust", "bang_bang", "rule_based", "smc")
    seeds: tuple[int, ...] = (1, 2, 3)
    constants: str = cfgmod.field("identified", doc="identified: each member's commissioning constants; shipped: the controller config's")
    controller: dict[str, Any] = cfgmod.field(default_factory=dict, doc="controller overrides for every run")
    rate_axis: tuple[str, ...] = cfgmod.field((), doc="members on the heatmaps' actuator axis, in order")

    def __post_init__(self) -> None:
        for law in self.laws:
            if law not in CONTROL_LAWS:
                raise ValueError(f"laws: {law!r} is no control law (one of: {', '.join(CONTROL_LAWS)})")
        if self.constants not in ("identified", "shipped"):
            raise ValueError("constants: identified or shipped")


def campaigns_dir() -> Path:
    return data_dir("configs") / "campaigns"


def load_spec(name_or_path: str) -> tuple[CampaignSpec, Path]:
    p = Path(name_or_path)
    if not p.exists():
        cand = campaigns_dir() / (name_or_path if name_or_path.endswith(".yaml") else f"{name_or_path}.yaml")
        if not cand.exists():
            known = ", ".join(sorted(x.stem for x in campaigns_dir().glob("*.yaml")))
            raise ConfigError(f"{name_or_path}: no such campaign file (known: {known})")
        p = cand
    spec = cfgmod.load(CampaignSpec, p)
    from plant_node.config import plant_preset

    for m in spec.members:
        plant_preset(m)  # a one-line error for a member that is not in the family
    return spec, p


def subset(spec: CampaignSpec, members: list[str] | None = None, scenarios: list[str] | None = None,
           laws: list[str] | None = None, seeds: list[int] | None = None) -> CampaignSpec:
    """The campaign on part of its members, scenarios and laws, or on other seeds (a wider
    sample of one cell: ``--seeds 1-20``). A name the spec does not have is an error."""
    def pick(kind: str, names: list[str] | None, have: tuple[str, ...] | list[str]) -> tuple[str, ...]:
        if names is None:
            return tuple(have)
        unknown = [n for n in names if n not in have]
        if unknown:
            raise UserError(f"--{kind} {','.join(unknown)}: not in the campaign (it has: {', '.join(have)})")
        return tuple(names)

    m = pick("members", members, spec.members)
    keep = pick("scenarios", scenarios, list(spec.scenarios))
    return dataclasses.replace(spec, members=m, scenarios={k: spec.scenarios[k] for k in keep}, laws=pick("laws", laws, spec.laws),
                               seeds=tuple(seeds) if seeds is not None else spec.seeds, rate_axis=tuple(x for x in spec.rate_axis if x in m))


@dataclass(frozen=True)
class Cell:
    member: str
    scenario: str
    law: str
    seed: int

    @property
    def key(self) -> str:
        return f"{self.member}/{self.scenario}/{self.law}/{self.seed}"


def _nan_if_none(v: float | None) -> float:
    """A cell without runs is blank in a heatmap; a mean of 0.0 (no run stopped) is not."""
    return float("nan") if v is None else v


def cells(spec: CampaignSpec) -> list[Cell]:
    return [Cell(m, s, law, seed) for m, s, law, seed in itertools.product(spec.members, spec.scenarios, spec.laws, spec.seeds)]


# ---------------------------------------------------------------- the tasks (run on workers)


def commission(member: str, controller: dict[str, Any]) -> dict[str, Any]:
    """The controller constants commissioning finds on ``member`` (a config fragment)."""
    from abs_node.config import AbsConfig
    from abs_node.identify import fragment, identify

    from .inproc import run_inproc

    sc = cfgmod.read_yaml(data_dir("configs") / "scenarios" / "commissioning.yaml")
    sc["plant_preset"] = member
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "commissioning.yaml"
        path.write_text(yaml.safe_dump(sc), encoding="utf-8")
        res = run_inproc(str(path), Path(tmp) / "run", abs_overrides=controller)
        cfg = cfgmod.build(AbsConfig, cfgmod.read_yaml(Path(tmp) / "run" / "abs_node.yaml"), "commissioning")
        frag = fragment(identify(read_log(res.log_path, res.node.contract), cfg, res.node.contract), cfg)
    # the target slip is the law's choice for the surface, not the rig's: keep the config's
    for wheel in ("front", "rear"):
        frag.get(wheel, {}).pop("target_slip", None)
    return frag


def run_cell(cell: dict[str, Any], scenario: dict[str, Any], controller: dict[str, Any]) -> dict[str, Any]:
    """One run of the campaign; never raises (an exception is a row with its error)."""
    from . import report
    from .compare import summarise
    from .inproc import run_inproc

    row: dict[str, Any] = {**cell, "ok": False}
    t0 = time.perf_counter()
    tmp = tempfile.mkdtemp(prefix="campaign-")
    try:
        sc = dict(scenario)
        sc["plant_preset"] = cell["member"]
        sc["seed"] = int(cell["seed"])
        path = Path(tmp) / "scenario.yaml"
        path.write_text(yaml.safe_dump(sc), encoding="utf-8")
        res = run_inproc(str(path), Path(tmp) / "run", law=cell["law"], abs_overrides=controller)
        data = read_log(res.log_path, res.node.contract)
        m = report.compute(data, res.node.contract)
        s = summarise(m)
        sats = [w.get("duty_saturated_share") for w in m.get("wheels", {}).values() if w.get("duty_saturated_share") is not None]
        run = m.get("run", {})
        c = res.node.cfg.controller
        row.update(
            ok=True,
            efficiency=s["efficiency"],
            efficiency_full=s["efficiency_full"],
            stopped=run.get("stopped"),
            stopping_distance_m=run.get("stopping_distance_m"),
            slip_rms_error=s["slip_rms_error"],
            lock_events=s["lock_events"],
            duty_saturated_share=float(np.mean(sats)) if sats else None,
            duty_tv_per_s=s["duty_tv_per_s"],
            pressure_tv_bar_per_s=s["pressure_tv_bar_per_s"],
            estimate_max_error_mps=(m.get("speed_estimate") or {}).get("max_abs_error_mps"),
            estimate_exit_error_mps=(m.get("speed_estimate") or {}).get("exit_error_mps"),
            estimate_exit_relative_error=(m.get("speed_estimate") or {}).get("exit_relative_error"),
            exit_speed_mps=(m.get("speed_estimate") or {}).get("exit_speed_mps"),
            duty_saturated_max=float(np.max(sats)) if sats else None,
            lock_events_active=sum(int(w.get("lock_events_active") or 0) for w in m.get("wheels", {}).values()),
            lock_events_failsafe=sum(int(w.get("lock_events_failsafe") or 0) for w in m.get("wheels", {}).values()),
            lock_speed_max_mps=max((w["lock_speed_max_mps"] for w in m.get("wheels", {}).values() if w.get("lock_speed_max_mps") is not None), default=None),
            degraded_episodes=(m.get("degraded") or {}).get("episodes", 0),
            fault=(m.get("fault") or {}).get("code"),
            fault_time_s=(m.get("fault") or {}).get("time_s"),
            kv_dt=res.node.kv_dt,
            b3_hat=c.b3_hat,
            ga_hat_nm_per_ms=c.ga_hat_nm_per_ms,
            beta_lo=c.beta_range[0],
            beta_hi=c.beta_range[1],
            cycles=res.cycles,
        )
    except Exception as exc:  # noqa: BLE001 - a finding of the campaign, kept in its row
        row["error"] = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"[:300]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    row["worker_pid"] = os.getpid()
    return row


# ---------------------------------------------------------------- the driver


@dataclass
class CampaignResult:
    rows: list[dict[str, Any]] = field(default_factory=list)
    resumed: int = 0
    ran: int = 0
    wall_s: float = 0.0
    workers: int = 0


MANIFEST = "campaign.json"


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def code_digest() -> str:
    """A digest of what a run's figures follow from besides its spec: the Python sources of
    the product's packages, the DBC, the plant family, the shipped plant and controller
    configs and the commissioning scenario."""
    import abs_common
    import abs_node
    import abs_testcell
    import plant_node

    h = hashlib.sha256()
    files: list[tuple[str, Path]] = []
    for pkg in (abs_common, abs_node, plant_node, abs_testcell):
        root = Path(pkg.__file__).parent
        files += [(f"{root.name}/{f.relative_to(root).as_posix()}", f) for f in sorted(root.rglob("*.py"))]
    cfg = data_dir("configs")
    for rel in ["plant.yaml", "abs_node.yaml", "scenarios/commissioning.yaml"] + sorted(
        f.relative_to(cfg).as_posix() for f in (cfg / "plants").glob("*.yaml")
    ):
        files.append((f"configs/{rel}", cfg / rel))
    files += [(f"dbc/{f.name}", f) for f in sorted(data_dir("dbc").glob("*.dbc"))]
    for name, f in files:
        h.update(name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def fingerprint(spec: CampaignSpec) -> dict[str, Any]:
    """What ``campaign.json`` records of a campaign (see the module's doc)."""
    return {
        "code": code_digest(),
        "controller": _digest(spec.controller),
        "constants": spec.constants,
        "scenarios": {name: _digest(sc) for name, sc in spec.scenarios.items()},
    }


def check_resume(out: Path, spec: CampaignSpec, resumable: bool) -> dict[str, Any]:
    """The manifest to write for this campaign in ``out``; a UserError where ``out`` holds
    runs or constants (``resumable``) of a campaign that differs from this one."""
    fp = fingerprint(spec)
    path = out / MANIFEST
    if not path.exists():
        if resumable:
            raise UserError(f"--out {out}: holds runs or constants but no {MANIFEST} (an older version's campaign): "
                            "they cannot be checked against this one; give a new --out")
        return fp
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
        old_sc = dict(old["scenarios"])
        old_code, old_ctl, old_const = old["code"], old["controller"], old["constants"]
    except (ValueError, KeyError, TypeError):
        raise UserError(f"--out {out}: {MANIFEST} is unreadable; give a new --out") from None
    if resumable:
        why = []
        if old_code != fp["code"]:
            why.append("the code or data changed since (the controller's, the plant's, the DBC or the shipped configs)")
        if old_ctl != fp["controller"]:
            why.append("its controller overrides differ")
        if old_const != fp["constants"]:
            why.append(f"its constants were {old_const}, now {fp['constants']}")
        changed = sorted(n for n, d in fp["scenarios"].items() if n in old_sc and old_sc[n] != d)
        if changed:
            why.append(f"scenario {', '.join(changed)} differs")
        if why:
            raise UserError(f"--out {out}: holds runs of another campaign: {'; '.join(why)}; give a new --out")
    return {**fp, "scenarios": {**(old_sc if resumable else {}), **fp["scenarios"]}}


def _load_done(path: Path) -> dict[str, dict[str, Any]]:
    done: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return done
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue  # a line cut short when a run stopped: that cell runs again
        done[f"{row['member']}/{row['scenario']}/{row['law']}/{row['seed']}"] = row
    return done


def _client(scheduler: str | None, workers: int | None):  # noqa: ANN202 - dask's Client
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise UserError("campaign: Dask is not installed (pip install 'abs-testcell[campaign]')") from None
    if scheduler:
        try:
            return Client(scheduler, timeout="20s")
        except OSError as exc:
            raise UserError(f"--scheduler {scheduler}: cannot connect: {exc}", 1) from None
    n = workers or os.cpu_count() or 1
    # Dask's config sets its loggers to INFO: the local scheduler's start-up and connection
    # chatter (about 40 lines a campaign) reached the CLI's handler; it follows the CLI's
    # level (-v) instead
    logging.getLogger("distributed").setLevel(logging.getLogger().getEffectiveLevel())
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
    return Client(cluster)


def run_campaign(
    spec: CampaignSpec,
    out_dir: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: TextIO | None = None,
    plots: bool = True,
) -> CampaignResult:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jsonl = out / "results.jsonl"
    done = _load_done(jsonl)
    const_dir = out / "constants"
    manifest = check_resume(out, spec, bool(done) or (const_dir.is_dir() and any(const_dir.glob("*.yaml"))))
    tmp = out / f"{MANIFEST}.tmp"
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    tmp.replace(out / MANIFEST)
    todo = [c for c in cells(spec) if c.key not in done]
    res = CampaignResult(resumed=sum(1 for c in cells(spec) if c.key in done))
    t0 = time.perf_counter()
    if todo:
        client = _client(scheduler, workers)
        try:
            res.workers = len(client.scheduler_info().get("workers", {}))
            _run_todo(client, spec, out, todo, jsonl, done, res, progress)
        finally:
            client.close()
            cluster = getattr(client, "cluster", None)
            if cluster is not None and not scheduler:
                cluster.close()
    res.wall_s = time.perf_counter() - t0
    keys = {c.key for c in cells(spec)}
    res.rows = [done[k] for k in sorted(done) if k in keys]
    write_outputs(spec, out, res.rows, plots)
    return res


def _run_todo(client, spec, out, todo, jsonl, done, res, progress) -> None:  # noqa: ANN001, PLR0913
    from dask.distributed import as_completed

    const_dir = out / "constants"
    const_dir.mkdir(exist_ok=True)
    constants: dict[str, Any] = {}
    for member in dict.fromkeys(c.member for c in todo):
        f = const_dir / f"{member}.yaml"
        if spec.constants == "shipped":
            constants[member] = {}
        elif f.exists():
            constants[member] = cfgmod.read_yaml(f) or {}
        else:
            constants[member] = client.submit(commission, member, spec.controller, key=f"commission-{member}", pure=False)
    futures = []
    for c in todo:
        ctl = constants[c.member]
        over = ctl if not isinstance(ctl, dict) else cfgmod.deep_merge(spec.controller, ctl)
        if not isinstance(ctl, dict):  # a commissioning future: merged on the worker
            fut = client.submit(_run_with_constants, c.__dict__, spec.scenarios[c.scenario], spec.controller, ctl, pure=False)
        else:
            fut = client.submit(run_cell, c.__dict__, spec.scenarios[c.scenario], over, pure=False)
        futures.append(fut)
    n_all = len(todo) + len(done)
    tty = progress is not None and getattr(progress, "isatty", lambda: False)()
    step = max(1, len(todo) // 20)
    t0 = time.perf_counter()
    # each member's constants are written as soon as its commissioning finishes, so a
    # campaign stopped halfway keeps them (a resumed one reads them back)
    commissioning = {fut.key: member for member, fut in constants.items() if not isinstance(fut, dict)}
    with open(jsonl, "a", encoding="utf-8") as fh:
        for fut in as_completed(futures + [constants[m] for m in commissioning.values()]):
            if fut.key in commissioning:
                _write_constants(const_dir / f"{commissioning[fut.key]}.yaml", fut.result())
                continue
            row = fut.result()
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            done[f"{row['member']}/{row['scenario']}/{row['law']}/{row['seed']}"] = row
            res.ran += 1
            if progress is not None:
                rate = res.ran / max(1e-6, time.perf_counter() - t0)
                left = (len(todo) - res.ran) / rate if rate > 0 else math.inf
                bar = "#" * int(30 * len(done) / n_all)
                line = f"  [{bar:<30}] {len(done)}/{n_all} runs ({res.resumed} resumed), {rate:.1f} runs/s, {left / 60:.1f} min left "
                if tty:
                    progress.write("\r" + line)
                elif res.ran == len(todo) or res.ran % step == 0:  # a file or a pipe: a line every 5 %
                    progress.write(line.rstrip() + "\n")
                progress.flush()
    if progress is not None and tty:
        progress.write("\n")


def _write_constants(path: Path, constants: dict[str, Any]) -> None:
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(yaml.safe_dump(constants, sort_keys=False), encoding="utf-8")
    tmp.replace(path)  # whole or absent: a stop mid-write leaves no half file to resume from


def _run_with_constants(cell: dict[str, Any], scenario: dict[str, Any], controller: dict[str, Any], constants: dict[str, Any]) -> dict[str, Any]:
    return run_cell(cell, scenario, cfgmod.deep_merge(controller, constants))


# ---------------------------------------------------------------- outputs


def _mean(vals: list[Any]) -> float | None:
    v = [float(x) for x in vals if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return float(np.mean(v)) if v else None


def _fmt(x: Any, f: str = "{:.3f}") -> str:
    return "-" if x is None else f.format(x)


def write_outputs(spec: CampaignSpec, out: Path, rows: list[dict[str, Any]], plots: bool = True) -> None:
    with open(out / "results.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(COLUMNS), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in COLUMNS})
    (out / "summary.md").write_text(summary(spec, rows), encoding="utf-8")
    if plots and rows:
        from . import report

        if report.have_matplotlib(out / "heatmap.png"):
            heatmaps(spec, rows, out)


def _eff(r: dict[str, Any], key: str = "efficiency") -> float | None:
    """A run's efficiency; a run that never stopped within its scenario's duration counts 0
    (its distance grows without bound), so that a mean never hides it."""
    v = r.get(key)
    if v is None and r.get("ok") and r.get("stopped") is False:
        return 0.0
    return v


def _cell_mean(rows, law, member, scenario, key="efficiency"):  # noqa: ANN001
    return _mean([_eff(r, key) for r in rows if r["law"] == law and r["member"] == member and r["scenario"] == scenario])


def summary(spec: CampaignSpec, rows: list[dict[str, Any]]) -> str:
    laws = [law for law in spec.laws if any(r["law"] == law for r in rows)]
    lines = [f"# Campaign: {spec.description or 'the plant family'}", "",
             f"{len(rows)} runs: {len(spec.members)} members x {len(spec.scenarios)} scenarios x {len(spec.laws)} laws x {len(spec.seeds)} seeds; "
             f"constants: {spec.constants}. Efficiency: the oracle over the achieved distance, 0.8 v0 to 0.1 v0 (mean over scenarios and seeds; "
             "a run that did not stop within its duration counts 0).", ""]
    lines.append("| law | efficiency | full stop | slip RMS | saturated share | locks/run | faults | no stop | errors |")
    lines.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for law in laws:
        rr = [r for r in rows if r["law"] == law]
        lines.append(
            f"| {law} | {_fmt(_mean([_eff(r) for r in rr]))} | {_fmt(_mean([_eff(r, 'efficiency_full') for r in rr]))} | "
            f"{_fmt(_mean([r.get('slip_rms_error') for r in rr]), '{:.4f}')} | {_fmt(_mean([r.get('duty_saturated_share') for r in rr]), '{:.2f}')} | "
            f"{_fmt(_mean([r.get('lock_events') for r in rr]), '{:.2f}')} | {sum(1 for r in rr if r.get('fault'))} | "
            f"{sum(1 for r in rr if r.get('ok') and r.get('stopped') is False)} | {sum(1 for r in rr if r.get('error'))} |"
        )
    lines += ["", "Efficiency per member (mean over scenarios and seeds):", ""]
    lines.append("| member | " + " | ".join(laws) + " | best |")
    lines.append("|---|" + "---:|" * (len(laws) + 1))
    for m in spec.members:
        vals = [_mean([_eff(r) for r in rows if r["law"] == law and r["member"] == m]) for law in laws]
        best = laws[int(np.nanargmax([v if v is not None else np.nan for v in vals]))] if any(v is not None for v in vals) else "-"
        lines.append(f"| {m} | " + " | ".join(_fmt(v) for v in vals) + f" | {best} |")
    lines += ["", "Efficiency per scenario (mean over members and seeds):", ""]
    lines.append("| scenario | " + " | ".join(laws) + " |")
    lines.append("|---|" + "---:|" * len(laws))
    for s in spec.scenarios:
        vals = [_mean([_eff(r) for r in rows if r["law"] == law and r["scenario"] == s]) for law in laws]
        lines.append(f"| {s} | " + " | ".join(_fmt(v) for v in vals) + " |")
    faults: dict[str, int] = {}
    for r in rows:
        if r.get("fault"):
            faults[f"{r['member']}: {r['fault']}"] = faults.get(f"{r['member']}: {r['fault']}", 0) + 1
    if faults:
        lines += ["", "Faults latched (member: code, runs):", ""]
        lines += [f"- {k}: {v}" for k, v in sorted(faults.items(), key=lambda kv: -kv[1])]
    return "\n".join(lines) + "\n"


def heatmaps(spec: CampaignSpec, rows: list[dict[str, Any]], out: Path) -> None:
    """Efficiency by actuator (the rate axis) x scenario, one panel per law."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axis = [m for m in (spec.rate_axis or spec.members) if any(r["member"] == m for r in rows)]
    scen = list(spec.scenarios)
    laws = [law for law in spec.laws if any(r["law"] == law for r in rows)]
    if not axis or not laws:
        return
    fig, axes = plt.subplots(1, len(laws), figsize=(3.2 * len(laws) + 1.5, 0.45 * len(axis) + 2.2), squeeze=False)
    for ax, law in zip(axes[0], laws):
        grid = np.array([[_nan_if_none(_cell_mean(rows, law, m, s)) for s in scen] for m in axis])
        im = ax.imshow(grid, vmin=0.5, vmax=1.0, cmap="RdYlGn", aspect="auto")
        ax.set_title(law, fontsize=10)
        ax.set_xticks(range(len(scen)), scen, rotation=60, ha="right", fontsize=7)
        ax.set_yticks(range(len(axis)), axis if ax is axes[0][0] else [""] * len(axis), fontsize=7)
        for i in range(len(axis)):
            for j in range(len(scen)):
                if not np.isnan(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=6)
    fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="braking efficiency")
    fig.suptitle("Efficiency by plant and scenario (0.8-0.1 v0 window; mean over seeds)", fontsize=10)
    fig.savefig(out / "heatmap.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
