"""MAVLink 2 signing between the agent and a real `skynet sitl` (real process, real TCP).

A signing SITL behaves as ArduPilot does (sitl.mavlink.Signing, docs/signing.md): unsigned, wrongly
keyed and replayed packets are dropped without an ACK or an effect; correctly signed ones are served;
everything it sends is signed; SETUP_SIGNING installs a key. Every "ignored" assertion is bounded by a
positive control on the same TCP connection: the SITL handles one connection's packets in order, so
once the ACK of a signed command sent *after* the bad one is back, an ACK to the bad one can no longer
come.
"""

from __future__ import annotations

import asyncio
import os
import socket
import sys
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from agent.autopilot.base import NotConnected
from agent.autopilot.mavlink import MavlinkAutopilot

pytestmark = pytest.mark.timeout(120)
SPEEDUP = 4
KEY = bytes(range(1, 33))
WRONG = bytes(range(101, 133))
STABILIZE, ALT_HOLD = 0, 2


def key_file(tmp_path, key=KEY, name="mavlink.key"):
    path = tmp_path / name
    path.write_bytes(key)
    os.chmod(path, 0o600)
    return path


def sitl(spawn, port, *extra):
    p = spawn(sys.executable, "-m", "skynet", "sitl", "-I", "45", "--port", str(port), "--speedup", str(SPEEDUP),
              "--sysid", "1", "--ekf-delay", "1", "--no-rc-mode-switch", *extra)
    p.wait_line("sitl", timeout=60)
    return p


def encoder(key: bytes | None, link_id: int, component: int = 190):
    mav = M.MAVLink(None, srcSystem=250, srcComponent=component)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        mav.signing.sign_outgoing = True
    return mav


class Client:
    """A raw TCP MAVLink client: packets go out through any encoder; everything received is parsed
    with ``rx_key`` (so an unsigned or wrongly signed packet from the SITL shows up as BAD_DATA)."""

    def __init__(self, port: int, rx_key: bytes | None = KEY):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        self.rx = M.MAVLink(None, srcSystem=250, srcComponent=190)
        self.rx.robust_parsing = True
        if rx_key is not None:
            self.rx.signing.secret_key = rx_key
        self.seen: list = []

    def send(self, enc, msg) -> bytes:
        data = msg.pack(enc)
        self.sock.sendall(data)
        return data

    def recv_until(self, pred, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.sock.settimeout(max(0.05, deadline - time.monotonic()))
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                break
            if not data:
                break
            for m in self.rx.parse_buffer(data) or []:
                self.seen.append(m)
                if pred(m):
                    return m
        return None

    def ack(self, command: int, timeout_s: float = 20.0):
        return self.recv_until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s)

    def mode(self, timeout_s: float = 20.0) -> int:
        """custom_mode of the next HEARTBEAT."""
        self.seen.clear()
        hb = self.recv_until(lambda m: m.get_type() == "HEARTBEAT", timeout_s)
        assert hb is not None, "no heartbeat"
        return hb.custom_mode

    def close(self):
        self.sock.close()


def set_mode(enc, mode: int):
    return enc.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode,
                                   0, 0, 0, 0, 0)


def control(enc):
    """A signed command whose ACK proves the packets before it were handled."""
    return enc.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_SYSTEM_TIME,
                                   200_000, 0, 0, 0, 0, 0)


def assert_ignored(c: Client, good, bad_msg_bytes: bytes, mode_before: int, what: str):
    c.seen.clear()
    c.sock.sendall(bad_msg_bytes)
    c.send(good, control(good))
    assert c.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL) is not None, "no ACK to the signed control"
    acks = [m for m in c.seen if m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_DO_SET_MODE]
    assert acks == [], f"{what} command was answered: {acks}"
    assert c.mode() == mode_before, f"{what} command changed the mode"


