"""The handler of ``skynet view`` (its parser is in view/cli.py)."""

from __future__ import annotations

import argparse
import sys

from skynet.config import ConfigError
from skynet.mesh import MeshOpenError

from .config import from_args
from .service import run as run_view


def run(args: argparse.Namespace) -> int:
    """0 after SIGTERM/SIGINT; 2 for a bad config; 1 when the mesh or a port cannot be opened."""
    try:
        cfg = from_args(args)
    except (ConfigError, ValueError) as exc:
        print(f"skynet view: {exc}", file=sys.stderr)
        return 2
    try:
        return run_view(cfg)
    except (MeshOpenError, OSError, RuntimeError) as exc:
        print(f"skynet view: {exc}", file=sys.stderr)
        return 1
