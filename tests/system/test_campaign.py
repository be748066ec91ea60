"""The campaign on a real Dask cluster: a scheduler and two workers started as their own
processes on localhost (the CLI a user would start on several machines)."""

from __future__ import annotations

import csv
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ..conftest import ROOT, run_py

SPEC = """description: two members, one scenario, two laws
members: [drum, rate_10]
laws: [robust, bang_bang]
seeds: [1]
constants: identified
scenarios:
  short_dry: {initial_speed_mps: 12.0, pedal: {apply_at_s: 0.5}, surfaces: {front: dry_drum, rear: dry_drum}}
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster():
    dask = str(Path(sys.executable).parent / "dask")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)]
    for _ in range(2):
        procs.append(subprocess.Popen([dask, "worker", addr, "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT))
    from distributed import Client

    try:
        end = time.monotonic() + 60
        while True:
            try:
                with Client(addr, timeout="5s") as c:
                    c.wait_for_workers(2, timeout=60)
                break
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.5)
        yield addr
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_campaign_through_a_scheduler_and_two_workers(cluster, tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC)
    out = tmp_path / "camp"
    p = run_py(["-m", "abs_testcell.cli", "campaign", str(spec), "--out", str(out), "--scheduler", cluster, "--no-plot"], timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert len(rows) == 4 and all(r["ok"] == "True" and float(r["efficiency"]) > 0.5 for r in rows), rows
    assert len({r["worker_pid"] for r in rows}) == 2  # both workers ran cells
    # every law of a member got the constants commissioning found on it
    for m in ("drum", "rate_10"):
        b3 = {r["b3_hat"] for r in rows if r["member"] == m}
        assert len(b3) == 1 and abs(float(b3.pop()) - 1.4) < 0.2
    assert (out / "constants" / "rate_10.yaml").exists()
    robust = {r["member"]: float(r["efficiency"]) for r in rows if r["law"] == "robust"}
    assert robust["drum"] > 0.95
    # resumed: nothing runs again
    q = run_py(["-m", "abs_testcell.cli", "campaign", str(spec), "--out", str(out), "--scheduler", cluster, "--no-plot"], timeout=300)
    assert q.returncode == 0 and "0 runs in" in q.stderr and "4 resumed" in q.stderr, q.stderr[-1000:]
    assert "| robust |" in (out / "summary.md").read_text()


def test_campaign_bad_inputs(tmp_path):
    p = run_py(["-m", "abs_testcell.cli", "campaign", "no_such_campaign", "--out", str(tmp_path / "x")])
    assert p.returncode == 2 and "no such campaign file" in p.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text(SPEC.replace("members: [drum, rate_10]", "members: [drum, rate_1000]"))
    p = run_py(["-m", "abs_testcell.cli", "campaign", str(bad), "--out", str(tmp_path / "x")])
    assert p.returncode == 2 and "no plant 'rate_1000' in the family" in p.stderr, p.stderr
    p = run_py(["-m", "abs_testcell.cli", "campaign", str(bad).replace("bad", "none"), "--out", str(tmp_path / "x"), "--workers", "0"])
    assert p.returncode == 2 and "--workers 0" in p.stderr
    # a subset names what the campaign has; seeds are numbers
    p = run_py(["-m", "abs_testcell.cli", "campaign", "family", "--out", str(tmp_path / "x"), "--members", "drum,rate_1000"])
    assert p.returncode == 2 and p.stderr.strip().splitlines()[-1].startswith("error: --members rate_1000: not in the campaign (it has: drum, "), p.stderr
    p = run_py(["-m", "abs_testcell.cli", "campaign", "family", "--out", str(tmp_path / "x"), "--scenarios", "peak005_mu12,dry"])
    assert p.returncode == 2 and "error: --scenarios dry: not in the campaign" in p.stderr, p.stderr
    p = run_py(["-m", "abs_testcell.cli", "campaign", "family", "--out", str(tmp_path / "x"), "--seeds", "1-x"])
    assert p.returncode == 2 and "'1-x': expected seeds as 1-20 or 1,4,7" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not (tmp_path / "x").exists()


def test_campaign_on_a_local_cluster_by_default(tmp_path):
    """Without --scheduler: a local Dask cluster of worker processes (here one), started and
    stopped by the command itself; --members, --laws and --seeds take part of the campaign,
    or other seeds."""
    spec = tmp_path / "one.yaml"
    spec.write_text(SPEC.replace("constants: identified", "constants: shipped"))
    out = tmp_path / "local"
    p = run_py(["-m", "abs_testcell.cli", "campaign", str(spec), "--out", str(out), "--workers", "1", "--no-plot",
                "--members", "drum", "--laws", "robust", "--seeds", "2"], timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "1 members x 1 scenarios x 1 laws x 1 seeds" in p.stderr, p.stderr[-2000:]
    (row,) = list(csv.DictReader(open(out / "results.csv")))
    assert (row["member"], row["law"], row["seed"]) == ("drum", "robust", "2"), row
    assert row["ok"] == "True" and float(row["efficiency"]) > 0.95, row
    assert int(row["worker_pid"]) > 0  # a worker process ran it
    # the local scheduler's INFO chatter stays out of the CLI's stderr (Dask's config sets INFO)
    assert "distributed." not in p.stderr, p.stderr[-2000:]


def test_a_stopped_campaign_keeps_the_constants_it_commissioned(tmp_path):
    """Each member's constants are written when its commissioning finishes, not when the
    campaign does: a campaign stopped (SIGTERM, as a service manager or a batch system
    stops it; Ctrl-C takes the same path, but a CI job may start its children with SIGINT
    ignored: seen, the campaign ran to its end) after commissioning, before its runs are
    all done, keeps them, and the same command resumes with them (no commissioning again)."""
    import signal

    import yaml

    spec = tmp_path / "stop.yaml"
    spec.write_text(SPEC.replace("members: [drum, rate_10]", "members: [rate_10]").replace("laws: [robust, bang_bang]", "laws: [robust]")
                    .replace("seeds: [1]", "seeds: [1, 2, 3, 4, 5, 6, 7, 8]"))
    out = tmp_path / "stopped"
    const = out / "constants" / "rate_10.yaml"
    args = [sys.executable, "-m", "abs_testcell.cli", "campaign", str(spec), "--out", str(out), "--workers", "1", "--no-plot"]
    p = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 300
        while not const.exists() and p.poll() is None and time.monotonic() < end:
            time.sleep(0.05)
        jsonl = out / "results.jsonl"
        ran = len(jsonl.read_text().splitlines()) if jsonl.exists() else 0
        assert const.exists(), "no constants written while the campaign ran"
        assert ran < 8, f"the constants came only after all {ran} runs"
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 143 and "error: terminated (SIGTERM)" in err and "Traceback" not in err, err[-2000:]
    assert len(jsonl.read_text().splitlines()) < 8  # stopped before its end
    found = yaml.safe_load(const.read_text())["controller"]
    assert abs(found["b3_hat"] - 1.4) < 0.2
    mtime = const.stat().st_mtime_ns
    q = run_py(args[1:], timeout=600)
    assert q.returncode == 0, q.stderr[-2000:]
    assert const.stat().st_mtime_ns == mtime  # read back, not commissioned again
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert len(rows) == 8 and {float(r["b3_hat"]) for r in rows} == {found["b3_hat"]}, rows


def test_the_shipped_criteria_follow_from_the_shipped_results():
    """docs/campaign/criteria.txt is what bench/campaign_criteria.py prints on the shipped
    results.csv (each row carries the constants its run used): the README's account of
    where the law misses its goals, and whose miss it is, can be checked from the repo."""
    p = run_py(["bench/campaign_criteria.py", "docs/campaign"])
    assert p.returncode == 0, p.stderr
    assert p.stdout == (ROOT / "docs/campaign/criteria.txt").read_text(), "criteria.txt differs from the script's output"


def test_the_criteria_refuse_an_incomplete_campaign(tmp_path):
    rows = (ROOT / "docs/campaign/results.csv").read_text().splitlines()
    (tmp_path / "results.csv").write_text("\n".join(rows[:-1]) + "\n")  # the last run missing
    p = run_py(["bench/campaign_criteria.py", str(tmp_path)])
    assert p.returncode == 1 and p.stderr.startswith("error: the campaign is incomplete: 1 cells lack runs"), p.stderr
    assert not p.stdout


def test_no_law_beats_the_bound_a_mu_rise_puts_on_the_heavy_wheel():
    """bench/campaign_criteria.rise_bound: after the wet-to-dry jump the heavy wheel's valve
    needs about 70 ms of full apply from 24 to 150 bar, inside a window of about a second,
    so no law reaches 0.97 there; on the drum the ramp ends before the window opens. Every
    law's shipped efficiency in the cell stays below the bound (one above it would say
    the estimate is wrong)."""
    import importlib.util

    spec_ = importlib.util.spec_from_file_location("campaign_criteria", ROOT / "bench/campaign_criteria.py")
    cc = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(cc)
    from abs_testcell.campaign import load_spec

    fam, _ = load_spec("family")
    sc = fam.scenarios["jump_wet_dry"]
    bound = cc.rise_bound(cc.plant("wheel_heavy"), sc)
    assert bound is not None and 0.95 < bound < 0.97, bound
    assert cc.rise_bound(cc.plant("drum"), sc) is None
    assert cc.rise_bound(cc.plant("wheel_heavy"), fam.scenarios["jump_dry_wet"]) is None  # a drop, not a rise
    rows = [r for r in csv.DictReader(open(ROOT / "docs/campaign/results.csv"))
            if r["member"] == "wheel_heavy" and r["scenario"] == "jump_wet_dry"]
    assert len(rows) == 12 and max(float(r["efficiency"]) for r in rows) < bound


def test_the_entry_of_a_sharp_peak_locks_the_slow_solenoid_s_wheel_under_any_reacting_law():
    """bench/campaign_criteria.entry_lock: on the 0.05 peak under the 200 bar pedal, the
    plant braked by an oracle that releases at full duty the period the true slip reaches
    the peak still locks the front wheel behind the 20 ms solenoid (not on the drum's
    6 ms one); one that knew the peak and released at 0.8 of it would not. Every law's
    shipped runs in the cell had a lock begin before the oracle's wheel had its grip back,
    and the robust law's only lock is that one, so the criteria put it to the actuator."""
    import importlib.util

    spec_ = importlib.util.spec_from_file_location("campaign_criteria", ROOT / "bench/campaign_criteria.py")
    cc = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(cc)
    from abs_testcell.campaign import load_spec

    fam, _ = load_spec("family")
    sc = fam.scenarios["peak005_mu12"]
    lag20 = cc.plant("lag_20")
    entry = cc.entry_lock(lag20, sc)
    assert entry is not None and entry[0] == 1 and 14.0 < entry[1] < 17.0, entry
    assert cc.entry_lock(lag20, sc, share=0.8) is None
    assert cc.entry_lock(cc.plant("drum"), sc) is None
    assert cc.entry_lock(lag20, fam.scenarios["peak010_mu06"]) is None
    rows = [r for r in csv.DictReader(open(ROOT / "docs/campaign/results.csv")) if r["member"] == "lag_20" and r["scenario"] == "peak005_mu12"]
    assert len(rows) == 12 and min(float(r["lock_speed_max_mps"]) for r in rows) >= entry[1]
    robust = [r for r in rows if r["law"] == "robust"]
    down = cc.down_speed(lag20, sc)
    assert all(float(r["lock_speed_max_mps"]) > down and cc.lock_explained(
        {"lock_events_active": float(r["lock_events_active"]), "lock_speed_max_mps": float(r["lock_speed_max_mps"])}, down, entry) for r in robust)
    assert not cc.lock_explained({"lock_events_active": 2, "lock_speed_max_mps": 16.0}, down, entry)  # one more than the entry's


