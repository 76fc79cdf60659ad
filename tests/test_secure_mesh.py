"""Authenticated mesh: mutual TLS and the ACL of skynet/acl.py, with real
Zenoh processes on loopback.

Topology (one per module): a ``gateway`` router, a ``gcs`` peer and a
``uav1`` peer (both listening and connected to the router, the gcs to uav1 too) and an ``rcu``
client of the router, all with the secure configs of skynet/secure.py.
Intruders connect to the router *and* straight to the peers' listeners, so
both the router's and the peers' enforcement are exercised. Negative
assertions wait for a positive control first (genuine traffic that takes
the same path), then a bounded number of further genuine samples.

Run as a script, this file is the node process: ``python test_secure_mesh.py
CONFIG`` opens a session from CONFIG (through MeshConfig.zenoh_config, as
the services do), prints ``ready``, and executes commands read from stdin
(see :func:`_node`).
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import time

if __name__ != "__main__":
    import pytest
    import zenoh

    from conftest import Proc, get_free_ports
    from skynet import acl, certs, secure

SITE = "bridge"
K = f"skynet/{SITE}"


# --------------------------------------------------------------------------- node process


def _node(config: str) -> None:
    """Commands (one per line): ``sub NAME KEYEXPR``; ``every KEY PAYLOAD``
    (put every 20 ms, forever); ``queryable KEYEXPR REPLY``; ``get ID KEY
    TIMEOUT [PAYLOAD]`` (prints ``reply ID ok|err PAYLOAD`` per reply, then
    ``done ID N``); ``token KEY``; ``alive NAME KEYEXPR`` (liveliness with
    history: ``alive NAME KEY``); ``links`` (``links N``: peers + routers)."""
    import threading

    import zenoh

    from skynet.mesh import MeshConfig

    zenoh.init_log_from_env_or("error")
    session = zenoh.open(MeshConfig(zenoh_config=pathlib.Path(config)).to_zenoh())
    keep: list = []
    out_lock = threading.Lock()

    def say(line: str) -> None:
        with out_lock:
            print(line, flush=True)

    say("ready")
    for raw in sys.stdin:
        cmd, *a = raw.split()
        if cmd == "sub":
            name = a[0]
            keep.append(session.declare_subscriber(
                a[1], lambda s, n=name: say(f"sample {n} {s.key_expr} {s.payload.to_bytes().decode()}")))
            say(f"ok sub {name}")
        elif cmd == "every":
            key, payload = a

            def loop(key: str = key, payload: str = payload) -> None:
                pub = session.declare_publisher(key)
                while True:
                    pub.put(payload)
                    time.sleep(0.02)
            threading.Thread(target=loop, daemon=True).start()
            say(f"ok every {key}")
        elif cmd == "queryable":
            reply = a[1].encode()
            keep.append(session.declare_queryable(a[0], lambda q, r=reply: q.reply(q.key_expr, r)))
            say(f"ok queryable {a[0]}")
        elif cmd == "get":
            qid, key, timeout = a[0], a[1], float(a[2])
            payload = a[3].encode() if len(a) > 3 else None
            n = 0
            for r in session.get(key, payload=payload, timeout=timeout):
                n += 1
                if r.ok is not None:
                    say(f"reply {qid} ok {r.ok.payload.to_bytes().decode()}")
                else:
                    say(f"reply {qid} err {r.err.payload.to_bytes().decode()}")
            say(f"done {qid} {n}")
        elif cmd == "token":
            keep.append(session.liveliness().declare_token(a[0]))
            say(f"ok token {a[0]}")
        elif cmd == "alive":
            name = a[0]
            keep.append(session.liveliness().declare_subscriber(
                a[1], lambda s, n=name: say(f"alive {n} {s.key_expr}"), history=True))
            say(f"ok alive {name}")
        elif cmd == "links":
            say(f"links {len(list(session.info.peers_zid())) + len(list(session.info.routers_zid()))}")
    session.close()


if __name__ == "__main__":
    _node(sys.argv[1])
    sys.exit(0)


# --------------------------------------------------------------------------- fixtures


def _start(config: pathlib.Path, procs: list) -> "Proc":
    p = Proc([sys.executable, __file__, str(config)])
    procs.append(p)
    p.wait_line("ready", 30)
    return p


def _cmd(p: "Proc", line: str, ok: str | None = None) -> str:
    p.send(line)
    return p.wait_line(ok or f"ok {line.split()[0]}", 30)


_qids = iter(range(1_000_000))


def _ask(p: "Proc", key: str, timeout_s: float = 3.0, payload: str = "") -> list[str]:
    """Query ``key`` from node ``p``; the replies as ``ok TEXT`` / ``err TEXT``."""
    qid = f"q{next(_qids)}"
    p.send(f"get {qid} {key} {timeout_s} {payload}".rstrip())
    p.wait_line(f"done {qid} ", timeout_s + 30)
    return [ln.split(" ", 2)[2] for ln in p.lines if ln.startswith(f"reply {qid} ")]


def _ask_until(p: "Proc", key: str, expect: str, budget_s: float = 30.0, payload: str = "") -> None:
    """Positive control: query until the only reply is ``expect`` (declarations
    propagate asynchronously), within ``budget_s``."""
    deadline = time.monotonic() + budget_s
    while True:
        got = _ask(p, key, 2.0, payload)
        if got == [expect]:
            return
        assert not got, f"{key}: unexpected replies {got}"
        assert time.monotonic() < deadline, f"{key}: no reply {expect!r} within {budget_s} s"


class Site:
    def __init__(self, base: pathlib.Path, procs: list) -> None:
        self.base = base
        self.procs = procs
        self.certs = certs.create_site(base / "certs", SITE, 3)
        self.foreign = certs.create_site(base / "foreign", SITE, 3)
        self.port = dict(zip(("gateway", "gcs", "uav1"), get_free_ports(3)))
        self.ep = {r: f"tls/127.0.0.1:{p}" for r, p in self.port.items()}
        conf = base / "config"
        self.conf = conf
        gw = secure.secure_config("gateway", self.certs.dir, "router", [self.ep["gateway"]], [], SITE, conf)
        # the gcs dials uav1 too: peers meet on the links their configs dial (skynet/mesh/config.py)
        gcs = secure.secure_config("gcs", self.certs.dir, "peer", [self.ep["gcs"]],
                                   [self.ep["gateway"], self.ep["uav1"]], SITE, conf)
        u1 = secure.secure_config("uav1", self.certs.dir, "peer", [self.ep["uav1"]], [self.ep["gateway"]], SITE, conf)
        rcu = secure.secure_config("rcu", self.certs.dir, "client", [], [self.ep["gateway"]], SITE, conf)
        self.gateway = _start(gw, procs)
        self.gcs, self.uav1, self.rcu = (_start(c, procs) for c in (gcs, u1, rcu))
        _cmd(self.uav1, f"queryable {K}/uav/1/cmd ack-uav1")
        _cmd(self.uav1, f"token {K}/alive/uav/1")
        _cmd(self.uav1, f"every {K}/uav/1/state genuine")
        _cmd(self.rcu, f"queryable {K}/plan/m1 real-plan")
        _cmd(self.rcu, f"queryable {K}/uav/*/photo/* photo-ack")
        _cmd(self.rcu, f"token {K}/alive/rcu/0")
        _cmd(self.gcs, f"sub state {K}/uav/*/state")
        self.gcs.wait_line(f"sample state {K}/uav/1/state genuine", 30)  # linked
        # the rcu (a client behind the router) answers: the whole mesh is up. (Not
        # liveliness: Zenoh 1.10 peers sometimes miss a peer's token, tcp or tls.)
        _ask_until(self.gcs, f"{K}/plan/m1", "ok real-plan")

    def intruder(self, name: str, conf: dict) -> "Proc":
        path = self.conf / f"intruder-{name}.json5"
        path.write_text(json.dumps(conf))
        return _start(path, self.procs)

    def config_of(self, role: str, *, acl_on: bool, connect: list[str]) -> dict:
        """A role's secure config as a dict (a rogue edits its own config)."""
        c = json.loads(secure.render(role, self.certs.dir, mode="peer", listen=[], connect=connect,
                                     site=SITE, uavs=3))
        if not acl_on:
            c.pop("access_control")
        return c


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    procs: list = []
    try:
        yield Site(tmp_path_factory.mktemp("secure"), procs)
    finally:
        for p in procs:
            p.kill()


