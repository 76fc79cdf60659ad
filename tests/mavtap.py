"""A MAVLink tap for tests: a TCP relay between a MAVLink client (an agent) and its autopilot
that notes, for every message passing either way, when it passed and what it was.

Real sockets and pymavlink's own parser: the relay forwards each chunk the moment it reads it, then
parses a copy, so what the two ends see is what they would see without it (plus one loopback hop).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: read size of the relay (bytes): more than a burst of telemetry, so a chunk is forwarded at once
CHUNK = 65536


@dataclasses.dataclass(frozen=True, slots=True)
class Passed:
    """A message that crossed the tap: ``t_s`` (time.monotonic at the tap), ``up`` (client to
    autopilot) or not, its MAVLink type name."""

    t_s: float
    up: bool
    type: str


class MavTap:
    """``async with MavTap(autopilot_port) as tap:`` listens on ``tap.port`` (127.0.0.1) and relays
    each connection to the autopilot at ``autopilot_port``; ``tap.passed`` lists the messages."""

    def __init__(self, autopilot_port: int) -> None:
        self.autopilot_port = autopilot_port
        self.port = 0
        self.passed: list[Passed] = []
        self._server: asyncio.Server | None = None
        self._pumps: set[asyncio.Task] = set()

    async def __aenter__(self) -> MavTap:
        self._server = await asyncio.start_server(self._relay, "127.0.0.1", 0)
        self.port = self._server.sockets[0].getsockname()[1]
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self._server is not None
        self._server.close()
        for t in self._pumps:
            t.cancel()
        for t in list(self._pumps):
            with contextlib.suppress(asyncio.CancelledError, OSError):
                await t

    def times(self, type_: str, *, up: bool) -> list[float]:
        """When the messages of one type passed, one way."""
        return [p.t_s for p in self.passed if p.type == type_ and p.up is up]

    async def _relay(self, client_r: asyncio.StreamReader, client_w: asyncio.StreamWriter) -> None:
        ap_r, ap_w = await asyncio.open_connection("127.0.0.1", self.autopilot_port)
        for r, w, up in ((client_r, ap_w, True), (ap_r, client_w, False)):
            t = asyncio.ensure_future(self._pump(r, w, up))
            self._pumps.add(t)
            t.add_done_callback(self._pumps.discard)

    async def _pump(self, r: asyncio.StreamReader, w: asyncio.StreamWriter, up: bool) -> None:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        try:
            while data := await r.read(CHUNK):
                t = time.monotonic()
                w.write(data)
                for msg in parser.parse_buffer(data) or []:
                    self.passed.append(Passed(t, up, msg.get_type()))
        finally:
            w.close()
