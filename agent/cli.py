"""``skynet agent --config uavN.toml``: the onboard agent of one drone."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("agent", help="run the onboard agent of one drone (systemd unit skynet-agent@N)",
                       description="The onboard agent: autopilot link, SkyNet mesh, formation keeping, "
                                   "initialisation checks, failsafes, photos, MCAP log.")
    p.add_argument("--config", required=True, help="agent TOML file (see deploy/agent-uav1.toml)")
    p.add_argument("--autopilot", metavar="URL", help="override [autopilot] url, e.g. tcp:127.0.0.1:5760")
    p.add_argument("--backend", choices=["pymavlink", "mavsdk"], help="override [autopilot] backend")
    p.add_argument("--plan", metavar="PLAN.json", help="fly this plan file instead of asking the RCU")
    p.add_argument("--autostart", action="store_true", help="take off without waiting for a command")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import pathlib

    from skynet.config import ConfigError

    from . import config as agent_config
    from .config import Backend

    try:
        cfg = agent_config.load(args.config)
    except ConfigError as exc:
        print(f"skynet agent: {exc}", file=sys.stderr)
        return 2
    ap = cfg.autopilot
    if args.autopilot:
        ap = dataclasses.replace(ap, url=args.autopilot)
    if args.backend:
        ap = dataclasses.replace(ap, backend=Backend(args.backend))
    cfg = dataclasses.replace(cfg, autopilot=ap)
    if args.plan:
        cfg = dataclasses.replace(cfg, plan_file=pathlib.Path(args.plan))
    if args.autostart:
        cfg = dataclasses.replace(cfg, flight=dataclasses.replace(cfg.flight, autostart=True))
    from .service import main

    try:
        return main(cfg)
    except (OSError, RuntimeError, ValueError) as exc:
        print(f"skynet agent uav{cfg.uav_id}: {exc}", file=sys.stderr)
        return 1
