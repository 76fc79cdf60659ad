"""``skynet gateway --config site.toml``: the site router and link monitor;
``skynet linkmon``: a standalone link-monitor node. Parsers only; the
handlers are in gateway.commands."""

from __future__ import annotations

import argparse


def _netem_figures(text: str) -> tuple[float, float, float]:
    """``DELAY[,JITTER[,LOSS]]`` (ms, ms, %)."""
    parts = text.split(",")
    if not 1 <= len(parts) <= 3:
        raise argparse.ArgumentTypeError("expected DELAY_MS[,JITTER_MS[,LOSS_PCT]]")
    try:
        vals = [float(p) for p in parts] + [0.0] * (3 - len(parts))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected numbers") from None
    return vals[0], vals[1], vals[2]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "gateway", help="run the site gateway: Zenoh router and link monitor (skynet-gateway unit)",
        description="The site gateway: the Zenoh router the drones and the RCU connect to, a link "
                    "monitor (delay = RTT/2, jitter, loss of every link, cf. thesis Fig. 4.10) and "
                    "the MCAP log of every link report. Prints 'gateway ready ENDPOINT...' when "
                    "listening.")
    p.add_argument("--config", required=True, help="gateway TOML file (see deploy/etc/site.toml)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="router endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; replaces [mesh] listen)")
    p.add_argument("--out", metavar="DIR", help="directory of gateway.mcap (default: [log] dir)")
    p.add_argument("--site", help="override the site name")
    p.add_argument("--rate", type=float, metavar="HZ", help="override [linkmon] rate_hz")
    p.add_argument("--netem", choices=["off", "relay", "netns", "auto"],
                   help="override [netem] mode: emulate the 4G uplink to the RCU")
    p.add_argument("--netem-figures", type=_netem_figures, metavar="DELAY[,JITTER[,LOSS]]",
                   help="one-way delay ms, jitter ms, loss %% of the emulated uplink")
    p.add_argument("--uplink", metavar="HOST:PORT", help="override [netem] uplink")
    p.set_defaults(func="gateway.commands:run")

    q = sub.add_parser(
        "linkmon", help="run a link-monitor node (probe and answer probes on a site's mesh)",
        description="A standalone link monitor: answers probes addressed to --me and probes "
                    "--peers (or every live node of the site), printing one 'report {json}' line "
                    "per link report.")
    q.add_argument("--site", required=True)
    q.add_argument("--me", required=True, help="node name: uav1, rcu, gateway, ...")
    q.add_argument("--mode", choices=["peer", "client"], default="peer")
    q.add_argument("--connect", action="append", default=[], metavar="ENDPOINT")
    q.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    q.add_argument("--peers", metavar="A,B,...",
                   help="names to probe; '' answers only; default: every live node of the site")
    q.add_argument("--token", metavar="ROLE/ID", help="declare skynet/SITE/alive/ROLE/ID, e.g. uav/1")
    q.add_argument("--rate", type=float, default=2.0, metavar="HZ")
    q.add_argument("--report", type=float, default=2.0, metavar="S", help="report period")
    q.add_argument("--timeout", type=float, default=1.0, metavar="S", help="probe timeout")
    q.add_argument("--window", type=float, default=10.0, metavar="S", help="statistics window")
    q.add_argument("--mcap", metavar="FILE")
    q.add_argument("--stdin", action="store_true", help="exit when stdin closes")
    q.add_argument("--allow-insecure", action="store_true",
                   help="accept plain tcp/ endpoints off loopback (an emulated link; warns every minute)")
    q.set_defaults(func="gateway.commands:run_linkmon")
