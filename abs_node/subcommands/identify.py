"""abs-node identify: the rig's constants from a commissioning run's log.

Record a commissioning run (the controller with ``controller.law: commission``; on the
test cell ``abs-testcell run commissioning --out D``), then ``abs-node identify
D/run.log``: it prints, per wheel, b3 = 1/Jw, the actuator's torque rate at full duty
over the pressure range, the command-to-pressure delay and the tyre's peak slip, and
writes (``--out``) the controller config fragment with ``b3_hat``, ``ga_hat``,
``beta_range`` and each wheel's target slip. The brake gain (N m/bar) and the rolling
radius are taken from the controller config (``--config``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

from abs_common.cli import subcommand
from abs_common.dbc import load_contract
from abs_common.errors import UserError
from abs_common.logs import read_log

from ..config import load_abs
from ..identify import IdentifyError, fragment, identify, table


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(sub, "identify", help="estimate the rig's constants from a commissioning run's log",
                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="the commissioning run's log (any python-can format)")
    p.add_argument("--config", help="controller YAML with the rig's brake gains and radii (default: the shipped one)")
    p.add_argument("--out", help="write the controller config fragment (YAML) here")
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    cfg = load_abs(args.config)
    contract = load_contract(cfg.dbc)
    data = read_log(args.log, contract)
    try:
        found = identify(data, cfg, contract)
    except IdentifyError as exc:
        raise UserError(f"{args.log}: {exc}", 1) from None
    print(table(found))
    frag = fragment(found, cfg)
    text = yaml.safe_dump(frag, sort_keys=False)
    print("controller config fragment:\n" + "\n".join("  " + ln for ln in text.splitlines()))
    if args.out:
        Path(args.out).write_text(f"# abs-node identify {args.log}\n" + text, encoding="utf-8")
    missing = [k for k in ("b3_hat", "ga_hat_nm_per_ms") if k not in frag["controller"]]
    if missing:
        print(f"error: {args.log}: could not identify {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0
