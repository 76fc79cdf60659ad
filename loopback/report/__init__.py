"""The mission report of a run directory (``skynet report RUN_DIR``).

:func:`load_run` (read.py) reads a run directory into a :class:`Run`;
:func:`summarise` (metrics.py) turns that into the numbers ``skynet
loopback --json`` prints, the formation's among them judged on the
simulation's truth (:func:`flight_metrics`, the pure math in flight.py);
:func:`write_report` (page.py) writes ``RUN_DIR/report/index.html`` with
the PNGs of plots.py beside it.
"""

from __future__ import annotations

from .flight import FlightMetrics
from .metrics import flight_metrics, obstacle_clearance, pair_distances, summarise
from .page import write_report
from .read import ReportError, Run, iter_mcap, load_run

__all__ = ["FlightMetrics", "ReportError", "Run", "flight_metrics", "iter_mcap", "load_run", "obstacle_clearance",
           "pair_distances", "summarise", "write_report"]