def test_unsigned_wrong_key_and_replayed_commands_are_ignored(spawn, free_port, tmp_path):
    sitl(spawn, free_port, "--signing-key-file", str(key_file(tmp_path)))
    c = Client(free_port)
    try:
        good = encoder(KEY, link_id=7)
        # telemetry from a signing vehicle is signed (and verifies with the key)
        hb = c.recv_until(lambda m: m.get_type() == "HEARTBEAT", 20)
        assert hb is not None and hb.get_signed() and hb.get_link_id() is not None
        assert c.rx.signing.goodsig_count >= 1 and c.rx.signing.badsig_count == 0
        assert not [m for m in c.seen if m.get_type() == "BAD_DATA"]
        assert c.mode() == STABILIZE

        unsigned = encoder(None, 0)
        assert_ignored(c, good, set_mode(unsigned, ALT_HOLD).pack(unsigned), STABILIZE, "unsigned")
        wrong = encoder(WRONG, link_id=9)
        assert_ignored(c, good, set_mode(wrong, ALT_HOLD).pack(wrong), STABILIZE, "wrongly keyed")

        # a forgery on the good stream with a timestamp far ahead must not lock that stream out
        forger = encoder(WRONG, link_id=7)
        forger.signing.timestamp = good.signing.timestamp + 10**9
        assert_ignored(c, good, set_mode(forger, ALT_HOLD).pack(forger), STABILIZE, "forged")

        # correctly signed: ACCEPTED and applied
        accepted = c.send(good, set_mode(good, ALT_HOLD))
        ack = c.ack(M.MAV_CMD_DO_SET_MODE)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED and ack.get_signed()
        assert c.mode() == ALT_HOLD
        c.send(good, set_mode(good, STABILIZE))
        assert c.ack(M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED
        assert c.mode() == STABILIZE
        # the very bytes that were accepted, replayed: its timestamp is not newer than the stream's
        assert_ignored(c, good, accepted, STABILIZE, "replayed")
        # an unsigned request for telemetry is ignored too: no SYSTEM_TIME stream appears
        c.sock.sendall(unsigned.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                    M.MAVLINK_MSG_ID_VFR_HUD, 100_000, 0, 0, 0, 0, 0)
                       .pack(unsigned))
        c.send(good, control(good))
        assert c.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL) is not None
        c.seen.clear()
        for _ in range(3):  # the signed stream, while a VFR_HUD stream would have started at once
            assert c.recv_until(lambda m: m.get_type() == "SYSTEM_TIME", 10) is not None
        assert not [m for m in c.seen if m.get_type() == "VFR_HUD"]
    finally:
        c.close()