def _all_eps(site: Site) -> list[str]:
    return [site.ep["gateway"], site.ep["gcs"], site.ep["uav1"]]


def _no_forged_state(site: Site, forged: str, control: str, n: int = 25) -> None:
    """Wait for ``n`` genuine samples ``control`` at gcs after now; fail on ``forged``."""
    got = 0
    deadline = time.monotonic() + 30
    while got < n:
        line = site.gcs.wait_line("sample state", max(deadline - time.monotonic(), 0.1))
        assert not line.endswith(forged), f"forged sample reached the subscriber: {line}"
        if line.endswith(control):
            got += 1


# --------------------------------------------------------------------------- tests


def test_peer_without_certificate_or_from_another_ca_cannot_join(site):
    base = site.config_of("uav1", acl_on=False, connect=_all_eps(site))
    nocert = json.loads(json.dumps(base))
    tls = nocert["transport"]["link"]["tls"]
    for k in ("listen_private_key", "listen_certificate", "connect_private_key", "connect_certificate"):
        tls.pop(k)
    foreign = json.loads(json.dumps(base))  # trusts our CA, but its uav1 cert is another CA's
    ftls = foreign["transport"]["link"]["tls"]
    for side in ("listen", "connect"):
        ftls[f"{side}_private_key"] = str(site.foreign.key("uav1"))
        ftls[f"{side}_certificate"] = str(site.foreign.cert("uav1"))
    plain = json.loads(json.dumps(base))  # no TLS at all: tcp to the TLS listeners
    plain["connect"]["endpoints"] = [e.replace("tls/", "tcp/") for e in _all_eps(site)]
    plain["transport"]["link"].pop("tls")
    intruders = {name: site.intruder(name, c) for name, c in
                 (("nocert", nocert), ("foreign", foreign), ("plain", plain))}
    for name, p in intruders.items():
        _cmd(p, f"every {K}/uav/1/state intruder-{name}")
    # positive control: genuine uav1 samples keep arriving on the same subscriber
    _no_forged_state(site, "intruder-", "genuine")
    for name, p in intruders.items():
        assert _cmd(p, "links", "links") == "links 0", f"{name} opened a link"
        p.kill()


