"""A Python thread state kept on each Zenoh thread that calls us.

Zenoh calls our subscription callbacks directly on its own (Rust) threads, and each call takes
the GIL through ``PyGILState_Ensure``. On a thread Python holds no state for, that creates one,
and the matching release destroys it: per sample a new ``PyThreadState`` and its 16 KB frame
stack, mapped and unmapped again (an mmap and a munmap, and with the process on several cores a
TLB shoot-down interrupt to the others). :func:`pin`, called first thing in a callback, takes one
more ``PyGILState_Ensure`` on the thread's first call and never releases it: the thread keeps its
state for its life, and every later callback finds it and only takes the GIL.
"""

from __future__ import annotations

import ctypes
import threading

_ensure = ctypes.pythonapi.PyGILState_Ensure
_ensure.restype = ctypes.c_int
_ensure.argtypes = []
#: set on a thread once pinned. It lives in the thread's Python state, so a thread whose state was
#: not kept, or a new thread (which may reuse a dead one's ident), finds it unset and pins
_local = threading.local()
_pins = 0

__all__ = ["pin", "pinned_threads"]


def pin() -> None:
    """Keep this thread's Python state from now on (an attribute lookup after the first call)."""
    global _pins
    if not getattr(_local, "pinned", False):
        _ensure()        # with the GIL held, as in a callback: only raises the thread's count
        _local.pinned = True
        _pins += 1


def pinned_threads() -> int:
    """How many threads :func:`pin` has pinned in this process (living or ended)."""
    return _pins
