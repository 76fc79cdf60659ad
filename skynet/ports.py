"""Free local TCP ports, for the loopback run, tests and benchmarks.

The ports are chosen below the kernel's ephemeral range (``ip_local_port_range``): a port the kernel
hands out for port 0 is one it also hands to outgoing connections, so between its choice and the
listener's bind, seconds later, any of the run's many dials (MAVLink, Zenoh) could take it as its
local port, and the listener would fail with "Address already in use". Below that range only an
explicit bind can take a port.
"""

from __future__ import annotations

import errno
import random
import socket

#: The kernel's ephemeral range, read from here (Linux)
PORT_RANGE_FILE = "/proc/sys/net/ipv4/ip_local_port_range"
#: Ports below this are left alone (the registered services some hosts run)
LOWEST_PORT = 10_000
#: Fewer candidates than this below the ephemeral range: take the kernel's choice instead
MIN_CANDIDATES = 1_000
#: Candidates tried per port wanted before giving up
TRIES_PER_PORT = 200


def ephemeral_range() -> tuple[int, int]:
    """The kernel's ephemeral port range (first, last), from PORT_RANGE_FILE; Linux's default when
    it cannot be read."""
    try:
        with open(PORT_RANGE_FILE) as f:
            lo, hi = (int(x) for x in f.read().split())
        return lo, hi
    except (OSError, ValueError):
        return 32768, 60999


def _below_ephemeral(n: int) -> int | None:
    """The end (exclusive) of the ports from LOWEST_PORT a run of ``n`` may start at below the
    ephemeral range; None when that leaves fewer than MIN_CANDIDATES (take the kernel's choice)."""
    hi = min(ephemeral_range()[0], 65536) - n + 1
    return hi if hi - LOWEST_PORT >= MIN_CANDIDATES else None


def free_ports(n: int = 1, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct TCP ports free on host, below the ephemeral range where it leaves room,
    held together while chosen so that they differ (another process that binds explicitly may
    still take one before it is used)."""
    hi = _below_ephemeral(1)
    socks: list[socket.socket] = []
    try:
        if hi is not None:
            rnd = random.Random()   # seeded from the OS: concurrent runs choose apart
            tries = 0
            while len(socks) < n:
                tries += 1
                if tries > TRIES_PER_PORT * n:
                    raise OSError(errno.EADDRINUSE, f"no {n} free TCP ports on {host} in {LOWEST_PORT}-{hi - 1}")
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                try:
                    s.bind((host, rnd.randrange(LOWEST_PORT, hi)))
                except OSError:
                    s.close()
                    continue
                socks.append(s)
        else:
            for _ in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                s.bind((host, 0))
                socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def free_run(n: int, host: str = "127.0.0.1") -> int:
    """A base port with ``n`` consecutive TCP ports free on host from it (``skynet loopback``'s
    SITLs take base + instance), below the ephemeral range like :func:`free_ports`."""
    hi = _below_ephemeral(n)
    rnd = random.Random()
    for _ in range(TRIES_PER_PORT):
        base = rnd.randrange(LOWEST_PORT, hi) if hi is not None else free_ports(1, host)[0]
        if base + n > 65536:
            continue
        socks: list[socket.socket] = []
        try:
            for p in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                socks.append(s)
                s.bind((host, p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise OSError(errno.EADDRINUSE, f"no run of {n} free TCP ports on {host}")