def test_uav2_certificate_cannot_publish_uav1_state_nor_answer_plan(site):
    # a rogue with a genuine uav2 certificate and no ACL of its own, linked to all
    rogue = site.intruder("rogue-state", site.config_of("uav2", acl_on=False, connect=_all_eps(site)))
    _cmd(rogue, f"queryable {K}/plan/** forged-plan")
    _cmd(rogue, f"every {K}/uav/2/state own")
    _cmd(rogue, f"every {K}/uav/1/state forged")
    site.gcs.wait_line(f"sample state {K}/uav/2/state own", 30)  # positive control: it is in
    _no_forged_state(site, "forged", "own")
    assert int(_cmd(rogue, "links", "links").split()[1]) >= 1
    # the real plan arrives; the forged one never does (at uav1 directly or via the router)
    _ask_until(site.uav1, f"{K}/plan/m1", "ok real-plan")
    for _ in range(3):
        assert _ask(site.uav1, f"{K}/plan/m1") == ["ok real-plan"]
    rogue.kill()


def test_gcs_can_command_uav1_but_uav2_cannot(site):
    _ask_until(site.gcs, f"{K}/uav/1/cmd", "ok ack-uav1")
    rogue = site.intruder("rogue-cmd", site.config_of("uav2", acl_on=False, connect=_all_eps(site)))
    # positive control: the rogue is linked and may fetch the plan, so a refusal
    # below is the ACL's doing, not a missing route
    _ask_until(rogue, f"{K}/plan/m1", "ok real-plan")
    assert _ask(rogue, f"{K}/uav/1/cmd") == []
    # photo intake: uav1 delivers its own photo; uav2 cannot deliver one as uav1
    _ask_until(site.uav1, f"{K}/uav/1/photo/7", "ok photo-ack", payload="jpegbytes")
    assert _ask(rogue, f"{K}/uav/1/photo/7", payload="fakebytes") == []
    rogue.kill()


