"""skynet.lifecycle.Lifecycle and skynet.supervision: protected tasks, giving up, the watchdog."""

from __future__ import annotations

import asyncio
import os
import socket

import pytest

from skynet.lifecycle import Lifecycle
from skynet.supervision import GaveUp, Supervisor, SupervisorState, backoff, never, supervise


def test_backoff_doubles_to_its_cap_and_gives_up():
    p = backoff(first_s=0.5, factor=2.0, max_s=3.0, max_attempts=5)
    err = OSError("x")
    assert [p(a, err) for a in range(1, 7)] == [0.5, 1.0, 2.0, 3.0, 3.0, None]
    with pytest.raises(ValueError):
        backoff(first_s=2.0, max_s=1.0)
    # a policy that never gives up keeps answering after days of failures (no float overflow)
    assert backoff(first_s=1.0, max_s=30.0)(100_000, OSError("x")) == 30.0


async def test_supervise_retries_then_returns():
    calls = []

    async def work():
        calls.append(1)
        if len(calls) < 3:
            raise OSError(f"fail {len(calls)}")
        return "ok"

    sup = Supervisor("w", backoff(first_s=0.0, max_s=0.0))
    assert await supervise(sup, work) == "ok"
    assert len(calls) == 3 and sup.failures == 2 and sup.state is SupervisorState.DONE


async def test_supervise_gives_up_loudly(caplog):
    async def work():
        raise OSError("disk gone")

    sup = Supervisor("photos", backoff(first_s=0.0, max_s=0.0, max_attempts=2))
    with pytest.raises(GaveUp) as ei:
        await supervise(sup, work)
    assert isinstance(ei.value.__cause__, OSError)
    assert sup.state is SupervisorState.GAVE_UP and sup.attempts == 3
    assert "disk gone" in sup.describe()
    assert any("giving up" in r.message for r in caplog.records)


async def test_a_failing_protected_task_does_not_cancel_a_critical_one():
    ticks = 0

    async def control():
        nonlocal ticks
        while True:
            ticks += 1
            await asyncio.sleep(0.01)

    async def forwarder():
        raise OSError("ENOSPC")

    async with Lifecycle("t") as lc:
        ctl = lc.critical(control(), "control")
        sup = lc.protected(forwarder, "forwarder", never())
        await asyncio.sleep(0.2)
        assert sup.state is SupervisorState.GAVE_UP
        assert not ctl.done(), "control was cancelled by the forwarder's failure"
        assert lc.problems() and "ENOSPC" in lc.problems()[0]
        before = ticks
        await asyncio.sleep(0.1)
        assert ticks > before
        lc.stop.set()
        await lc.wait_stop()
    assert ctl.cancelled()


async def test_a_failing_critical_task_ends_the_process():
    async def boom():
        raise RuntimeError("telemetry decoder bug")

    with pytest.raises(ExceptionGroup):
        async with Lifecycle("t") as lc:
            lc.critical(boom(), "telemetry")
            await lc.wait_stop()


async def test_watchdog_pings_systemd_only_while_alive(tmp_path, monkeypatch):
    """The pings go to a real $NOTIFY_SOCKET, as systemd's; a stalled main loop withholds them."""
    path = str(tmp_path / "notify")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    srv.setblocking(False)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "40000")        # 40 ms: pings every 20 ms
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    alive = True

    def drain() -> list[bytes]:
        out = []
        while True:
            try:
                out.append(srv.recv(4096))
            except BlockingIOError:
                return out

    async with Lifecycle("t", alive=lambda: alive) as lc:
        lc.ready("up")
        await asyncio.sleep(0.2)
        got = drain()
        assert b"READY=1\nSTATUS=up" in got and got.count(b"WATCHDOG=1") >= 3
        alive = False
        await asyncio.sleep(0.05)
        drain()                                            # a ping may have been on its way
        await asyncio.sleep(0.2)
        assert b"WATCHDOG=1" not in drain()
        lc.stop.set()
    assert b"STOPPING=1" in drain()
    srv.close()
