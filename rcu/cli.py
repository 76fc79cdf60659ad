"""``skynet rcu``: the RCU daemon."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rcu", help="run the RCU daemon: plan service, photo intake, defect detection",
                       description="The remote computational unit: serves the plan on "
                                   "skynet/{site}/plan/{mission}, stores photos from "
                                   "skynet/{site}/uav/*/photo/* durably, detects defects and "
                                   "publishes them on skynet/{site}/rcu/detection/{uav}/{seq}.")
    p.add_argument("--config", required=True, help="RCU TOML file (see deploy/etc/rcu.toml)")
    p.add_argument("--mission", metavar="MISSION.toml", help="plan this mission at start (mission_file)")
    p.add_argument("--plan", metavar="PLAN.json", help="serve this plan instead of planning (plan_file)")
    p.add_argument("--store", metavar="DIR", help="state directory: photos, index, plan, log (store)")
    p.add_argument("--connect", metavar="ENDPOINT", action="append",
                   help="gateway endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; replaces [mesh] connect)")
    p.add_argument("--log-dir", metavar="DIR", help="where rcu.mcap goes (log_dir; default: the store)")
    p.set_defaults(func=run_rcu)



def run_rcu(args: argparse.Namespace) -> int:
    import dataclasses
    import pathlib

    from skynet.config import ConfigError

    from . import config as rcu_config

    try:
        cfg = rcu_config.load(args.config)
        if args.mission:
            cfg = dataclasses.replace(cfg, mission_file=pathlib.Path(args.mission))
        if args.plan:
            cfg = dataclasses.replace(cfg, plan_file=pathlib.Path(args.plan))
        if args.store:
            cfg = dataclasses.replace(cfg, store=pathlib.Path(args.store))
        if args.connect:
            cfg = dataclasses.replace(cfg, mesh=dataclasses.replace(cfg.mesh, connect=tuple(args.connect)))
        if args.log_dir:
            cfg = dataclasses.replace(cfg, log_dir=pathlib.Path(args.log_dir))
    except (ConfigError, ValueError) as exc:
        print(f"skynet rcu: {exc}", file=sys.stderr)
        return 2
    from .service import RcuError, main

    try:
        return main(cfg)
    except (RcuError, ConfigError) as exc:  # incl. a bad mission file (MissionError)
        print(f"skynet rcu: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - incl. an ExceptionGroup of the TaskGroup: exit 1, systemd restarts
        print(f"skynet rcu: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