def test_a_campaign_resumes_only_its_own_runs(tmp_path):
    """campaign.json: an --out whose runs came from other code, other controller overrides
    or another definition of a scenario is refused with one line (its rows would be
    another campaign's figures); more seeds extend it."""
    import json

    spec = tmp_path / "one.yaml"
    base = (SPEC.replace("members: [drum, rate_10]", "members: [drum]").replace("laws: [robust, bang_bang]", "laws: [robust]")
            .replace("constants: identified", "constants: shipped"))
    spec.write_text(base)
    out = tmp_path / "camp"
    args = ["-m", "abs_testcell.cli", "campaign", str(spec), "--out", str(out), "--workers", "1", "--no-plot"]
    p = run_py(args, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    man = json.loads((out / "campaign.json").read_text())
    assert set(man) == {"code", "controller", "constants", "scenarios"} and set(man["scenarios"]) == {"short_dry"}
    # another definition of the same scenario
    spec.write_text(base.replace("initial_speed_mps: 12.0", "initial_speed_mps: 14.0"))
    q = run_py(args)
    assert q.returncode == 2 and q.stderr.strip().splitlines()[-1] == (
        f"error: --out {out}: holds runs of another campaign: scenario short_dry differs; give a new --out"), q.stderr
    # more seeds: the finished run is resumed, the new one runs
    spec.write_text(base.replace("seeds: [1]", "seeds: [1, 2]"))
    q = run_py(args, timeout=600)
    assert q.returncode == 0 and "1 runs in" in q.stderr and "1 resumed" in q.stderr, q.stderr[-1000:]
    assert len((out / "results.jsonl").read_text().splitlines()) == 2
    # other code (as a checkout at another commit would have)
    (out / "campaign.json").write_text(json.dumps({**man, "code": "0" * 16}))
    q = run_py(args)
    assert q.returncode == 2 and "holds runs of another campaign: the code or data changed since" in q.stderr, q.stderr
    assert "Traceback" not in q.stderr
    # runs without a manifest (an older version's): nothing to check them against
    (out / "campaign.json").unlink()
    q = run_py(args)
    assert q.returncode == 2 and "no campaign.json (an older version's campaign)" in q.stderr, q.stderr
    assert len((out / "results.jsonl").read_text().splitlines()) == 2  # nothing lost
