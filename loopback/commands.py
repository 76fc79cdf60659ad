"""The handlers of ``skynet loopback`` and ``skynet report`` (their parsers are in loopback/cli.py)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import pathlib
import sys
import time

from skynet.config import ConfigError

from .report import ReportError, summarise, write_report
from .run import fly


def run_loopback(args: argparse.Namespace) -> int:
    """Fly, then write ``summary.json`` and the report. 0 only when the
    mission completed, every captured photo was received and no separation
    or clearance limit was broken; 1 otherwise; 2 for bad input."""
    out = pathlib.Path(args.out or f"runs/{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}")
    out.mkdir(parents=True, exist_ok=True)
    try:
        summary = asyncio.run(fly(args, out))
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"skynet loopback: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"skynet loopback: {exc}", file=sys.stderr)
        summary = {"completed": False, "error": str(exc)}
    except KeyboardInterrupt:  # a second Ctrl-C while fly() was stopping its children
        print("skynet loopback: interrupted", file=sys.stderr)
        summary = {"completed": False, "error": "interrupted"}
    with contextlib.suppress(Exception):
        summary.update(summarise(out))
    if not args.no_report:
        try:
            summary["report"] = str(write_report(out))
        except Exception as exc:  # noqa: BLE001 - the flight's data is safe; say what failed
            print(f"skynet loopback: report failed: {exc}", file=sys.stderr)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    ok = (summary.get("completed") and summary.get("photos_received") == summary.get("photos_captured")
          and summary.get("separation_ok", True) and summary.get("clearance_ok", True))
    if args.json:
        print(json.dumps(summary, default=str))
    else:
        print(f"{'completed' if summary.get('completed') else 'NOT completed'}; report: "
              f"{summary.get('report', '-')}; summary: {out / 'summary.json'}")
    return 0 if ok else 1


def run_report(args: argparse.Namespace) -> int:
    """Write RUN_DIR's report; 2 when RUN_DIR is not a directory."""
    run_dir = pathlib.Path(args.run_dir)
    try:
        index = write_report(run_dir, out_dir=pathlib.Path(args.out) if args.out else None,
                             mission_file=pathlib.Path(args.mission) if args.mission else None)
    except ReportError as exc:
        print(f"skynet report: {exc}", file=sys.stderr)
        return 2
    print(f"report: {index}")
    if args.json:
        print(json.dumps(summarise(run_dir), indent=1))
    return 0
