"""Nothing is reachable from the site network without authentication.

On this machine's own non-loopback address (the site network of a real
deployment): a plain endpoint there is refused before the process starts,
and a peer without a certificate of the site CA reaches nothing of a secure
site listening there.
"""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys

import pytest

from skynet import certs, secure
from skynet.mesh import Mesh, MeshConfig, MeshOpenError, Mode, QueryTimeout

SITE = "bridge"


def site_address() -> str:
    """This machine's address on its network (not loopback), or skip."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.connect(("192.0.2.1", 9))         # no packet is sent: it picks the outgoing interface
        addr = s.getsockname()[0]
    except OSError:
        addr = ""
    finally:
        s.close()
    if not addr or addr.startswith("127."):
        pytest.skip("this machine has no non-loopback IPv4 address")
    return addr


def test_a_plain_gateway_on_the_site_network_refuses_to_start(tmp_path, free_port):
    ep = f"tcp/{site_address()}:{free_port}"
    site = tmp_path / "site.toml"
    site.write_text(f'site = "{SITE}"\n[mesh]\nlisten = ["{ep}"]\n[log]\ndir = "{tmp_path}"\n')
    r = subprocess.run([sys.executable, "-m", "skynet", "gateway", "--config", str(site)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert ep in r.stderr and "allow_insecure" in r.stderr
    with socket.socket() as probe:           # and nothing listens there
        assert probe.connect_ex((ep.split("/")[1].rsplit(":", 1)[0], free_port)) != 0


async def test_a_peer_without_a_site_certificate_reaches_nothing(tmp_path, free_ports):
    addr = site_address()
    port, = free_ports(1)
    site = certs.create_site(tmp_path / "certs", SITE, 1, sans={"gateway": [addr]})
    ep = f"tls/{addr}:{port}"
    router_file = secure.secure_config("gateway", site.dir, "router", [ep], [], SITE, tmp_path / "cfg")
    rcu_file = secure.secure_config("rcu", site.dir, "client", [], [ep], SITE, tmp_path / "cfg")
    async with Mesh.open(MeshConfig(zenoh_config=router_file)), \
            Mesh.open(MeshConfig(zenoh_config=rcu_file)) as rcu:
        async def plan(_key, _payload):
            return b"the real plan"

        rcu.queryable(f"skynet/{SITE}/plan/m1", plan)
        await asyncio.sleep(0.5)
        # positive control: a member of the site, over the same address, gets the plan
        member = secure.secure_config("uav1", site.dir, "peer", [], [ep], SITE, tmp_path / "member")
        async with Mesh.open(MeshConfig(zenoh_config=member)) as uav1:
            assert await uav1.request(f"skynet/{SITE}/plan/m1", timeout=10.0) == b"the real plan"
        # an attacker on the site network: plain tcp to the TLS port, then TLS without a client
        # certificate; each is turned away at the transport
        plain = MeshConfig(mode=Mode.CLIENT, connect=(f"tcp/{addr}:{port}",), allow_insecure=True,
                           open_timeout_s=5.0)
        with pytest.raises(MeshOpenError):
            await Mesh.connect(plain)
        stranger = certs.create_site(tmp_path / "stranger", SITE, 1)   # another CA's certificate
        foreign = secure.secure_config("uav1", stranger.dir, "peer", [], [ep], SITE, tmp_path / "foreign")
        try:
            intruder = await Mesh.connect(MeshConfig(zenoh_config=foreign, open_timeout_s=5.0))
        except MeshOpenError:
            return                                   # refused at the handshake
        try:
            with pytest.raises(QueryTimeout):
                await intruder.request(f"skynet/{SITE}/plan/m1", timeout=3.0)
        finally:
            await intruder.close()
