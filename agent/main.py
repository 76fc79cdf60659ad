"""The handler of ``skynet agent``: load the config, apply the command-line
overrides, set up logging and run the agent until it is stopped."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import pathlib
import sys

from skynet.config import ConfigError
from skynet.plan import Plan, PlanError

from . import config as agent_config
from .camera_companion import library_problem
from .config import AgentConfig, Backend
from .service import Agent, run_agent

#: exit codes: a bad config file or a refused plan (retrying would not help), and an agent that
#: failed to start or fly
EXIT_CONFIG = 2
EXIT_PLAN_REFUSED = 2
EXIT_FAILED = 1


def configure(args: argparse.Namespace) -> AgentConfig:
    """The agent config of ``--config``, with the command line's overrides."""
    cfg = agent_config.load(args.config)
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
    if cfg.plan_file is not None:
        check_plan_file(cfg.plan_file, cfg.uav_id)
    problem = library_problem(cfg.camera)
    if problem is not None:          # a camera this install cannot drive: bad input, before anything starts
        raise ConfigError(str(args.config), "camera.source", problem)
    return cfg


def check_plan_file(path: pathlib.Path, uav_id: int) -> None:
    """A plan file that is missing, does not parse, or has no plan for this UAV is bad input
    (a ConfigError naming the file), found before anything starts."""
    try:
        Plan.from_json(pathlib.Path(path).read_text()).uav(uav_id)
    except FileNotFoundError:
        raise ConfigError(str(path), "plan_file", "file not found") from None
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise ConfigError(str(path), "plan_file", f"not a usable plan: {exc}") from None


def main(cfg: AgentConfig) -> int:
    logging.basicConfig(level=getattr(logging, cfg.log.level.upper(), logging.INFO), stream=sys.stderr,
                        format=f"%(asctime)s uav{cfg.uav_id} %(name)s %(levelname)s %(message)s")
    return run_agent(Agent(cfg))


def run(args: argparse.Namespace) -> int:
    try:
        cfg = configure(args)
    except ConfigError as exc:
        print(f"skynet agent: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    try:
        return main(cfg)
    except PlanError as exc:
        print(f"skynet agent uav{cfg.uav_id}: plan refused: {exc}", file=sys.stderr)
        return EXIT_PLAN_REFUSED
    except (OSError, RuntimeError, ValueError) as exc:
        print(f"skynet agent uav{cfg.uav_id}: {exc}", file=sys.stderr)
        return EXIT_FAILED
