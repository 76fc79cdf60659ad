"""``skynet agent --config uavN.toml``: the onboard agent of one drone (parsers only;
the handler is agent.main:run)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("agent", help="run the onboard agent of one drone (systemd unit skynet-agent@N)",
                       description="The onboard agent: autopilot link, SkyNet mesh, formation keeping, "
                                   "initialisation checks, failsafes, photos, MCAP log.")
    p.add_argument("--config", required=True, help="agent TOML file (see deploy/agent-uav1.toml)")
    p.add_argument("--autopilot", metavar="URL", help="override [autopilot] url, e.g. tcp:127.0.0.1:5760")
    p.add_argument("--backend", choices=["pymavlink", "mavsdk"], help="override [autopilot] backend")
    p.add_argument("--plan", metavar="PLAN.json", help="fly this plan file instead of asking the RCU")
    p.add_argument("--autostart", action="store_true", help="take off without waiting for a command")
    p.set_defaults(func="agent.main:run")