def test_setup_signing_installs_and_removes_the_key(spawn, free_port):
    sitl(spawn, free_port)
    c = Client(free_port, rx_key=None)
    try:
        unsigned = encoder(None, 0)
        c.send(unsigned, set_mode(unsigned, ALT_HOLD))
        assert c.ack(M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED  # no key yet: unsigned is fine
        c.send(unsigned, unsigned.setup_signing_encode(1, 1, list(KEY), int((time.time() - 1420070400) * 1e5)))
        c.rx.signing.secret_key = KEY
        hb = c.recv_until(lambda m: m.get_type() == "HEARTBEAT" and m.get_signed(), 20)
        assert hb is not None and hb.custom_mode == ALT_HOLD
        good = encoder(KEY, link_id=3)
        assert_ignored(c, good, set_mode(unsigned, STABILIZE).pack(unsigned), ALT_HOLD, "unsigned")
        # an unsigned SETUP_SIGNING cannot remove the key once signing is on
        c.sock.sendall(unsigned.setup_signing_encode(1, 1, [0] * 32, 0).pack(unsigned))
        assert_ignored(c, good, set_mode(unsigned, STABILIZE).pack(unsigned), ALT_HOLD, "unsigned")
        # a signed all-zero key with timestamp 0 switches signing off
        c.send(good, good.setup_signing_encode(1, 1, [0] * 32, 0))
        c.rx.signing.secret_key = None
        c.send(unsigned, set_mode(unsigned, STABILIZE))
        ack = c.ack(M.MAV_CMD_DO_SET_MODE)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED and not ack.get_signed()
    finally:
        c.close()


def test_sitl_refuses_a_key_file_open_to_others(spawn, free_port, tmp_path):
    path = key_file(tmp_path)
    os.chmod(path, 0o644)
    p = spawn(sys.executable, "-m", "skynet", "sitl", "--port", str(free_port), "--signing-key-file", str(path))
    assert p.popen.wait(30) == 2
    assert "chmod 600" in p.stderr


async def test_agent_backend_flies_with_the_key_and_not_without(spawn, free_port, tmp_path):
    sitl(spawn, free_port, "--signing-key-file", str(key_file(tmp_path)))
    url = f"tcp:127.0.0.1:{free_port}"
    # wrong key: every packet of the vehicle fails verification, so no heartbeat is ever accepted
    bad = MavlinkAutopilot(signing_key=WRONG)
    try:
        with pytest.raises(NotConnected, match="signature"):
            await bad.connect(url, 4)
    finally:
        await bad.close()
    ap = MavlinkAutopilot(signing_key=KEY)
    await ap.connect(url, 20)
    try:
        assert ap._mav.signing.goodsig_count > 0
        await ap.wait_ready(60)
        await ap.arm(60)
        await ap.takeoff(5.0)
        t0 = time.monotonic()
        while ap.state.alt_rel_m < 4.5:
            assert time.monotonic() - t0 < 60, "no climb to 5 m"
            await asyncio.sleep(0.05)
        await ap.land()
        t0 = time.monotonic()
        while ap.state.armed:
            assert time.monotonic() - t0 < 90, "not landed and disarmed"
            await asyncio.sleep(0.05)
        assert ap.state.alt_rel_m < 0.5
        assert ap._mav.signing.badsig_count == 0 and ap._mav.signing.reject_count == 0
    finally:
        await ap.close()


def test_agent_parser_is_not_locked_out_by_a_forged_future_timestamp():
    """pymavlink records a stream's timestamp before checking the signature; the agent's parser
    checks the signature first (agent.autopilot.mavlink.link.check_signature)."""
    vehicle = encoder(KEY, link_id=2, component=1)
    forger = encoder(WRONG, link_id=2, component=1)
    forger.signing.timestamp = vehicle.signing.timestamp + 10**9

    def heartbeat(enc):
        return enc.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0).pack(enc)

    forged, genuine = heartbeat(forger), heartbeat(vehicle)
    stock = M.MAVLink(None)
    stock.robust_parsing = True
    stock.signing.secret_key = KEY
    # the flaw (if this fails, pymavlink fixed it and the override can go)
    assert [m.get_type() for m in stock.parse_buffer(forged + genuine)] == ["BAD_DATA", "BAD_DATA"]
    ap = MavlinkAutopilot(signing_key=KEY)
    got = ap._mav.parse_buffer(forged + genuine + heartbeat(vehicle))
    assert [m.get_type() for m in got] == ["BAD_DATA", "HEARTBEAT", "HEARTBEAT"]
    assert got[1].get_signed()
    unsigned = encoder(None, 0)
    assert [m.get_type() for m in ap._mav.parse_buffer(heartbeat(unsigned))] == ["BAD_DATA"]
    assert ap._mav.signing.reject_count == 2  # the forgery and the unsigned one


def test_agent_config_key_goes_to_pymavlink_and_is_refused_for_mavsdk(tmp_path):
    from agent import config as agent_config
    from agent.vehicle import make_autopilot
    from skynet.config import ConfigError
    from skynet.secrets import SecretFileError

    path = key_file(tmp_path)

    def cfg(backend):
        f = tmp_path / f"{backend}.toml"
        f.write_text(f'uav_id = 1\nsite = "s"\nmission = "m"\n[autopilot]\nbackend = "{backend}"\n'
                     f'signing_key_file = "{path}"\n')
        return agent_config.load(f)

    ap = make_autopilot(cfg("pymavlink"))
    assert ap._mav.signing.secret_key == KEY and ap._mav.signing.sign_outgoing
    with pytest.raises(ConfigError, match="cannot sign"):
        make_autopilot(cfg("mavsdk"))
    os.chmod(path, 0o640)
    with pytest.raises(SecretFileError, match="chmod 600"):
        make_autopilot(cfg("pymavlink"))
