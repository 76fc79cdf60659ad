"""One way every SkyNet process runs its asyncio main: on uvloop when it is installed
(skynet[fast]: its loop costs less CPU per wake-up, which counts on a small board and
for ten simulated vehicles on one machine), else on asyncio's own loop.

Before the loop starts, what the process has built so far (modules, configuration, plan)
is moved out of the cyclic collector's sight (``gc.freeze``), so that its full collections
no longer walk it, and young collections are made rarer: a control loop allocates many
short-lived objects, which reference counting frees without the collector.

Buffers of :data:`MMAP_THRESHOLD_BYTES` or more are given their own mapping, returned to the
system when freed (glibc's M_MMAP_THRESHOLD, set fixed): a photo read, decoded and sent leaves
no copy resident. glibc's own threshold rises to the largest buffer freed so far (up to 32 MB),
after which such buffers come from the heap, which keeps the memory: an agent retrying a 4.5 MB
photo while the RCU is away then held 25 MB more than one without photos.
"""

from __future__ import annotations

import asyncio
import ctypes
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

#: buffers this large or larger get a mapping of their own (bytes): far above the control loop's
#: objects, far below a photo (hundreds of kB to several MB)
MMAP_THRESHOLD_BYTES = 256 * 1024
#: mallopt's parameter number for it (glibc malloc.h)
M_MMAP_THRESHOLD = -3

__all__ = ["run", "unmap_big_buffers"]


def unmap_big_buffers() -> bool:
    """Set the C allocator's mmap threshold to MMAP_THRESHOLD_BYTES; whether it took (False off glibc)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES))


def run(main: Coroutine[Any, Any, T]) -> T:
    """Run ``main`` to its end on a new event loop (uvloop if installed)."""
    unmap_big_buffers()
    gc.collect()
    gc.freeze()
    _, older, oldest = gc.get_threshold()
    gc.set_threshold(GC_YOUNG_THRESHOLD, older, oldest)
    if uvloop is not None:
        return uvloop.run(main)
    return asyncio.run(main)
