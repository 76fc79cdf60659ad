"""The mesh refuses to be reachable without authentication, and bounds what a peer can send.

* An endpoint another machine could reach (anything but loopback) must be
  TLS with a CA, or the session is refused naming the endpoint, unless
  ``allow_insecure`` is set; then it warns at start and every minute.
* Every session caps a received message just above the largest legal one
  (a 32 MiB photo); Zenoh's default is 1 GiB.
* A STATE or CONTROL subscription refuses a payload larger than any small
  message before copying it out of Zenoh's buffer.
"""

from __future__ import annotations

import asyncio
import json
import logging
import pathlib
import tomllib

import pytest

from skynet import config
from skynet.mesh import (MAX_MESSAGE_BYTES, InsecureEndpoint, Mesh, MeshConfig, Mode, Policy, QoS,
                         insecure_endpoints)
from skynet.mesh import session as mesh_session
from skynet.wire import PHOTO_LIMIT, SMALL_LIMIT

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("listen", ["tcp/0.0.0.0:7447", "tcp/192.0.2.10:7447", "udp/[::]:7447",
                                    "tcp/gw.example.org:7447"])
def test_a_plain_endpoint_off_loopback_is_refused_naming_it(listen):
    with pytest.raises(InsecureEndpoint, match=listen.replace("[", r"\[").replace("]", r"\]")):
        MeshConfig(mode=Mode.ROUTER, listen=(listen,)).to_zenoh()
    with pytest.raises(InsecureEndpoint, match="connect"):
        MeshConfig(mode=Mode.CLIENT, connect=(listen,)).to_zenoh()


def test_loopback_and_tls_with_a_ca_are_accepted(tmp_path):
    for ep in ("tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447", "unixsock-stream//tmp/s"):
        assert insecure_endpoints(MeshConfig(mode=Mode.ROUTER, listen=(ep,)).to_zenoh()) == []
    with pytest.raises(InsecureEndpoint, match="TLS without a CA"):
        MeshConfig(mode=Mode.ROUTER, listen=("tls/0.0.0.0:7447",)).to_zenoh()
    conf = tmp_path / "tls.json5"
    conf.write_text(json.dumps({"mode": "router", "transport": {"link": {"tls": {
        "root_ca_certificate": str(tmp_path / "ca.pem")}}}}))
    z = MeshConfig(zenoh_config=conf, listen=("tls/0.0.0.0:7447",)).to_zenoh()
    assert insecure_endpoints(z) == []


def test_a_peer_given_no_endpoint_listens_on_loopback_only():
    z = MeshConfig(mode=Mode.PEER).to_zenoh()
    assert json.loads(z.get_json("listen/endpoints"))["peer"] == ["tcp/127.0.0.1:0"]
    assert insecure_endpoints(z) == []


def test_endpoints_from_a_zenoh_file_are_checked_too(tmp_path):
    conf = tmp_path / "open.json5"
    conf.write_text('{mode: "peer", listen: {endpoints: ["tcp/0.0.0.0:7448"]}}')
    with pytest.raises(InsecureEndpoint, match="0.0.0.0:7448"):
        MeshConfig(zenoh_config=conf).to_zenoh()


async def test_allow_insecure_opens_and_warns_at_start_and_every_period(monkeypatch, caplog):
    # 0.1 s stands in for the minute; the warning loop is the same code
    monkeypatch.setattr(mesh_session, "INSECURE_WARNING_PERIOD_S", 0.1)
    cfg = config.build(MeshConfig, {"mode": "peer", "listen": ["tcp/0.0.0.0:0"], "allow_insecure": True})
    with caplog.at_level(logging.WARNING, logger="skynet.mesh"):
        async with Mesh.open(cfg):
            await asyncio.sleep(0.35)
    warnings = [r for r in caplog.records if "allow_insecure" in r.getMessage()]
    assert len(warnings) >= 3 and "tcp/0.0.0.0:0" in warnings[0].getMessage()


def test_the_shipped_configs_are_the_secure_ones():
    for name in ("site.toml", "rcu.toml", "agent-uav1.toml"):
        mesh = tomllib.loads((ROOT / "deploy" / "etc" / name).read_text())["mesh"]
        for ep in (*mesh.get("listen", []), *mesh.get("connect", [])):
            assert ep.startswith("tls/"), f"deploy/etc/{name}: {ep}"
        role_config = pathlib.Path(mesh["zenoh_config"]).name     # what `skynet certs zenoh-config` writes
        assert role_config.startswith("zenoh-") and not mesh.get("allow_insecure", False), name
    for name in ("peer", "router", "client"):
        z = MeshConfig(zenoh_config=ROOT / "deploy" / "zenoh" / f"{name}.json5").to_zenoh()
        assert insecure_endpoints(z) == [], f"deploy/zenoh/{name}.json5 is reachable without TLS"


def test_every_session_caps_a_received_message_above_the_largest_legal_one():
    assert PHOTO_LIMIT < MAX_MESSAGE_BYTES <= PHOTO_LIMIT + 2 * 1024 * 1024
    for cfg in (MeshConfig(), MeshConfig(zenoh_config=ROOT / "deploy" / "zenoh" / "router.json5")):
        assert json.loads(cfg.to_zenoh().get_json("transport/link/rx/max_message_size")) == MAX_MESSAGE_BYTES


async def test_a_state_subscription_refuses_an_oversize_payload_before_copying(free_ports):
    a, b = free_ports(2)
    sender = MeshConfig(listen=(f"tcp/127.0.0.1:{a}",))
    receiver = MeshConfig(listen=(f"tcp/127.0.0.1:{b}",), connect=(f"tcp/127.0.0.1:{a}",))
    async with Mesh.open(sender) as tx, Mesh.open(receiver) as rx:
        sub = rx.subscribe("t/uav/*/state", QoS.STATE)
        big = rx.subscribe("t/photo/*", Policy.QUEUE, maxsize=4)
        await asyncio.sleep(0.5)                     # the subscriptions reach the sender
        tx.put("t/uav/2/state", b"\x00" * (SMALL_LIMIT + 1), QoS.STATE)
        tx.put("t/photo/1", b"\x01" * (MAX_MESSAGE_BYTES + 1024 * 1024), QoS.BULK)   # over the session cap
        tx.put("t/photo/2", b"ok", QoS.BULK)
        tx.put("t/uav/2/state", b"small", QoS.STATE)
        assert (await sub.recv(10)).payload == b"small"
        assert sub.rejected == 1                     # the oversize one was seen and refused
        assert (await big.recv(10)).payload == b"ok"  # the oversize photo never arrived
        assert big.received == 1
