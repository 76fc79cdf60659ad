"""``skynet view``: the live operator node (parser only; the handler is view.commands:run).

    skynet view --config view.toml
    skynet view --mission MISSION.toml --connect tcp/127.0.0.1:7447 [--listen [HOST:]PORT]
                [--foxglove [HOST:]PORT] [--site SITE] [--zenoh-config FILE] [--log-dir DIR]
"""

from __future__ import annotations

import argparse

DESCRIPTION = """\
A node of the site's mesh in the gcs role: a web page (default http://127.0.0.1:8080/)
with the site drawn from the mission, every drone live (heading, trail, slot), a status
table, the phase timeline, detections and hold / resume / land / abort buttons; and a
Foxglove live connection (default ws://127.0.0.1:8765: /uavN/fix, /uavN/tf, /scene).
On a loopback address the page is open to this machine; on any other it needs the
token printed at start (URL ?token=...). Commands always need the token (the page
carries it); each is logged with the client's address to stderr and view.mcap.
Prints 'view ready URL foxglove ws://HOST:PORT' when both servers listen."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="the live operator view: web page, Foxglove live connection, commands",
                       description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", metavar="VIEW.toml", help="view config (see view/config.py)")
    p.add_argument("--site", help="site name (default: the mission's)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint of the site gateway, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--mission", metavar="MISSION.toml", help="draw this mission's site; fetch its plan")
    p.add_argument("--listen", metavar="[HOST:]PORT", help="the web page (default 127.0.0.1:8080)")
    p.add_argument("--foxglove", metavar="[HOST:]PORT", help="the Foxglove live connection (default 127.0.0.1:8765)")
    p.add_argument("--zenoh-config", metavar="FILE", help="the gcs role's secure Zenoh config (skynet.secure)")
    p.add_argument("--log-dir", metavar="DIR", help="write DIR/view.mcap")
    p.add_argument("--rate", type=float, metavar="HZ", help="updates per second (default 10)")
    p.set_defaults(func="view.commands:run")
