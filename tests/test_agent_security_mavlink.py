"""The pymavlink backend's UDP link (``udpin:``) cannot be hijacked by a
datagram: the peer our HEARTBEATs go to is adopted only from an authentic
packet of the vehicle (parsed, correctly signed with signing on, from its
system id), or pinned in config. Real UDP sockets on loopback: a small
pymavlink vehicle sending HEARTBEATs (``skynet sitl`` speaks TCP only) and
an attacker socket sending junk, a partial header, and wrongly signed or
spoofed packets. Also: a board clock before 2015 still signs packets that
verify (skynet.ardupilot.signing_timestamp_now clamps to 0)."""

from __future__ import annotations

import asyncio
import contextlib
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from agent.autopilot.mavlink import MavlinkAutopilot
from agent.autopilot.mavlink.link import enable_signing
from skynet.ardupilot import SIGNING_TICKS_PER_S, check_signed, signing_timestamp_now

pytestmark = pytest.mark.timeout(60)
KEY = bytes(range(1, 33))
WRONG = bytes(range(101, 133))
VEHICLE_SYSID = 1
#: the vehicle's HEARTBEAT period (s); the attacker sends ten times as often, so that on a link
#: adopting every sender it would be the peer most of the time
VEHICLE_PERIOD_S = 0.1
ATTACK_PERIOD_S = 0.01
#: our HEARTBEATs counted at the vehicle during the attack: 1 Hz (link.HEARTBEAT_PERIOD_S), three
#: of them span 2-3 s; the wait allows twice that for a loaded machine
HEARTBEATS = 3
WAIT_S = 8.0


def encoder(key: bytes | None, sysid: int = VEHICLE_SYSID, link_id: int = 0):
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.timestamp = signing_timestamp_now()
        mav.signing.sign_outgoing = True
    return mav


def vehicle_heartbeat(enc) -> bytes:
    return enc.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, M.MAV_STATE_STANDBY) \
        .pack(enc)


class Socket(asyncio.DatagramProtocol):
    """A UDP socket on loopback that parses what it receives (with ``key`` when given)."""

    def __init__(self, key: bytes | None) -> None:
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True
        if key is not None:
            self.rx.signing.secret_key = key
        self.datagrams = 0
        self.heartbeats = 0            # valid HEARTBEATs of the agent (system 255, onboard controller)
        self.transport = None

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        self.datagrams += 1
        self.rx.buf, self.rx.buf_index, self.rx.expected_length = bytearray(), 0, M.HEADER_LEN_V1 + 2
        for m in self.rx.parse_buffer(data) or []:
            if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255 \
                    and m.type == M.MAV_TYPE_ONBOARD_CONTROLLER:
                self.heartbeats += 1

    @property
    def port(self) -> int:
        return self.transport.get_extra_info("sockname")[1]


async def udp(key: bytes | None) -> Socket:
    _t, proto = await asyncio.get_running_loop().create_datagram_endpoint(
        lambda: Socket(key), local_addr=("127.0.0.1", 0))
    return proto


