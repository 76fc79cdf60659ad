"""Emulation of the 4G path between the site and the RCU (thesis Fig. 4.10: 32.6 ± 20.2 ms).

Two mechanisms, same figures:

* :class:`NetemLink` -- kernel emulation: a network namespace joined to the
  host by a veth pair with private addresses 10.200.N.1 (host) / .2 (the
  namespace) on a /30 that exists only between the two ends, and ``tc
  netem`` on *both* ends. The RCU runs inside (``argv_in_ns``) and connects
  to the gateway at the host address. Needs root, iproute2 and a kernel with
  sch_netem: :func:`available` says whether all three are there and, if not,
  why.
* :class:`DelayRelay` -- user-space emulation where netem is not available
  (containers, CI): a TCP relay in front of the gateway's listener that
  holds each chunk it forwards for a random delay, in order. The RCU
  connects to the relay's port instead of the router's.

Figures are *one-way*, as the link report shows them: ``delay_ms`` is the
mean of RTT/2 and ``jitter_ms`` its standard deviation. Each direction
therefore gets mean ``delay_ms`` and standard deviation ``jitter_ms·√2``
(std of the mean of two independent directions = σ/√2). ``loss_pct`` is
the round-trip probability; each direction drops ``loss_pct/2``. Zenoh runs
over TCP, so a dropped segment is retransmitted: loss shows as extra delay
(one retransmission timeout), not as lost probes. The relay models exactly
that: with probability ``loss_pct/2`` per chunk and direction it adds
``rto_ms`` (200 ms, Linux's minimum RTO).

The relay keeps order (a TCP stream cannot reorder): a chunk leaves no
earlier than the one before it, so with large jitter the realised mean is a
little above ``delay_ms`` and the spread a little below -- head-of-line
blocking, as on a real 4G bearer.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import functools
import ipaddress
import math
import os
import random
import shutil
import subprocess
import time
from collections.abc import Iterator, Sequence

__all__ = ["NetemError", "NetemCheck", "available", "netns_available", "NetemLink", "DelayRelay"]

#: Private /16 for our namespace pairs; a /30 per link.
SUBNET = ipaddress.ip_network("10.200.0.0/16")
#: each link's subnet: a /30 holds exactly the two ends (host and namespace)
LINK_PREFIX_LEN = 30
ADDRESSES_PER_LINK = 4
#: the longest namespace name: its interfaces add one letter, within Linux's 15 (IFNAMSIZ - 1)
MAX_LINK_NAME_LEN = 12
#: the relay reads a TCP stream in chunks of at most this many bytes
RELAY_CHUNK_BYTES = 65536
#: how long closing the relay waits for its listening socket to close (s)
RELAY_CLOSE_TIMEOUT_S = 2.0


class NetemError(RuntimeError):
    """The emulated link could not be set up (message names the failing command)."""


@dataclasses.dataclass(frozen=True, slots=True)
class NetemCheck:
    """Whether kernel emulation works here; ``reason`` says why not."""

    ok: bool
    reason: str

    def __bool__(self) -> bool:
        return self.ok


def _run(argv: Sequence[str], timeout: float = 10.0) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run(list(argv), capture_output=True, text=True, timeout=timeout,
                              check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return subprocess.CompletedProcess(list(argv), 127, "", str(exc))


def _must(argv: Sequence[str]) -> None:
    r = _run(argv)
    if r.returncode != 0:
        raise NetemError(f"`{' '.join(argv)}` failed: {(r.stderr or r.stdout).strip()}")


def _tools_check() -> NetemCheck | None:
    if os.name != "posix" or not hasattr(os, "geteuid"):
        return NetemCheck(False, "not a POSIX system")
    if os.geteuid() != 0:
        return NetemCheck(False, "needs root (network namespaces and tc)")
    missing = [t for t in ("ip", "tc") if shutil.which(t) is None]
    if missing:
        return NetemCheck(False, f"{' and '.join(missing)} not found: install iproute2")
    return None


@functools.cache
def netns_available() -> NetemCheck:
    """Root, iproute2, and a namespace with a veth pair can really be created
    (tried once without shaping, then torn down; cached)."""
    bad = _tools_check()
    if bad is not None:
        return bad
    try:
        link = NetemLink.create(f"sknns{os.getpid() % 100000}", 0.0, 0.0, 0.0)
    except NetemError as exc:
        return NetemCheck(False, str(exc))
    link.destroy()
    return NetemCheck(True, "ok")


@functools.cache
def available() -> NetemCheck:
    """Root, ``ip`` and ``tc`` present, and a namespace with a netem veth can
    really be created (tried once, then torn down; the result is cached)."""
    bad = _tools_check()
    if bad is not None:
        return bad
    try:
        link = NetemLink.create(f"sknchk{os.getpid() % 100000}", 1.0, 0.0, 0.0)
    except NetemError as exc:
        text = str(exc)
        if "qdisc kind is unknown" in text:
            return NetemCheck(False, "the kernel has no sch_netem (tc netem): " + text)
        return NetemCheck(False, text)
    link.destroy()
    return NetemCheck(True, "ok")


def _netem_args(delay_ms: float, jitter_ms: float, loss_pct: float) -> list[str]:
    """netem parameters of one direction for one-way figures (module docstring)."""
    args = ["netem", "delay", f"{delay_ms:.3f}ms"]
    if jitter_ms > 0:
        args += [f"{jitter_ms * math.sqrt(2):.3f}ms", "distribution", "normal"]
    if loss_pct > 0:
        args += ["loss", f"{loss_pct / 2:.4f}%"]
    return args


def _used_subnets() -> set[int]:
    r = _run(["ip", "-o", "-4", "addr", "show"])
    used = set()
    for tok in r.stdout.split():
        with contextlib.suppress(ValueError):
            addr = ipaddress.ip_interface(tok)
            if addr.ip in SUBNET:
                used.add(int(addr.ip) // ADDRESSES_PER_LINK)
    return used


class NetemLink:
    """A namespace ``ns`` joined to the host by a veth pair with netem on
    both ends. ``host_ip`` is the host's end, ``ns_ip`` the namespace's.
    Unpacks as ``(ns, host_ip, ns_ip)``."""

    def __init__(self, ns: str, host_if: str, ns_if: str, host_ip: str, ns_ip: str) -> None:
        self.ns = ns
        self.host_if = host_if
        self.ns_if = ns_if
        self.host_ip = host_ip
        self.ns_ip = ns_ip
        self._destroyed = False

    def __iter__(self) -> Iterator[str]:
        return iter((self.ns, self.host_ip, self.ns_ip))

    @classmethod
    def create(cls, name: str, delay_ms: float, jitter_ms: float = 0.0,
               loss_pct: float = 0.0) -> NetemLink:
        """Create namespace ``name`` and its netem veth pair (no qdisc when
        every figure is zero); raise NetemError (after undoing what was done)
        when a step fails."""
        if not name or len(name) > MAX_LINK_NAME_LEN or not name.replace("-", "").isalnum():
            raise NetemError(f"netem link name {name!r}: 1-{MAX_LINK_NAME_LEN} letters, digits or '-'")
        if delay_ms < 0 or jitter_ms < 0 or not 0 <= loss_pct <= 100:
            raise NetemError("delay_ms and jitter_ms must be >= 0 and loss_pct in [0, 100]")
        used = _used_subnets()
        base = int(SUBNET.network_address) // ADDRESSES_PER_LINK
        links = SUBNET.num_addresses // ADDRESSES_PER_LINK
        free = next((b for b in range(base, base + links) if b not in used), None)
        if free is None:
            raise NetemError(f"no free /30 left in {SUBNET}")
        net = ipaddress.ip_network((free * ADDRESSES_PER_LINK, LINK_PREFIX_LEN))
        host_ip, ns_ip = (str(h) for h in list(net.hosts())[:2])
        link = cls(name, f"{name}h", f"{name}n", host_ip, ns_ip)
        qd = _netem_args(delay_ms, jitter_ms, loss_pct)
        steps = [
            ["ip", "netns", "add", name],
            ["ip", "link", "add", link.host_if, "type", "veth", "peer", "name", link.ns_if],
            ["ip", "link", "set", link.ns_if, "netns", name],
            ["ip", "addr", "add", f"{host_ip}/30", "dev", link.host_if],
            ["ip", "link", "set", link.host_if, "up"],
            ["ip", "-n", name, "addr", "add", f"{ns_ip}/30", "dev", link.ns_if],
            ["ip", "-n", name, "link", "set", link.ns_if, "up"],
            ["ip", "-n", name, "link", "set", "lo", "up"],
        ]
        if delay_ms > 0 or jitter_ms > 0 or loss_pct > 0:  # all zero: a plain namespace pair
            steps += [
                ["tc", "qdisc", "add", "dev", link.host_if, "root", *qd],
                ["ip", "netns", "exec", name, "tc", "qdisc", "add", "dev", link.ns_if, "root", *qd],
            ]
        try:
            for argv in steps:
                _must(argv)
        except NetemError:
            link.destroy()
            raise
        return link

    def argv_in_ns(self, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside the namespace."""
        return ["ip", "netns", "exec", self.ns, *[str(a) for a in argv]]

    def destroy(self) -> None:
        """Remove the veth pair and the namespace. Idempotent, never raises."""
        if self._destroyed:
            return
        self._destroyed = True
        _run(["ip", "link", "del", self.host_if])
        _run(["ip", "netns", "del", self.ns])

    def __enter__(self) -> NetemLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.destroy()


