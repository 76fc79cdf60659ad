"""A child process that ends with the launcher that started it.

A launcher (``skynet loopback``, a test harness) sets ``SKYNET_PARENT_PID``
to its own pid in each child's environment. The child then asks Linux to
send it SIGTERM when that parent dies (prctl PR_SET_PDEATHSIG), so that a
launcher killed with SIGKILL, or crashing, leaves no vehicle, agent or
router running on its ports; SIGTERM lets the child shut down as usual
(logs closed, queues on disk). Outside Linux, or without the variable, this
does nothing.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

#: the environment variable a launcher sets to its pid
PARENT_PID_ENV = "SKYNET_PARENT_PID"
#: prctl(2) option: the signal the kernel sends this process when its parent thread exits
PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """SIGTERM this process when the launcher named in ``SKYNET_PARENT_PID`` dies;
    exits at once (status 143) if that launcher is already gone."""
    want = os.environ.pop(PARENT_PID_ENV, "")  # this process's own children are not the launcher's
    if not want.isdigit() or not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
        return  # not permitted here: the launcher's own shutdown still stops this process
    if os.getppid() != int(want):  # the parent died before the prctl took effect
        sys.exit(128 + signal.SIGTERM)
