"""``skynet rcu``: the RCU daemon's parser (the handler is rcu.commands.run_rcu)."""

from __future__ import annotations

import argparse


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
    p.set_defaults(func="rcu.commands:run_rcu")
