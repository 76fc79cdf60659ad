"""The handlers of ``skynet gateway`` and ``skynet linkmon`` (their parsers
are gateway.cli): the config with the command line's overrides, then the
service; errors become exit codes."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import pathlib
import sys

from skynet.config import ConfigError, override
from skynet.mesh import MeshConfig, MeshError, Mode

from . import router
from .netem import NetemError
from .probe_node import run_linkmon as serve_linkmon
from .service import main

#: exit codes: a failure while running; bad configuration or arguments
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


def run(args: argparse.Namespace) -> int:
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
        return EXIT_BAD_INPUT
    except ValueError as exc:  # dataclass validation of the overrides
        print(f"skynet gateway: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = pathlib.Path(args.out) if args.out else cfg.log.dir
    try:
        return main(cfg, out)
    except Exception as exc:  # noqa: BLE001 - sorted below: ours are reported, bugs re-raised
        return _report("skynet gateway", exc, (MeshError, NetemError, OSError))


def run_linkmon(args: argparse.Namespace) -> int:
    try:
        mcfg = MeshConfig(mode=Mode(args.mode), listen=tuple(args.listen),
                          connect=tuple(args.connect), allow_insecure=args.allow_insecure)
    except ValueError as exc:
        print(f"skynet linkmon: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    peers = None if args.peers is None else [p for p in args.peers.split(",") if p]
    try:
        return asyncio.run(serve_linkmon(mcfg, args.site, args.me, peers, token=args.token,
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
    return EXIT_FAILED
