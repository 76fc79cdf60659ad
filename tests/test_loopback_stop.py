"""Stopping `skynet loopback` mid-run leaves nothing running.

The loopback starts a gateway, an RCU, a SITL and an agent per UAV as child
processes. A user who presses Ctrl-C, a CI runner or systemd that sends
SIGTERM, or an OOM kill (SIGKILL, which no handler sees) must not leave
vehicles and routers holding ports and CPU. SIGTERM is handled: every child
is stopped and the summary is written. SIGKILL is not catchable: each child
asked Linux to SIGTERM it when its launcher dies (skynet/parent.py).
The processes are found from /proc, not from what the loopback says.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: every child is up once the loopback says this (then it commands the take-off)
ALL_UP = "all agents up"
#: seconds to get 2 UAVs' processes up on a loaded machine (the RCU plans the mission first)
START_TIMEOUT_S = 240.0
#: seconds for every child to stop: each has 60 s (loopback/processes.py STOP_TIMEOUT_S) and
#: they stop one after another, but each closes its logs and links in well under 10 s
STOP_TIMEOUT_S = 90.0

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def _descendants(pid: int) -> set[int]:
    """The pids whose parent chain reaches ``pid`` (from /proc/*/stat)."""
    parent: dict[int, int] = {}
    for d in pathlib.Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            parent[int(d.name)] = int(stat.rpartition(")")[2].split()[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - found
        found |= frontier
    return found


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for p in pids:
        try:
            state = pathlib.Path(f"/proc/{p}/stat").read_text().rpartition(")")[2].split()[0]
        except OSError:
            continue
        if state != "Z":  # a zombie has exited; only its parent's reaping is left
            alive.add(p)
    return alive


def _start(out: pathlib.Path) -> tuple[subprocess.Popen, set[int]]:
    proc = subprocess.Popen([sys.executable, "-m", "skynet", "loopback", "--uavs", "2", "--speedup", "2",
                             "--out", str(out), "--no-report", "--timeout", "600"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    t0, lines = time.monotonic(), []
    for line in proc.stdout:
        lines.append(line)
        if ALL_UP in line:
            break
        assert time.monotonic() - t0 < START_TIMEOUT_S, "".join(lines[-30:])
    else:
        pytest.fail("the loopback exited before its processes were up:\n" + "".join(lines[-30:]))
    children = _descendants(proc.pid)
    # gateway, rcu, 2 SITLs, 2 agents (python -m skynet each)
    assert len(children) >= 6, children
    return proc, children


def _wait_gone(pids: set[int], timeout: float) -> set[int]:
    t0 = time.monotonic()
    while _alive(pids) and time.monotonic() - t0 < timeout:
        time.sleep(0.5)
    return _alive(pids)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_a_stopped_loopback_leaves_no_process(tmp_path, sig):
    out = tmp_path / "run"
    proc, children = _start(out)
    try:
        os.kill(proc.pid, sig)
        # the loopback exits (SIGKILL at once; SIGTERM once it has stopped its children)
        proc.communicate(timeout=STOP_TIMEOUT_S)
        left = _wait_gone(children, STOP_TIMEOUT_S)
        assert not left, f"still running after {sig.name}: {left}"
        if sig == signal.SIGTERM:
            summary = json.loads((out / "summary.json").read_text())
            assert summary["completed"] is False and summary["error"] == "stopped by a signal", summary
            # each child was stopped, not abandoned: an exit code for every one
            assert len(summary["exit_codes"]) >= 6 and None not in summary["exit_codes"].values(), summary
    finally:
        for p in _alive(children | {proc.pid}):
            os.kill(p, signal.SIGKILL)
