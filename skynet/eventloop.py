"""One way every SkyNet process runs its asyncio main: on uvloop when it is installed
(skynet[fast]: its loop costs less CPU per wake-up, which counts on a small board and
for ten simulated vehicles on one machine), else on asyncio's own loop."""

from __future__ import annotations

import asyncio
from collections.abc import Coroutine
from typing import Any, TypeVar

try:
    import uvloop
except ImportError:
    uvloop = None

T = TypeVar("T")

__all__ = ["run"]


def run(main: Coroutine[Any, Any, T]) -> T:
    """Run ``main`` to its end on a new event loop (uvloop if installed)."""
    if uvloop is not None:
        return uvloop.run(main)
    return asyncio.run(main)
