"""``skynet gateway --config site.toml``: the site router and link monitor;
``skynet linkmon``: a standalone link-monitor node."""

from __future__ import annotations

import argparse
import sys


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
    p.set_defaults(func=run)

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
    q.set_defaults(func=run_linkmon)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import pathlib

    from skynet.config import ConfigError, override

    from . import router

    try:
        cfg = router.load(args.config)
        mesh = cfg.mesh
        if args.listen:
            mesh = dataclasses.replace(mesh, listen=tuple(args.listen))
        ne = override(cfg.netem, mode=router.NetemMode(args.netem) if args.netem else None,
                      uplink=args.uplink)
        if args.netem_figures:
            d, j, l = args.netem_figures
            ne = dataclasses.replace(ne, delay_ms=d, jitter_ms=j, loss_pct=l)
        cfg = override(cfg, site=args.site, mesh=mesh, netem=ne,
                       linkmon=override(cfg.linkmon, rate_hz=args.rate))
    except ConfigError as exc:
        print(f"skynet gateway: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # dataclass validation of the overrides
        print(f"skynet gateway: {exc}", file=sys.stderr)
        return 2
    out = pathlib.Path(args.out) if args.out else cfg.log.dir
    from skynet.mesh import MeshError

    from .netem import NetemError
    from .service import main

    try:
        return main(cfg, out)
    except Exception as exc:  # noqa: BLE001 - sorted below: ours are reported, bugs re-raised
        return _report("skynet gateway", exc, (MeshError, NetemError, OSError))


def run_linkmon(args: argparse.Namespace) -> int:
    import asyncio
    import pathlib

    from skynet.mesh import MeshConfig, MeshError, Mode

    from .service import run_linkmon as serve

    try:
        mcfg = MeshConfig(mode=Mode(args.mode), listen=tuple(args.listen),
                          connect=tuple(args.connect))
    except ValueError as exc:
        print(f"skynet linkmon: {exc}", file=sys.stderr)
        return 2
    peers = None if args.peers is None else [p for p in args.peers.split(",") if p]
    try:
        return asyncio.run(serve(mcfg, args.site, args.me, peers, token=args.token,
                                 rate_hz=args.rate, report_s=args.report, timeout_s=args.timeout,
                                 window_s=args.window,
                                 mcap_path=pathlib.Path(args.mcap) if args.mcap else None,
                                 watch_stdin_eof=args.stdin))
    except Exception as exc:  # noqa: BLE001
        return _report("skynet linkmon", exc, (MeshError, OSError, ValueError))


def _report(prog: str, exc: BaseException, expected: tuple[type[BaseException], ...]) -> int:
    """Print expected errors (also inside a TaskGroup's ExceptionGroup) and
    return 1; re-raise anything else (a bug wants its traceback)."""
    leaves: list[BaseException] = []

    def walk(e: BaseException) -> None:
        if isinstance(e, BaseExceptionGroup):
            for sub in e.exceptions:
                walk(sub)
        else:
            leaves.append(e)

    walk(exc)
    if not all(isinstance(e, expected) for e in leaves):
        raise exc
    for e in leaves:
        print(f"{prog}: {e}", file=sys.stderr)
    return 1
