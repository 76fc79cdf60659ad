"""A peer frozen for longer than the lease is heard again by every other one, and hears them, once it
runs again: three real peer processes and a router (the site gateway) on real Zenoh, wired as the
loopback wires its agents (loopback.configs.RunConfigs.agent_mesh: each dials the gateway and the
ones started before it) and streaming UavState at an agent's 25 Hz.

The freeze is SIGSTOP, what CPU starvation or a hung agent looks like to the others: its transports
expire on their side after the lease (1 s) while it notices nothing until it runs again. Frozen in
turn: the first peer started (everyone else dials it: its links are all accepted ones) and the
last (it dials everyone). When both sides of a pair dial each other instead, the reconnect can be
merged into the stale transport of the frozen side and the pair never hears each other again
(eclipse-zenoh/zenoh#2806), which is why the loopback and deploy/README.md dial from one side only,
and why a peer dials no peer gossip tells of (skynet/mesh/config.py GOSSIP_AUTOCONNECT): with Zenoh's
default the dialled side dialled back, the pair then had two connections (checked here from the
kernel's connection table), and about 1 in 30 loaded freezes of the first-started peer left a pair
deaf to each other for good.
This small mesh came back on mutual dialling too (8 of 8 freezes, one core kept busy); the split
showed in the loaded bridge-ch6 flight, in 4 of 10 (two healed after 3.3 and 12.7 s, two never did;
dialled from one side: 2.2-2.3 s, the freeze itself, in 10 of 10), which
tests/test_silent_member_flight.py checks (the members' longest silences). The diallers retry at
least every second (skynet/mesh/config.py CONNECT_RETRY_MAX_MS): with Zenoh's default backoff to 4 s,
the peer everyone dials was not heard again within RECOVER_S in 2 of 6 runs (8 of 8 with the 1 s cap).
"""

from __future__ import annotations

import json
import signal
import time

import pytest

from conftest import PROCS
from loopback.configs import RunConfigs
from tcplinks import links_between

PEER = str(PROCS / "meshpeer.py")
IDS = [1, 2, 3]
#: Twice the default lease (skynet.mesh: lease_ms 1000): every other peer has given the frozen one up
FREEZE_S = 2.2
#: After SIGCONT, the streams must be back within: the lease again (the frozen side expires its own
#: transports on waking) plus one connect retry (at most CONNECT_RETRY_MAX_MS, 1 s) and the ages'
#: print period; measured here: back within one print period of the freeze's end
RECOVER_S = 3.0
#: "Heard again": a state newer than this (s), two state periods at 25 Hz plus scheduling slack
FRESH_S = 0.25
#: How often the peers' printed ages are looked at (s): their print period
AGES_POLL_S = 0.1
pytestmark = pytest.mark.timeout(300)


def topology(ports: list[int], gw_port: int) -> list[tuple[list[str], list[str]]]:
    """The listen and connect endpoints of each peer, as the loopback gives its agents (the
    gateway first)."""
    rc = RunConfigs(out=None, mission=None, mission_file=None, ids=IDS, speedup=1.0, seed=1)
    return [rc.agent_mesh(k, ports, gw_port)[:2] for k in range(len(IDS))]


def ages(proc) -> dict[int, float]:
    """The newest ages a peer printed (s since it last heard each other peer)."""
    line = next(ln for ln in reversed(proc.lines) if ln.startswith("AGES"))
    return {int(k): v for k, v in json.loads(line.split(" ", 1)[1]).items()}


@pytest.mark.parametrize("frozen", [
    pytest.param(0, id="first-started"),
    pytest.param(2, id="last-started")])
def test_a_peer_frozen_past_its_lease_is_heard_again_both_ways(spawn, free_ports, frozen):
    *ports, gw_port = free_ports(len(IDS) + 1)
    # the site gateway, a Zenoh router the agents all dial (it is not frozen)
    gateway = spawn(PEER, "token", "--role", "gateway", "--mode-zenoh", "router", "--listen",
                    f"tcp/127.0.0.1:{gw_port}")
    gateway.wait_line("READY", 60)
    procs = []
    for uid, (listen, connect) in zip(IDS, topology(ports, gw_port)):
        args = [PEER, "stream", "--id", str(uid), "--peers", ",".join(map(str, IDS))]
        for e in listen:
            args += ["--listen", e]
        for e in connect:
            args += ["--connect", e]
        procs.append(spawn(*args))
    for p in procs:
        p.wait_line("READY", 60)
    victim = procs[frozen]
    victim.signal(signal.SIGSTOP)
    time.sleep(FREEZE_S)
    # the fault happened: the others stopped hearing the frozen peer (for about the freeze)
    for k, p in enumerate(procs):
        if k != frozen:
            assert ages(p)[IDS[frozen]] >= FREEZE_S - 0.5, f"uav{IDS[k]} still heard the frozen uav{IDS[frozen]}"
    victim.signal(signal.SIGCONT)
    t_cont = time.monotonic()
    back: dict[int, float] = {}
    while time.monotonic() - t_cont < RECOVER_S + 1.0 and len(back) < len(procs):
        time.sleep(AGES_POLL_S)
        for k, p in enumerate(procs):
            if k not in back and all(a < FRESH_S for a in ages(p).values()):
                back[k] = time.monotonic() - t_cont
    # the kernel's connection table: each pair linked once, by its dialler alone (a peer dials
    # no peer that gossip tells of, skynet/mesh/config.py GOSSIP_AUTOCONNECT)
    links = links_between({uid: p.pid for uid, p in zip(IDS, procs)}, dict(zip(IDS, ports)))
    for p in [*procs, gateway]:
        assert p.stop(20) == 0, p.stderr
    print(json.dumps({"frozen": IDS[frozen], "heard_again_after_s": {IDS[k]: round(v, 2) for k, v in back.items()}}))
    # every peer hears every other one again, the frozen one included
    assert set(back) == set(range(len(procs))), back
    assert max(back.values()) <= RECOVER_S, back
    assert all(n == 1 for n in links.values()), f"TCP connections per pair of peers: {links}"