def test_a_stolen_rcu_certificate_cannot_command_a_uav(site):
    _ask_until(site.gcs, f"{K}/uav/1/cmd", "ok ack-uav1")             # the command path works
    rogue = site.intruder("rogue-rcu", site.config_of("rcu", acl_on=False, connect=_all_eps(site)))
    # positive control: the rogue is linked and what the rcu role may do (publish results) flows
    _cmd(site.gcs, f"sub stolen {K}/rcu/detection/9/*")
    _cmd(rogue, f"every {K}/rcu/detection/9/1 from-stolen-key")
    site.gcs.wait_line(f"sample stolen {K}/rcu/detection/9/1 from-stolen-key", 30)
    assert _ask(rogue, f"{K}/uav/1/cmd") == []
    rogue.kill()


def test_uav2_is_not_sent_what_it_may_not_read(site):
    # least privilege on reading too: RCU results reach the gcs, never uav2
    _cmd(site.gcs, f"sub results {K}/rcu/**")
    _cmd(site.rcu, f"every {K}/rcu/detection/1/7 defect")
    rogue = site.intruder("rogue-read", site.config_of("uav2", acl_on=False, connect=_all_eps(site)))
    # (a subscription to skynet/bridge/** would get nothing at all: a rule must
    # include the whole declared key expression)
    _cmd(rogue, f"sub results {K}/rcu/**")
    _cmd(rogue, f"sub state {K}/uav/*/state")
    rogue.wait_line(f"sample state {K}/uav/1/state genuine", 30)  # positive control: it may read state
    n = 0
    deadline = time.monotonic() + 30
    while n < 25:  # 25 results delivered to the gcs while uav2 was subscribed
        site.gcs.wait_line(f"sample results {K}/rcu/detection/1/7 defect", max(deadline - time.monotonic(), 0.1))
        n += 1
    rogue.send("links")
    rogue.wait_line("links", 30)
    assert not [ln for ln in rogue.lines if ln.startswith("sample results")]
    rogue.kill()


async def test_skynet_mesh_opens_with_a_secure_config(tmp_path):
    # the services' path: MeshConfig.zenoh_config, endpoints overridden by the fields
    from skynet.mesh import Mesh, MeshConfig, QueryTimeout

    s = certs.create_site(tmp_path / "c", SITE, 1)
    p_uav, p_gcs = get_free_ports(2)
    f_uav = secure.secure_config("uav1", s.dir, "peer", ["tls/127.0.0.1:1"], [], SITE, tmp_path)
    f_gcs = secure.secure_config("gcs", s.dir, "peer", [], [], SITE, tmp_path)
    uav_cfg = MeshConfig(zenoh_config=f_uav, listen=(f"tls/127.0.0.1:{p_uav}",))
    gcs_cfg = MeshConfig(zenoh_config=f_gcs, listen=(f"tls/127.0.0.1:{p_gcs}",),
                         connect=(f"tls/127.0.0.1:{p_uav}",))

    async def on_cmd(key: str, payload: bytes | None) -> bytes:
        return b"ack:" + (payload or b"")

    async with Mesh.open(uav_cfg) as uav, Mesh.open(gcs_cfg) as gcs:
        uav.queryable(f"{K}/uav/1/cmd", on_cmd)
        deadline = time.monotonic() + 30
        while True:
            try:
                assert await gcs.request(f"{K}/uav/1/cmd", b"hold", timeout=2.0) == b"ack:hold"
                break
            except QueryTimeout:  # the queryable's declaration is still on its way
                if time.monotonic() > deadline:
                    raise


