"""The mission report of a run directory (``skynet report RUN_DIR``).

:func:`load_run` (read.py) reads a run directory into a :class:`Run`;
:func:`summarise` (metrics.py) turns that into the numbers ``skynet
loopback --json`` prints; :func:`write_report` (page.py) writes
``RUN_DIR/report/index.html`` with the PNGs of plots.py beside it.
"""

from __future__ import annotations

from .metrics import obstacle_clearance, pair_distances, summarise
from .page import write_report
from .read import ReportError, Run, iter_mcap, load_run

__all__ = ["ReportError", "Run", "iter_mcap", "load_run", "obstacle_clearance", "pair_distances", "summarise",
           "write_report"]
