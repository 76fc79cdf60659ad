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
_get_ident = threading.get_ident
_pinned: set[int] = set()

__all__ = ["pin", "pinned_threads"]


def pin() -> None:
    """Keep this thread's Python state from now on (a set lookup after the first call)."""
    ident = _get_ident()
    if ident not in _pinned:
        _ensure()        # with the GIL held, as in a callback: only raises the thread's count
        _pinned.add(ident)


def pinned_threads() -> int:
    """How many threads :func:`pin` has pinned."""
    return len(_pinned)
