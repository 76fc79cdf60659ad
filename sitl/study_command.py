"""The handler of ``skynet attitude-study`` (parser: :mod:`sitl.cli`): run the study of thesis section
3.6, print a table or JSON, write the plots."""

from __future__ import annotations

import argparse
import json
import math

from sitl.study import format_table, run_study
from sitl.study_plot import plot_study


def _finite_or_none(o):
    """JSON has no infinity: a response that never settles has settling_s null."""
    if isinstance(o, dict):
        return {k: _finite_or_none(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_finite_or_none(v) for v in o]
    return None if isinstance(o, float) and not math.isfinite(o) else o


def run_attitude_study(args: argparse.Namespace) -> int:
    """``skynet attitude-study``: returns the exit code."""
    result, traces = run_study()
    paths = [] if args.no_plots else plot_study(traces, args.out)
    if args.json:
        print(json.dumps(_finite_or_none(result)))
    else:
        print(format_table(result))
        for p in paths:
            print(f"wrote {p}")
    return 0
