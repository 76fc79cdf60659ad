"""One forged UavState cannot wedge a member's entry in the neighbour table
(agent/neighbours): a stamp far in the future is refused, and the ordering
rule lets a restarted sender (seq from 1 again) and genuine states after a
forged maximum through. Over a real Zenoh mesh on loopback: the agent's
Neighbours subscription in one session, the attacker and the genuine uav2
publishing from another."""

from __future__ import annotations

import asyncio
import contextlib
import time

import agent.neighbours as neighbours
from agent.neighbours import Neighbours
from skynet import keys, messages
from skynet.mesh import Mesh, MeshConfig, QoS

SITE = "s"
MAX = 2**63 - 1   # the wire's largest seq and t_ns


def state(seq: int, t_ns: int, x: float) -> messages.UavState:
    return messages.UavState(sender="uav2", seq=seq, t_ns=t_ns, uav_id=2, pos_enu_m=(x, 0.0, 10.0),
                             lat_deg=45.0, lon_deg=7.0, alt_amsl_m=300.0, vel_enu_mps=(0.0, 0.0, 0.0),
                             att_rpy_rad=(0.0, 0.0, 0.0), mode="GUIDED", armed=True, battery_pct=90.0,
                             battery_v=16.0)


async def until(pred, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f"{what} not within {timeout_s} s"
        await asyncio.sleep(0.01)


async def test_a_forged_maximum_state_does_not_hold_back_the_genuine_ones(free_port):
    nb = Neighbours(SITE, 1, clock=time.monotonic)
    key = keys.uav_state(SITE, 2)
    ep = f"tcp/127.0.0.1:{free_port}"
    async with Mesh.open(MeshConfig(listen=(ep,))) as agent_mesh, \
            Mesh.open(MeshConfig(listen=("tcp/127.0.0.1:0",), connect=(ep,))) as other:
        task = asyncio.create_task(nb.run_states(agent_mesh))
        try:
            def forged_arrived() -> bool:
                n = nb.table.get(2)
                return getattr(nb, "implausible", 0) >= 1 or (n is not None and n.state is not None)

            # best effort (STATE): sent until the agent has heard it, refused or taken
            deadline = time.monotonic() + 10
            while not forged_arrived():
                assert time.monotonic() < deadline, "the forged state never reached the agent"
                other.put(key, state(MAX, MAX, 666.0).encode(), QoS.STATE)
                await asyncio.sleep(0.05)
            # the genuine uav2, from seq 1 at 50 Hz, as after its own start
            sent: list[messages.UavState] = []

            async def genuine() -> None:
                for seq in range(1, 10_000):
                    sent.append(state(seq, time.time_ns(), float(seq)))
                    other.put(key, sent[-1].encode(), QoS.STATE)
                    await asyncio.sleep(0.02)

            pub = asyncio.create_task(genuine())
            try:
                # loopback delivers in milliseconds; 5 s is slack for a loaded CI machine, and a
                # wedged table would never take one (the old rule: until the agent restarts)
                await until(lambda: nb.table.get(2) is not None and nb.table[2].state is not None
                            and nb.table[2].state.pos_enu_m[0] != 666.0, 5.0, "a genuine state in the table")
                taken = nb.table[2].state.seq
                # and it follows them: a later genuine state replaces that one
                await until(lambda: nb.table[2].state.seq > taken, 5.0, "the table following uav2")
                assert nb.table[2].state.sender == "uav2" and nb.table[2].state.t_ns < MAX
                assert nb.implausible >= 1 and nb.drops() >= 1
            finally:
                pub.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await pub
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task


def test_ordering_restart_replay_clock_step_and_future_window():
    NS_PER_S, FUTURE_WINDOW_S = neighbours.NS_PER_S, neighbours.FUTURE_WINDOW_S
    now = 1_700_000_000 * NS_PER_S
    nb = Neighbours(SITE, 1, clock=time.monotonic, wall_ns=lambda: now)
    ms = 1_000_000
    assert nb.on_state(state(100, now - 40 * ms, 1.0), 0.0)
    assert not nb.on_state(state(99, now - 80 * ms, 0.0), 0.0)             # replayed / reordered
    assert nb.on_state(state(1, now - 20 * ms, 2.0), 0.0)                   # restarted: seq from 1, newer stamp
    assert nb.on_state(state(2, now - 1000 * ms, 3.0), 0.0)                 # clock stepped back, seq goes on
    # beyond the window ahead of our clock: refused, counted
    assert not nb.on_state(state(3, now + int((FUTURE_WINDOW_S + 1) * NS_PER_S), 4.0), 0.0)
    assert nb.implausible == 1 and nb.table[2].state.pos_enu_m[0] == 3.0
    # a forged maximum seq stamped inside the window is taken (without --secure anyone may publish),
    # but the genuine state after it, stamped later than its arrival, replaces it
    assert nb.on_state(state(MAX, now + 4 * NS_PER_S, 666.0), 0.0)
    assert nb.on_state(state(3, now + 1 * ms, 5.0), 0.0)
    assert nb.table[2].state.pos_enu_m[0] == 5.0


async def link_up(other: Mesh, until) -> int:
    """Put member 2's states (x = 1) until ``until()`` is true: the link is up; the last seq put."""
    seq = 0
    deadline = time.monotonic() + 10
    while not until():
        assert time.monotonic() < deadline, "no state reached the agent"
        seq += 1
        other.put(keys.uav_state(SITE, 2), state(seq, time.time_ns(), 1.0).encode(), QoS.STATE)
        await asyncio.sleep(0.05)
    return seq


async def test_a_polled_state_is_taken_at_its_arrival_not_at_the_poll(free_port, monkeypatch):
    """The table takes states when polled (the control loop's tick, or every STATE_POLL_S), yet a
    member's age is counted from when its state arrived: staleness must not look fresher by a poll."""
    monkeypatch.setattr(neighbours, "STATE_POLL_S", 60.0)   # only the polls of this test, after the first
    nb = Neighbours(SITE, 1, clock=time.monotonic)
    ep = f"tcp/127.0.0.1:{free_port}"
    async with Mesh.open(MeshConfig(listen=(ep,))) as agent_mesh, \
            Mesh.open(MeshConfig(listen=("tcp/127.0.0.1:0",), connect=(ep,))) as other:
        task = asyncio.create_task(nb.run_states(agent_mesh))
        try:
            seq = await link_up(other, until=nb.poll_states)
            t_put = time.monotonic()
            other.put(keys.uav_state(SITE, 2), state(seq + 1, time.time_ns(), 2.0).encode(), QoS.STATE)
            await asyncio.sleep(0.3)
            t_poll = time.monotonic()
            assert nb.poll_states() == 1 and nb.table[2].state.pos_enu_m[0] == 2.0
            # loopback delivers within milliseconds; 0.1 s is slack for a loaded machine, and still
            # far from the 0.3 s the state then waited for the poll
            assert t_put <= nb.table[2].seen_s <= t_put + 0.1 < t_poll
        finally:
            task.cancel()


async def test_the_state_task_takes_over_when_the_ticks_stop(free_port, monkeypatch):
    """While the control loop's ticks take the states, the state task only watches; when the ticks
    stop, it takes them itself again, within a watch period and a poll period."""
    monkeypatch.setattr(neighbours, "STATE_WATCH_S", 0.5)
    nb = Neighbours(SITE, 1, clock=time.monotonic)
    ep = f"tcp/127.0.0.1:{free_port}"
    polls = 0
    own_poll = nb.poll_states

    def counted() -> int:
        nonlocal polls
        polls += 1
        return own_poll()

    async with Mesh.open(MeshConfig(listen=(ep,))) as agent_mesh, \
            Mesh.open(MeshConfig(listen=("tcp/127.0.0.1:0",), connect=(ep,))) as other:
        task = asyncio.create_task(nb.run_states(agent_mesh))
        try:
            seq = await link_up(other, until=lambda: 2 in nb.table)   # the task polls: no ticks yet
            # ticks every 40 ms for 1.5 s: the task's own polls stop (it wakes once a watch period)
            nb.poll_states = counted
            ticks = 38
            for _ in range(ticks):
                nb.poll_states()
                await asyncio.sleep(0.04)
            assert polls - ticks <= 1, f"the state task polled {polls - ticks} times beside the ticks"
            # no more ticks: a new state is taken by the task alone
            t_put = time.monotonic()
            other.put(keys.uav_state(SITE, 2), state(seq + 1, time.time_ns(), 2.0).encode(), QoS.STATE)
            while nb.table[2].state.pos_enu_m[0] != 2.0:
                # a watch period, a poll period, and 0.5 s of slack for a loaded machine
                assert time.monotonic() - t_put < 0.5 + neighbours.STATE_POLL_S + 0.5, "the task did not take over"
                await asyncio.sleep(0.01)
            assert polls > ticks
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task


async def test_another_senders_flood_on_a_members_key_does_not_displace_its_state(free_port, monkeypatch):
    """The STATE class keeps the newest sample per key until the tick takes it. A flood of well-formed
    states from another sender on uav2's key (uav3's, as an unauthenticated publisher can put) is
    refused on Zenoh's thread, so the genuine state pending there is the one the tick takes."""
    monkeypatch.setattr(neighbours, "STATE_POLL_S", 60.0)   # only the polls of this test, after the first
    nb = Neighbours(SITE, 1, clock=time.monotonic)
    ep = f"tcp/127.0.0.1:{free_port}"
    forged = messages.UavState(sender="uav3", seq=1, t_ns=time.time_ns(), uav_id=3, pos_enu_m=(666.0, 0.0, 0.0),
                               lat_deg=0.0, lon_deg=0.0, alt_amsl_m=0.0, vel_enu_mps=(0.0, 0.0, 0.0),
                               att_rpy_rad=(0.0, 0.0, 0.0), mode="GUIDED", armed=True, battery_pct=50.0,
                               battery_v=15.0).encode()
    async with Mesh.open(MeshConfig(listen=(ep,))) as agent_mesh, \
            Mesh.open(MeshConfig(listen=("tcp/127.0.0.1:0",), connect=(ep,))) as other:
        task = asyncio.create_task(nb.run_states(agent_mesh))
        try:
            seq = await link_up(other, until=nb.poll_states)
            sub = nb._state_sub
            # the genuine state, pending (STATE is best effort: put again until it is)
            genuine = state(seq + 1, time.time_ns(), 2.0).encode()
            deadline = time.monotonic() + 5.0
            while sub.pending() == 0:
                assert time.monotonic() < deadline, "uav2's state never reached the agent"
                other.put(keys.uav_state(SITE, 2), genuine, QoS.STATE)
                await asyncio.sleep(0.05)
            # then the flood, until 50 of it reached the subscription, before the tick takes what is pending
            before = sub.received
            deadline = time.monotonic() + 5.0
            while sub.received - before < 50:
                assert time.monotonic() < deadline, "the flood never reached the agent"
                for _ in range(10):
                    other.put(keys.uav_state(SITE, 2), forged, QoS.STATE)
                await asyncio.sleep(0.01)
            assert nb.poll_states() == 1
            assert nb.table[2].state.seq == seq + 1 and nb.table[2].state.pos_enu_m[0] == 2.0
            assert 3 not in nb.table and sub.rejected >= 50 and nb.drops() >= 50
        finally:
            task.cancel()
