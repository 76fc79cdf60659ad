"""The handler of ``skynet rcu`` (its parser is rcu.cli): the config with the
command line's overrides, then the daemon; errors become exit codes."""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys

from skynet.config import ConfigError

from . import config as rcu_config
from .service import RcuError, main

#: exit codes: bad configuration or mission; a failure while running (systemd restarts the unit)
EXIT_BAD_INPUT = 2
EXIT_FAILED = 1


def run_rcu(args: argparse.Namespace) -> int:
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
        return EXIT_BAD_INPUT
    try:
        return main(cfg)
    except (RcuError, ConfigError) as exc:  # incl. a bad mission file (MissionError)
        print(f"skynet rcu: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # noqa: BLE001 - incl. an ExceptionGroup of the TaskGroup: exit 1, systemd restarts
        print(f"skynet rcu: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILED
