"""One way every SkyNet process runs its asyncio main: on uvloop when it is installed
(skynet[fast]: its loop costs less CPU per wake-up, which counts on a small board and
for ten simulated vehicles on one machine), else on asyncio's own loop.

Before the loop starts, what the process has built so far (modules, configuration, plan)
is moved out of the cyclic collector's sight (``gc.freeze``), so that its full collections
no longer walk it, and young collections are made rarer: a control loop allocates many
short-lived objects, which reference counting frees without the collector.
"""

from __future__ import annotations

import asyncio
import gc
from collections.abc import Coroutine
from typing import Any, TypeVar

try:
    import uvloop
except ImportError:
    uvloop = None

T = TypeVar("T")

#: container allocations between young collections (CPython's default 700)
GC_YOUNG_THRESHOLD = 20_000

__all__ = ["run"]


def run(main: Coroutine[Any, Any, T]) -> T:
    """Run ``main`` to its end on a new event loop (uvloop if installed)."""
    gc.collect()
    gc.freeze()
    _, older, oldest = gc.get_threshold()
    gc.set_threshold(GC_YOUNG_THRESHOLD, older, oldest)
    if uvloop is not None:
        return uvloop.run(main)
    return asyncio.run(main)
