"""``skynet loopback`` (the whole system on one machine) and ``skynet report RUN_DIR`` (the mission report)."""

from __future__ import annotations

import argparse
import sys

from . import launcher


def register(sub: argparse._SubParsersAction) -> None:
    launcher.register(sub)
    r = sub.add_parser("report", help="write the mission report (HTML + PNG) of a run directory",
                       description="Reads RUN_DIR/{plan,logs,rcu,world} and writes RUN_DIR/report/index.html "
                                   "with PNG plots; opens from the file system.")
    r.add_argument("run_dir", metavar="RUN_DIR")
    r.add_argument("--mission", metavar="MISSION.toml",
                   help="mission file for obstacles and r_Q (default: RUN_DIR/plan/mission.toml or the store's)")
    r.add_argument("--out", metavar="DIR", help="output directory (default RUN_DIR/report)")
    r.add_argument("--json", action="store_true", help="also print summarise(RUN_DIR) as JSON")
    r.set_defaults(func=run_report)


def run_report(args: argparse.Namespace) -> int:
    import json
    import pathlib

    from .report import ReportError, summarise, write_report

    run_dir = pathlib.Path(args.run_dir)
    try:
        index = write_report(run_dir, out_dir=pathlib.Path(args.out) if args.out else None,
                             mission_file=pathlib.Path(args.mission) if args.mission else None)
    except ReportError as exc:
        print(f"skynet report: {exc}", file=sys.stderr)
        return 2
    print(f"report: {index}")
    if args.json:
        print(json.dumps(summarise(run_dir), indent=1))
    return 0