async def until(pred, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f"{what} not within {timeout_s} s"
        await asyncio.sleep(0.02)


async def repeat(period_s: float, send) -> None:
    while True:
        send()
        await asyncio.sleep(period_s)


async def hijack(agent_port: int, make_ap, signing: bool, attacks) -> tuple[MavlinkAutopilot, Socket, Socket]:
    """Connect ``make_ap(vehicle_port)`` on udpin:127.0.0.1:agent_port to a vehicle, then let the
    attacker send ``attacks`` (bytes each) while the vehicle counts our HEARTBEATs;
    (autopilot, vehicle, attacker)."""
    key = KEY if signing else None
    vehicle, attacker = await udp(key), await udp(key)
    ap = make_ap(vehicle.port)
    venc = encoder(key)
    dest = ("127.0.0.1", agent_port)
    tasks = [asyncio.create_task(repeat(VEHICLE_PERIOD_S, lambda: vehicle.transport.sendto(vehicle_heartbeat(venc),
                                                                                          dest)))]
    try:
        await ap.connect(f"udpin:127.0.0.1:{agent_port}", 20)
        await until(lambda: vehicle.heartbeats >= 1, WAIT_S, "our first HEARTBEAT at the vehicle")
        tasks.append(asyncio.create_task(repeat(ATTACK_PERIOD_S, lambda: [
            attacker.transport.sendto(a, dest) for a in attacks])))
        start = vehicle.heartbeats
        await until(lambda: vehicle.heartbeats >= start + HEARTBEATS, WAIT_S,
                    f"{HEARTBEATS} of our HEARTBEATs at the vehicle during the attack")
        await until(lambda: ap.stats["bad"] > 0 or ap.stats["foreign"] > 0, WAIT_S, "the attack reaching the agent")
    finally:
        for t in tasks:
            t.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await t
        await ap.close()
        vehicle.transport.close()
        attacker.transport.close()
    return ap, vehicle, attacker


async def test_junk_and_wrongly_signed_datagrams_do_not_redirect_our_heartbeats(free_port):
    forger = encoder(WRONG)
    forger.signing.timestamp += 10**9   # far ahead, as a forger would
    attacks = [b"\x00junk not mavlink", vehicle_heartbeat(forger), vehicle_heartbeat(encoder(None)),
               b"\xfd\xff\x00"]           # a v2 header announcing 255 bytes: would swallow the next packet
    ap, vehicle, attacker = await hijack(free_port, lambda port: MavlinkAutopilot(signing_key=KEY), True, attacks)
    assert attacker.datagrams == 0, f"the attacker received {attacker.datagrams} of our datagrams"
    assert ap._mav.signing.reject_count > 0      # the forged and unsigned packets reached the parser
    assert ap.target_system == VEHICLE_SYSID


async def test_unsigned_link_ignores_junk_and_other_systems(free_port):
    other_gcs = M.MAVLink(None, srcSystem=200, srcComponent=190)
    attacks = [b"\x00junk not mavlink", b"\xfd\xff\x00",
               other_gcs.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(other_gcs),
               vehicle_heartbeat(encoder(None, sysid=7))]     # another vehicle's system id
    ap, vehicle, attacker = await hijack(free_port, lambda port: MavlinkAutopilot(), False, attacks)
    assert attacker.datagrams == 0, f"the attacker received {attacker.datagrams} of our datagrams"


async def test_a_pinned_peer_ignores_even_a_perfect_spoof(free_port):
    """Unsigned, a spoof of the vehicle's own system id is authentic to the parser: pinning the
    peer (``[autopilot] peer``) is what keeps it out."""
    spoof = encoder(None)
    attacks = [vehicle_heartbeat(spoof), b"\x00junk not mavlink"]
    ap, vehicle, attacker = await hijack(
        free_port, lambda port: MavlinkAutopilot(peer=f"127.0.0.1:{port}"), False, attacks)
    assert attacker.datagrams == 0, f"the attacker received {attacker.datagrams} of our datagrams"
    assert ap.stats["foreign"] > 0     # dropped before parsing


def test_peer_config_is_checked(tmp_path):
    from agent import config as agent_config
    from skynet.config import ConfigError

    f = tmp_path / "a.toml"
    f.write_text('uav_id = 1\nsite = "s"\nmission = "m"\n[autopilot]\nurl = "udpin:0.0.0.0:14550"\n'
                 'peer = "192.0.2.7:14555"\n')
    assert agent_config.load(f).autopilot.peer == "192.0.2.7:14555"
    for url, peer, match in (("tcp:127.0.0.1:5760", "192.0.2.7:14555", "udpin: links only"),
                             ("udpin:0.0.0.0:14550", "192.0.2.7", "expected HOST:PORT")):
        f.write_text(f'uav_id = 1\nsite = "s"\nmission = "m"\n[autopilot]\nurl = "{url}"\npeer = "{peer}"\n')
        with pytest.raises(ConfigError, match=match):
            agent_config.load(f)


# ------------------------------------------------------------------ signing with a board clock before 2015

def test_signing_with_a_1970_clock_does_not_go_negative_and_still_verifies():
    agent = M.MAVLink(None, srcSystem=255, srcComponent=191)
    enable_signing(agent, KEY, unix_s=0.0)           # no RTC, no GPS yet: 1970
    assert agent.signing.timestamp == 0
    first = agent.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(agent)
    # a vehicle that has no time either (its signing timestamp 0) accepts it
    assert check_signed(KEY, first, 255, 191, {}, 0) is None
    # a vehicle with a real clock is ahead by years: it sends its signed telemetry, our parser
    # verifies it and takes its timestamp, and from then on our packets verify at the vehicle too
    now_ticks = signing_timestamp_now()
    venc = encoder(KEY)
    got = agent.parse_buffer(vehicle_heartbeat(venc))
    assert [m.get_type() for m in got] == ["HEARTBEAT"] and got[0].get_signed()
    assert agent.signing.timestamp >= now_ticks
    later = agent.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(agent)
    assert check_signed(KEY, later, 255, 191, {}, venc.signing.timestamp) is None
    # and 1970 packets are what a clocked vehicle refuses (more than 60 s behind it): why the above matters
    assert check_signed(KEY, first, 255, 191, {}, now_ticks) == "replay"
    assert signing_timestamp_now(0.0) == 0 and signing_timestamp_now(1e9) == 0   # 2001: still 0
    assert signing_timestamp_now(1_420_070_401.0) == SIGNING_TICKS_PER_S
