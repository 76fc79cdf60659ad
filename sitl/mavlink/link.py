"""One client link of the endpoint: its own parser, encoder, sequence numbers and message rates."""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.mavlink.signing import Signing

#: What every link streams from the start (ArduPilot's defaults before any request), Hz
DEFAULT_RATES_HZ = {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 1.0}
#: The component id of the autopilot (MAV_COMP_ID_AUTOPILOT1)
AUTOPILOT_COMPONENT = M.MAV_COMP_ID_AUTOPILOT1


class Link:
    """One client: its own parser, sequence numbers and message rates (reset per connection).

    ``send(bytes)`` writes a packet; ``now_s`` is the simulated time the link opens at; with
    ``signing``, outgoing packets are signed with ``link_id``. On a ``stream`` link (TCP) several packets
    may go in one write; otherwise (UDP) each packet is its own datagram."""

    def __init__(self, name: str, send: Callable[[bytes], object], sysid: int, now_s: float,
                 signing: Signing | None = None, link_id: int = 0, default_rates_hz: dict[int, float] | None = None,
                 stream: bool = False):
        self.name = name
        self._send = send
        self.stream = stream
        self.link_id = link_id
        self.enc = M.MAVLink(None, srcSystem=sysid, srcComponent=AUTOPILOT_COMPONENT)
        if signing is not None:
            signing.configure(self.enc, link_id)
        self.parser = M.MAVLink(None, srcSystem=sysid, srcComponent=AUTOPILOT_COMPONENT)
        self.parser.robust_parsing = True
        rates = DEFAULT_RATES_HZ if default_rates_hz is None else default_rates_hz
        self.interval_s = {mid: 1.0 / hz for mid, hz in rates.items()}
        self.due_s = {mid: now_s for mid in self.interval_s}
        self.closed = False
        self.bad_bytes = 0

    def send(self, msg) -> None:
        """Pack and write ``msg`` (None is skipped); a failed write closes the link."""
        if msg is None or self.closed:
            return
        try:
            self._send(msg.pack(self.enc))
        except (OSError, RuntimeError):
            self.closed = True

    def send_all(self, msgs) -> None:
        """Pack and write ``msgs`` in order (None is skipped): on a stream link in one write, one
        system call for all the messages of a wake."""
        if not self.stream:
            for msg in msgs:
                self.send(msg)
            return
        if self.closed:
            return
        try:
            self._send(b"".join([msg.pack(self.enc) for msg in msgs if msg is not None]))
        except (OSError, RuntimeError):
            self.closed = True

    def set_rate(self, msgid: int, hz: float, now_s: float) -> None:
        """Stream ``msgid`` at ``hz`` from simulated time ``now_s`` (hz <= 0: stop)."""
        if hz <= 0:
            self.interval_s.pop(msgid, None)
            self.due_s.pop(msgid, None)
        else:
            self.interval_s[msgid] = 1.0 / hz
            self.due_s[msgid] = now_s

    def feed(self, data: bytes) -> list:
        """Parse bytes; garbage is counted and skipped."""
        out = []
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises assorted errors on corrupt frames; never fatal
            self.parser.buf = bytearray()
            self.parser.buf_index = 0
            self.bad_bytes += len(data)
            return out
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_bytes += 1
            else:
                out.append(m)
        return out