# --------------------------------------------------------------------------- user space


class DelayRelay:
    """TCP relay ``listen_host:listen_port`` -> ``target_host:target_port``
    that delays every chunk in both directions (module docstring).

    ``await relay.start()`` binds (port 0 picks a free one, see ``port``);
    ``await relay.close()`` stops listening and drops the connections.
    ``rng`` seeds the delays (a ``random.Random``).
    """

    def __init__(self, listen_host: str, listen_port: int, target_host: str, target_port: int,
                 *, delay_ms: float, jitter_ms: float = 0.0, loss_pct: float = 0.0,
                 rto_ms: float = 200.0, rng: random.Random | None = None) -> None:
        if delay_ms < 0 or jitter_ms < 0 or not 0 <= loss_pct <= 100:
            raise ValueError("delay_ms and jitter_ms must be >= 0 and loss_pct in [0, 100]")
        self.listen_host = listen_host
        self.port = listen_port
        self.target = (target_host, target_port)
        self.delay_s = delay_ms / 1e3
        self.sigma_s = jitter_ms * math.sqrt(2) / 1e3  # per direction
        self.loss_p = loss_pct / 200.0  # per direction
        self.rto_s = rto_ms / 1e3
        self.rng = rng or random.Random()
        self.connections = 0
        self.chunks = 0
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._writers: set[asyncio.StreamWriter] = set()

    def sample_delay_s(self) -> float:
        """One direction's delay: gamma with the configured mean and standard
        deviation (positive and right-skewed like a radio bearer), plus an RTO
        with the loss probability."""
        d = self.delay_s
        if self.sigma_s > 0 and d > 0:
            shape = (d / self.sigma_s) ** 2
            d = self.rng.gammavariate(shape, d / shape)
        elif self.sigma_s > 0:
            d = abs(self.rng.gauss(0.0, self.sigma_s))
        if self.loss_p > 0 and self.rng.random() < self.loss_p:
            d += self.rto_s
        return d

    @property
    def endpoint(self) -> str:
        """The Zenoh locator to connect to: ``tcp/host:port``."""
        return f"tcp/{self.listen_host}:{self.port}"

    async def start(self) -> None:
        self._server = await asyncio.start_server(self._accept, self.listen_host, self.port)
        self.port = self._server.sockets[0].getsockname()[1]

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
        for w in list(self._writers):
            w.close()
        for t in list(self._tasks):
            t.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
        if self._server is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), RELAY_CLOSE_TIMEOUT_S)

    def _spawn(self, coro) -> asyncio.Task[None]:
        t = asyncio.ensure_future(coro)
        self._tasks.add(t)
        t.add_done_callback(self._tasks.discard)
        return t

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_r, up_w = await asyncio.open_connection(*self.target)
        except OSError:
            writer.close()
            return
        self.connections += 1
        for w in (writer, up_w):
            self._writers.add(w)
        a = self._spawn(self._pump(reader, up_w))
        b = self._spawn(self._pump(up_r, writer))
        await asyncio.wait({a, b}, return_when=asyncio.FIRST_COMPLETED)
        for w in (writer, up_w):  # one side closed: close both
            w.close()
            self._writers.discard(w)

    async def _pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        q: asyncio.Queue[tuple[float, bytes] | None] = asyncio.Queue()
        out = self._spawn(self._deliver(q, writer))
        last_due = 0.0
        try:
            while data := await reader.read(RELAY_CHUNK_BYTES):
                self.chunks += 1
                # in order: never before the previous chunk (a TCP stream)
                last_due = max(last_due, time.monotonic() + self.sample_delay_s())
                q.put_nowait((last_due, data))
        except (ConnectionError, OSError):
            pass
        finally:
            q.put_nowait(None)
            with contextlib.suppress(asyncio.CancelledError, ConnectionError, OSError):
                await out

    async def _deliver(self, q: asyncio.Queue[tuple[float, bytes] | None],
                       writer: asyncio.StreamWriter) -> None:
        while (item := await q.get()) is not None:
            due, data = item
            wait = due - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            writer.write(data)
            await writer.drain()
        with contextlib.suppress(Exception):
            writer.write_eof()
