"""Shared test helpers: free ports and subprocesses that report on stdout.

* ``free_port`` -> an int, ``free_ports(n)`` -> n distinct ints: TCP ports
  that were free a moment ago on 127.0.0.1 (bind port 0, read it back).
* ``spawn(*argv, env=None)`` -> :class:`Proc`, a child process whose stdout
  lines are collected by a reader thread; ``proc.wait_line(prefix, timeout)``
  (sync) or ``await proc.await_line(prefix, timeout)`` (async) returns the
  first line starting with ``prefix``. Every spawned process is killed at
  the end of the test.
"""

from __future__ import annotations

import asyncio
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from hypothesis import HealthCheck, settings as hypothesis_settings

from skynet.ports import free_ports as get_free_ports

# Property tests: CI runs a fixed (derandomized) example set, so that a run is
# reproducible and a red CI names a real regression; counterexamples found
# while exploring are pinned with @example. HYPOTHESIS_PROFILE=explore draws
# new examples on every run (do that when touching the math).
# Health checks judge how fast examples are generated, not what the test finds;
# on a loaded 2-core CI machine they fail at random, so CI does not run them.
_SLOW_GENERATION = [HealthCheck.filter_too_much, HealthCheck.too_slow, HealthCheck.data_too_large]
hypothesis_settings.register_profile("ci", derandomize=True, suppress_health_check=_SLOW_GENERATION)
hypothesis_settings.register_profile("explore", derandomize=False)
hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

TESTS = Path(__file__).resolve().parent
PROCS = TESTS / "_procs"


class Proc:
    """A child process; stdout is read line by line by a daemon thread."""

    def __init__(self, argv: list[str], env: dict[str, str] | None = None,
                 cwd: str | None = None) -> None:
        full_env = dict(os.environ)
        full_env.setdefault("PYTHONUNBUFFERED", "1")
        if env:
            full_env.update(env)
        self.argv = argv
        self.popen = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            env=full_env, cwd=cwd, text=True, bufsize=1)
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        self._err: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=self._read_err, daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            self._q.put(line)
        self._q.put(None)

    def _read_err(self) -> None:
        assert self.popen.stderr is not None
        for line in self.popen.stderr:
            self._err.append(line)

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def stderr(self) -> str:
        return "".join(self._err[-50:])

    def wait_line(self, prefix: str, timeout: float = 30.0) -> str:
        """The next stdout line starting with ``prefix``; AssertionError with
        the child's stderr on timeout or exit."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                line = self._q.get(timeout=max(left, 0.0))
            except queue.Empty:
                raise AssertionError(
                    f"{self.argv[1:]}: no line {prefix!r} within {timeout} s; stderr:\n"
                    f"{self.stderr}") from None
            if line is None:
                self._q.put(None)
                self.popen.wait(5)
                raise AssertionError(
                    f"{self.argv[1:]}: exited ({self.popen.returncode}) before {prefix!r}; "
                    f"stderr:\n{self.stderr}")
            if line.startswith(prefix):
                return line

    async def await_line(self, prefix: str, timeout: float = 30.0) -> str:
        return await asyncio.to_thread(self.wait_line, prefix, timeout)

    def send(self, line: str) -> None:
        assert self.popen.stdin is not None
        self.popen.stdin.write(line + "\n")
        self.popen.stdin.flush()

    def close_stdin(self) -> None:
        if self.popen.stdin is not None and not self.popen.stdin.closed:
            try:
                self.popen.stdin.close()
            except OSError:
                pass

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            os.kill(self.popen.pid, sig)

    def stop(self, timeout: float = 10.0) -> int | None:
        """Close stdin, wait, then terminate, then kill."""
        self.close_stdin()
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
        self.popen.terminate()
        try:
            return self.popen.wait(5)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            return self.popen.wait(5)

    def kill(self) -> None:
        """SIGKILL and reap."""
        if self.popen.poll() is None:
            try:
                os.kill(self.popen.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.popen.wait(10)


@pytest.fixture
def free_port() -> int:
    return get_free_ports(1)[0]


@pytest.fixture
def free_ports() -> Callable[[int], list[int]]:
    return get_free_ports


@pytest.fixture
def spawn() -> Iterator[Callable[..., Proc]]:
    """Factory: ``spawn(*argv, env=None)``; a first argument ending in
    ``.py`` is run with this interpreter."""
    procs: list[Proc] = []

    def _spawn(*argv: str, env: dict[str, str] | None = None, cwd: str | None = None) -> Proc:
        args = [str(a) for a in argv]
        if args and args[0].endswith(".py"):
            args = [sys.executable, *args]
        p = Proc(args, env=env, cwd=cwd)
        procs.append(p)
        return p

    yield _spawn
    for p in procs:
        if p.popen.poll() is None:
            p.signal(signal.SIGCONT)
            p.kill()


@pytest.fixture(scope="session")
def ch6_flight(tmp_path_factory) -> dict:
    """One `skynet loopback` flight of the default mission (bridge-ch6, 3 UAVs, --speedup 2),
    shared by the tests that judge it (tests/test_loopback.py: the summary; tests/test_mcap_foxglove.py:
    its logs), to keep CI time. Returns ``out`` (the run directory), ``proc`` (the finished
    CompletedProcess) and ``summary`` (its --json line, or None)."""
    out = tmp_path_factory.mktemp("ch6") / "run"
    proc = subprocess.run([sys.executable, "-m", "skynet", "loopback", str(TESTS.parent / "deploy/missions/bridge-ch6.toml"),
                           "--speedup", "2", "--out", str(out), "--json"],
                          capture_output=True, text=True, timeout=840)
    lines = proc.stdout.strip().splitlines()
    return {"out": out, "proc": proc, "summary": json.loads(lines[-1]) if lines else None}
