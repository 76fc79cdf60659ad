"""The loopback's child processes: start ``python -m skynet ...``, wait for
its ready line, stop, kill and start again.

Each child's stdout is read line by line on its own thread (kept in
:attr:`Child.lines`; the first line starting with the child's ready text
marks it ready); its stderr goes to ``LOG_DIR/<name>.stderr``, appended
across restarts.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import os
import pathlib
import signal
import subprocess
import sys
import threading

from skynet.parent import PARENT_PID_ENV

#: Seconds a child has to print its ready line, unless its start says otherwise.
READY_TIMEOUT_S = 60.0
#: Seconds a child has to exit after SIGTERM before it is killed.
STOP_TIMEOUT_S = 60.0
#: Seconds to wait for a killed child to be reaped.
KILL_WAIT_S = 10.0


@dataclasses.dataclass
class Child:
    """A running (or exited) service process and how to start it again."""

    name: str
    popen: subprocess.Popen
    lines: list[str]
    argv: list[str] = dataclasses.field(default_factory=list)
    ready: str = ""
    timeout: float = READY_TIMEOUT_S
    prefix: list[str] = dataclasses.field(default_factory=list)
    env: dict[str, str] = dataclasses.field(default_factory=dict)
    nice: int | None = None
    starts: int = 1

    def alive(self) -> bool:
        return self.popen.poll() is None


class Launcher:
    """The child processes of one run, in start order (stopped in reverse)."""

    def __init__(self, log_dir: pathlib.Path) -> None:
        self.log_dir = log_dir
        self.children: list[Child] = []

    def child(self, name: str) -> Child:
        for c in self.children:
            if c.name == name:
                return c
        raise KeyError(f"no child process {name!r} (have: {', '.join(c.name for c in self.children)})")

    async def start(self, name: str, argv: list[str], ready: str, timeout: float = READY_TIMEOUT_S,
                    prefix: list[str] | None = None, env: dict[str, str] | None = None,
                    nice: int | None = None) -> Child:
        """Start ``[PREFIX] python -m skynet ARGV`` as ``name`` (environment
        ``env`` added, scheduling priority ``nice`` where permitted) and wait
        for its ``ready`` line; a name started before is started again (its
        stderr appended). RuntimeError if it exits or is not ready within
        ``timeout`` s."""
        old = next((c for c in self.children if c.name == name), None)
        if old is not None and old.alive():
            raise RuntimeError(f"{name} is still running")
        err = open(self.log_dir / f"{name}.stderr", "ab")
        # the child ends (SIGTERM) if this launcher dies without stopping it (skynet/parent.py)
        full_env = dict(os.environ, PYTHONUNBUFFERED="1", **{PARENT_PID_ENV: str(os.getpid())}, **(env or {}))
        popen = subprocess.Popen([*(prefix or []), sys.executable, "-m", "skynet", *argv], stdout=subprocess.PIPE,
                                 stderr=err, stdin=subprocess.DEVNULL, env=full_env, text=True, bufsize=1)
        err.close()
        if nice is not None:
            # raising the priority needs root; without it the child runs at the default
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, popen.pid, nice)
        if old is None:
            child = Child(name, popen, [], list(argv), ready, timeout, list(prefix or []), dict(env or {}), nice)
            self.children.append(child)
        else:
            child = old
            child.popen, child.starts = popen, child.starts + 1
        await self._wait_ready(child, timeout)
        return child

    async def _wait_ready(self, child: Child, timeout: float) -> None:
        """Collect the child's stdout lines on a thread until its ready line (or its exit)."""
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        popen, name, ready = child.popen, child.name, child.ready

        def reader() -> None:
            for line in popen.stdout:
                child.lines.append(line.rstrip("\n"))
                if line.startswith(ready) and not fut.done():
                    loop.call_soon_threadsafe(lambda: fut.done() or fut.set_result(None))
            loop.call_soon_threadsafe(lambda: fut.done() or fut.set_exception(
                RuntimeError(f"{name} exited ({popen.poll()}) before '{ready}'; see logs/{name}.stderr")))

        threading.Thread(target=reader, daemon=True).start()
        try:
            await asyncio.wait_for(fut, timeout)
        except TimeoutError:
            raise RuntimeError(f"{name} not ready within {timeout:.0f} s; see logs/{name}.stderr") from None

    async def restart(self, name: str) -> Child:
        """Start the exited child ``name`` again as it was started."""
        c = self.child(name)
        return await self.start(name, c.argv, c.ready, c.timeout, c.prefix, c.env, c.nice)

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to child ``name`` if it runs."""
        c = self.child(name)
        if c.alive():
            c.popen.send_signal(sig)

    async def stop(self, child: Child, timeout: float = STOP_TIMEOUT_S) -> int | None:
        """SIGTERM, then SIGKILL after ``timeout`` s; the exit code."""
        if child.alive():
            child.popen.send_signal(signal.SIGTERM)
        try:
            return await asyncio.to_thread(child.popen.wait, timeout)
        except subprocess.TimeoutExpired:
            child.popen.kill()
            return await asyncio.to_thread(child.popen.wait, KILL_WAIT_S)

    async def stop_all(self) -> dict[str, int | None]:
        """Stop every child, the last started first; exit code by name."""
        codes = {}
        for c in reversed(self.children):
            codes[c.name] = await self.stop(c)
        return codes
