"""abs-testcell campaign: every law on every member of the plant family, on Dask."""

from __future__ import annotations

import argparse
import sys

from abs_common.cli import output_dir, subcommand
from abs_common.errors import UserError, sigterm_as_interrupt


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "campaign", help="a robustness campaign: laws x plant family x seeds, on a Dask cluster")
    p.add_argument("spec", nargs="?", default="family", help="campaign YAML, or its name among the shipped ones (family, quick)")
    p.add_argument("--out", required=True, help="output directory (results.jsonl, results.csv, summary.md, heatmap.png, campaign.json); an existing one is resumed, if its runs are of the same campaign (code, controller overrides and scenarios unchanged)")
    p.add_argument("--workers", type=int, help="worker processes of the local cluster (default: one per CPU)")
    p.add_argument("--scheduler", metavar="ADDR", help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (its workers need abs-testcell installed)")
    p.add_argument("--members", type=_names, help="only these of the campaign's members (comma-separated)")
    p.add_argument("--scenarios", type=_names, help="only these of its scenarios")
    p.add_argument("--laws", type=_names, help="only these of its laws")
    p.add_argument("--seeds", type=_seeds, help="these seeds instead of the campaign's: 1-20, or 1,4,7")
    p.add_argument("--no-plot", action="store_true")
    p.set_defaults(func=_do)


def _names(text: str) -> list[str]:
    names = [x.strip() for x in text.split(",") if x.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"{text!r}: expected names separated by commas")
    return names


def _seeds(text: str) -> list[int]:
    """1-20 or 1,4,7 (or both: 1-3,10)."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            seeds += list(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected seeds as 1-20 or 1,4,7") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"{text!r}: expected distinct seeds as 1-20 or 1,4,7")
    return seeds


def _do(args: argparse.Namespace) -> int:
    from ..campaign import load_spec, run_campaign, subset  # Dask and the plant: only when a campaign runs

    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: expected 1 or more")
    if args.workers and args.scheduler:
        raise UserError("--workers and --scheduler: the workers of an existing cluster are its own")
    spec, path = load_spec(args.spec)
    spec = subset(spec, args.members, args.scenarios, args.laws, args.seeds)
    out = output_dir(args.out)
    print(f"abs-testcell campaign {path.name}: {len(spec.members)} members x {len(spec.scenarios)} scenarios x "
          f"{len(spec.laws)} laws x {len(spec.seeds)} seeds -> {out}", file=sys.stderr)
    # SIGTERM stops it like Ctrl-C: the local cluster is closed, what finished is kept (143)
    sigterm_as_interrupt()
    res = run_campaign(spec, out, scheduler=args.scheduler, workers=args.workers, progress=sys.stderr, plots=not args.no_plot)
    errors = [r for r in res.rows if r.get("error")]
    print(f"{res.ran} runs in {res.wall_s:.0f} s ({res.ran / res.wall_s if res.wall_s > 0 and res.ran else 0:.2f} runs/s"
          f"{f' on {res.workers} workers' if res.workers else ''}), {res.resumed} resumed; {out}/summary.md", file=sys.stderr)
    print((out / "summary.md").read_text(encoding="utf-8"))
    if errors:
        print(f"error: {len(errors)} runs failed, e.g. {errors[0]['member']}/{errors[0]['scenario']}/{errors[0]['law']}: {errors[0]['error']}", file=sys.stderr)
        return 1
    return 0
