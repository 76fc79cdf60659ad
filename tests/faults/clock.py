"""The wall-clock step of the fault suite: tests/faults/clockshim.c, built with
gcc into the run directory and preloaded into one process (LD_PRELOAD), shifts
its CLOCK_REALTIME, gettimeofday() and time() by the seconds written in an
offset file (re-read at most once per second); the monotonic clocks are
untouched. Nothing is installed at test time: without gcc the scenario is
Unavailable.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys

SOURCE = pathlib.Path(__file__).with_name("clockshim.c")
OFFSET_ENV = "SKYNET_CLOCK_OFFSET_FILE"
#: The shim re-reads its offset file at most this often (clockshim.c REREAD_NS), s
REREAD_S = 1.0
#: The self-check's step, s: far larger than the two probes' start-up time apart
CHECK_STEP_S = 100_000.0
#: The self-check allows this much between the two probes' readings (two Python start-ups), s
CHECK_SLACK_S = 30.0
BUILD_TIMEOUT_S = 60.0


class ShimUnavailable(RuntimeError):
    """The shim cannot be built or does not shift the clock here (the reason says why)."""


def build(out_dir: pathlib.Path) -> pathlib.Path:
    """Compile clockshim.c into ``out_dir``/clockshim.so and check that it shifts Python's
    time.time() and leaves time.monotonic() alone; the library's path."""
    gcc = shutil.which("gcc")
    if gcc is None:
        raise ShimUnavailable("no gcc to build tests/faults/clockshim.c")
    out_dir.mkdir(parents=True, exist_ok=True)
    so = out_dir / "clockshim.so"
    r = subprocess.run([gcc, "-shared", "-fPIC", "-O2", "-o", str(so), str(SOURCE), "-ldl"],
                       capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    if r.returncode != 0:
        raise ShimUnavailable(f"gcc failed on {SOURCE.name}: {r.stderr.strip()[:300]}")
    off = out_dir / "clockshim.check"
    off.write_text(f"{CHECK_STEP_S}\n")
    code = "import time; print(time.time(), time.monotonic())"
    env = dict(os.environ, LD_PRELOAD=str(so), **{OFFSET_ENV: str(off)})
    try:
        a = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=30)
        b = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
        (wa, ma), (wb, mb) = map(float, a.stdout.split()), map(float, b.stdout.split())
    except (ValueError, subprocess.SubprocessError, OSError) as exc:
        raise ShimUnavailable(f"the shim's self-check failed: {exc}") from None
    if abs((wa - wb) - CHECK_STEP_S) > CHECK_SLACK_S:
        raise ShimUnavailable(f"the shim did not shift time.time() ({wa - wb:.0f} s, wanted {CHECK_STEP_S:.0f})")
    if abs(ma - mb) > CHECK_SLACK_S:
        raise ShimUnavailable("the shim shifted the monotonic clock too")
    return so


def env_for(so: pathlib.Path, offset_file: pathlib.Path) -> dict[str, str]:
    """The environment that preloads the shim with its offset in ``offset_file``."""
    return {"LD_PRELOAD": str(so), OFFSET_ENV: str(offset_file)}