async def test_a_node_refuses_to_start_beside_the_ca_key(tmp_path):
    # a site made by the CLI, then the CA key copied back beside the node keys
    from skynet.mesh import Mesh, MeshConfig, MeshOpenError

    d = tmp_path / "certs"
    r = subprocess.run([sys.executable, "-m", "skynet", "certs", "init", str(d), "--site", SITE, "--uavs", "1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert not (d / "ca.key").exists()
    f_uav = secure.secure_config("uav1", d, "peer", ["tls/127.0.0.1:1"], [], SITE, tmp_path)
    (d / "ca.key").write_bytes((tmp_path / "certs-ca-private" / "ca.key").read_bytes())
    with pytest.raises(MeshOpenError, match="ca.key"):
        async with Mesh.open(MeshConfig(zenoh_config=f_uav)):
            pass
    with pytest.raises(secure.SecureConfigError, match="ca.key"):
        secure.secure_config("uav1", d, "peer", ["tls/127.0.0.1:1"], [], SITE, tmp_path)


# --------------------------------------------------------------------------- ACL and configs


def test_acl_is_valid_zenoh_config_and_least_privilege():
    a = acl.access_control(SITE, 3)
    conf = zenoh.Config()
    conf.insert_json5("access_control", json.dumps(a))  # Zenoh accepts the schema
    assert a["default_permission"] == "deny" and a["enabled"] is True
    assert {s["id"]: s["cert_common_names"] for s in a["subjects"]} == {
        r: [r] for r in ("uav1", "uav2", "uav3", "gateway", "rcu", "gcs")}
    for rule in a["rules"]:
        for k in rule["key_exprs"]:
            zenoh.KeyExpr(k)
    ingress_put = {r for rule in a["rules"] if "put" in rule["messages"] and rule["flows"] == ["ingress"]
                   for r in rule["key_exprs"] if rule["id"].startswith("uav2-")}
    # a UAV publishes its own state and status, and the link monitor's keys: nothing else
    assert {k for k in ingress_put if "/uav/" in k} == {f"{K}/uav/2/state", f"{K}/uav/2/status"}
    assert not any("uav/1" in k or k.endswith("/**") for k in ingress_put)
    answer = {r["id"].split("-")[0] for r in a["rules"]
              if "declare_queryable" in r["messages"] and r["flows"] == ["ingress"]
              and any(k in (f"{K}/plan/**", f"{K}/**") for k in r["key_exprs"])}
    assert answer == {"rcu", "gateway"}  # gateway: relay only (see docs/security.md)
    cmd_query = {r["id"].split("-")[0] for r in a["rules"]
                 if r["messages"] == ["query"] and any(k == f"{K}/uav/*/cmd" for k in r["key_exprs"])}
    assert cmd_query == {"gcs"}             # a stolen RCU key (internet-facing) commands nothing
    rcu_reads = {k for r in a["rules"] if r["id"].startswith("rcu-") and "declare_subscriber" in r["messages"]
                 for k in r["key_exprs"]}
    assert f"{K}/**" not in rcu_reads and not any(k.startswith(f"{K}/uav/") for k in rcu_reads)


def test_secure_config_rejects_plain_endpoints_and_unknown_roles(tmp_path):
    s = certs.create_site(tmp_path / "c", SITE, 2)
    with pytest.raises(secure.SecureConfigError, match="tls"):
        secure.secure_config("uav1", s.dir, "peer", ["tcp/127.0.0.1:1"], [], SITE, tmp_path)
    with pytest.raises(secure.SecureConfigError, match="uav3"):
        secure.secure_config("uav3", s.dir, "peer", [], [], SITE, tmp_path)
    p = secure.secure_config("uav2", s.dir, "peer", ["tls/127.0.0.1:1"], [], SITE, tmp_path)
    conf = json.loads(p.read_text())
    assert conf["transport"]["link"]["tls"]["enable_mtls"] is True
    assert conf["transport"]["link"]["tls"]["close_link_on_expiration"] is True  # no link outlives its certificate
    assert conf["transport"]["link"]["protocols"] == ["tls"]  # never dials a plain tcp/ locator
    assert {x["id"] for x in conf["access_control"]["subjects"]} == {"uav1", "uav2", "gateway", "rcu", "gcs"}
    zenoh.Config.from_file(str(p))


def test_deploy_examples_and_docs_match_the_code():
    root = pathlib.Path(__file__).resolve().parents[1]
    for name, text in secure.examples().items():
        path = root / "deploy" / "zenoh" / name
        assert path.read_text() == text, f"{path} is stale: run python -m skynet.secure"
        zenoh.Config.from_file(str(path))
    doc = (root / "docs" / "security.md").read_text()
    assert secure.docs_block() in doc, "docs/security.md is stale: run python -m skynet.secure"
    readme = (root / "README.md").read_text()
    assert secure.docs_block() in readme, "README.md's ACL table is stale: paste secure.docs_block()"
