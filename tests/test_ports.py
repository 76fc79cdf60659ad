"""skynet.ports: free ports that no outgoing connection can take before their listener binds."""

from __future__ import annotations

import socket

import skynet.ports as ports


def test_ports_are_distinct_bindable_and_below_the_ephemeral_range():
    first, _last = ports.ephemeral_range()
    got = ports.free_ports(50)
    assert len(set(got)) == 50
    # the kernel gives outgoing connections their local port from [first, last]: none of ours is there
    assert all(ports.LOWEST_PORT <= p < first for p in got), got
    for p in got[:5]:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", p))
            s.listen()


def test_a_listening_port_is_never_chosen(monkeypatch):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", ports.free_ports(1)[0]))
        held.listen()
        lo = held.getsockname()[1]
        # a range of exactly MIN_CANDIDATES ports, the first of them taken: the others are chosen from
        monkeypatch.setattr(ports, "LOWEST_PORT", lo)
        monkeypatch.setattr(ports, "ephemeral_range", lambda: (lo + ports.MIN_CANDIDATES, 60999))
        got = ports.free_ports(300)
        assert lo not in got and all(lo < p < lo + ports.MIN_CANDIDATES for p in got)


def test_an_ephemeral_range_that_leaves_no_room_falls_back_to_the_kernels_choice(tmp_path, monkeypatch):
    first, last = ports.ephemeral_range()       # the kernel's real one
    f = tmp_path / "range"
    f.write_text("1024\t65535\n")
    monkeypatch.setattr(ports, "PORT_RANGE_FILE", str(f))
    assert ports.ephemeral_range() == (1024, 65535)
    got = ports.free_ports(3)
    # port 0: the kernel picks from its real range
    assert len(set(got)) == 3 and all(first <= p <= last for p in got), got


def test_a_run_of_consecutive_ports_is_free_and_below_the_ephemeral_range():
    first, _last = ports.ephemeral_range()
    base = ports.free_run(5)
    assert ports.LOWEST_PORT <= base and base + 5 <= first
    held = []
    try:
        for p in range(base, base + 5):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            held.append(s)
            s.bind(("127.0.0.1", p))
    finally:
        for s in held:
            s.close()
