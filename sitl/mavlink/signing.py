"""MAVLink 2 signing of the vehicle: one key shared by all its links, checked the way ArduPilot does.

The signature check itself is :func:`skynet.ardupilot.check_signed`; this module keeps the vehicle's
state around it (key, timestamp, streams) and decides what an unsigned packet may do.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import check_signed, packet_timestamp, signing_timestamp_now

#: SETUP_SIGNING.secret_key length, bytes
KEY_LEN = 32
#: the signature block's link id is one byte
LINK_ID_MASK = 0xFF

# ArduPilot's accept_unsigned_callback accept list (libraries/GCS_MAVLink/GCS_Signing.cpp)
UNSIGNED_OK = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS, M.MAVLINK_MSG_ID_RADIO})


class Signing:
    """MAVLink 2 signing state of the vehicle, shared by all its links, done the way ArduPilot does it.

    ArduPilot (libraries/GCS_MAVLink/GCS_Signing.cpp with the C library's ``mavlink_signature_check``
    in mavlink_helpers.h):

    * one key for all channels; a channel's outgoing packets are signed with ``link_id`` = channel
      number and a timestamp that starts 60 s after the stored one, is raised to GPS time at GPS
      lock, increments per packet and is raised to any newer timestamp received;
    * an incoming packet is accepted if its SHA-256 signature (first 48 bits) over key + header +
      payload + CRC + link id + timestamp matches, and its timestamp is newer than the last one of
      its (link id, sysid, compid) stream, or, for a stream not seen before, no more than 60 s
      behind our timestamp; at most 16 streams are tracked;
    * anything else (unsigned, MAVLink 1, bad signature, replay) is dropped by the parser before
      any handler sees it, unless ``accept_unsigned_callback`` allows it: RADIO_STATUS and RADIO on
      every channel, and everything on channel 0 (SERIAL0, "assumed secure: USB"). So a signing
      autopilot does not ACK, and does not act on, an unsigned COMMAND_LONG;
    * SETUP_SIGNING stores key and timestamp and applies them at once on all channels; an all-zero
      key with a zero timestamp disables signing.

    Differences: our TCP links stand for the companion's serial port (TELEM, not channel 0), so the
    USB exemption is not emulated and every link enforces signing. A key from SETUP_SIGNING lives
    until the process exits (ArduPilot keeps it in FRAM). The outgoing timestamp starts at the
    wall clock (what ArduPilot's GPS lock gives it), as our GPS has a fix from boot.
    """

    def __init__(self, key: bytes | None = None) -> None:
        self.key: bytes | None = None
        self.timestamp = 0
        self.streams: dict[tuple[int, int, int], int] = {}
        self.counts = {"accepted": 0, "unsigned": 0, "bad_signature": 0, "replay": 0, "no_streams": 0,
                       "unsigned_allowed": 0}
        if key is not None:
            self.install(key, 0)

    @property
    def active(self) -> bool:
        return self.key is not None

    def install(self, key: bytes, initial_timestamp: int) -> None:
        """Apply a key (as SETUP_SIGNING does); all-zero key and zero timestamp switch signing off."""
        key = bytes(key)
        if len(key) != KEY_LEN:
            raise ValueError(f"MAVLink signing key must be {KEY_LEN} bytes")
        if initial_timestamp == 0 and not any(key):
            self.key = None
            return
        self.key = key
        self.timestamp = max(self.timestamp, int(initial_timestamp), signing_timestamp_now())
        self.streams.clear()

    def configure(self, enc, link_id: int) -> None:
        """Set up (or tear down) outgoing signing on a link's encoder."""
        if self.key is None:
            enc.signing.secret_key = None
            enc.signing.sign_outgoing = False
            return
        enc.signing.secret_key = self.key
        enc.signing.link_id = link_id & LINK_ID_MASK
        # a new link starts at the current time, so a peer with a good clock accepts the new stream
        enc.signing.timestamp = max(enc.signing.timestamp, self.timestamp, signing_timestamp_now())
        enc.signing.sign_outgoing = True

    def accept(self, msg, enc=None) -> bool:
        """Whether an incoming packet may be handled; counts why not. ``enc``: the link's encoder,
        whose timestamp is raised to the accepted one (as mavlink_signature_check does)."""
        if self.key is None:
            return True
        hdr = msg.get_header()
        buf = bytes(msg.get_msgbuf())
        signed = buf[:1] == bytes([M.PROTOCOL_MARKER_V2]) and hdr.incompat_flags & M.MAVLINK_IFLAG_SIGNED
        if signed:
            reason = self._check(buf, hdr.srcSystem, hdr.srcComponent)
            if reason is None:
                self.counts["accepted"] += 1
                if enc is not None:
                    enc.signing.timestamp = max(enc.signing.timestamp, self.timestamp)
                return True
        else:
            reason = "unsigned"
        if hdr.msgId in UNSIGNED_OK:
            self.counts["unsigned_allowed"] += 1
            return True
        self.counts[reason] += 1
        return False

    def _check(self, buf: bytes, sysid: int, compid: int) -> str | None:
        """mavlink_signature_check: the signature first, then the stream's timestamp."""
        reason = check_signed(self.key, buf, sysid, compid, self.streams,
                              max(self.timestamp, signing_timestamp_now()))
        if reason is None:
            self.timestamp = max(self.timestamp, packet_timestamp(buf))
        return reason
