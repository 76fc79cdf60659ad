"""The RCU against a misbehaving drone, with a real ``skynet rcu`` process.

* On the authenticated mesh (skynet.certs, skynet.secure: mutual TLS and the
  ACL; a gateway router in this process, the RCU a client of it, uav1 and
  uav2 separate processes holding their own certificates): uav2 may query
  only ``uav/2/photo/*``; the photos it delivers claiming to be uav1's, on
  an unparseable key or on its own key, are refused and nothing is stored;
  uav1's genuine photo with the id uav2 tried to take is then stored.
* On the plain mesh: one mission flown twice (two flight nonces, the same
  camera indices) keeps every photo of both flights; a photo whose id is
  already stored with other bytes is not acknowledged as stored, so the
  agent's real Forwarder keeps it queued; a 1 MiB plan query payload leaves
  a bounded record in rcu.mcap; decompression bombs (a tiny 12000x12000 PNG,
  a JPEG header claiming 144 MP) are stored as sent, marked undetectable
  in the detection index, and never decoded (the RCU's peak RSS stays flat).

Run as a script, this file is a drone's mesh node: ``python
test_rcu_security.py ZENOH_CONFIG`` opens a skynet.mesh session from the
file, prints ``ready``, then for each stdin line ``send ID KEY HEXPAYLOAD``
queries KEY (retrying while nobody serves it, as the forwarder does) and
prints ``ack ID HEXREPLY`` or ``err ID TEXT``.
"""

from __future__ import annotations

import asyncio
import base64
import hashlib
import json
import pathlib
import signal
import sys
import time

from skynet import keys, messages
from skynet.mcaptopics import mesh_topic
from skynet.mesh import Mesh, MeshConfig, Mode, QoS, QueryTimeout, RemoteError

SITE = "bridge"
MISSION_ID = "bridge-ch6"
#: a photo query is answered within this once the RCU serves (fsync on a loaded machine: seconds)
REPLY_TIMEOUT_S = 30.0
#: the RCU's queryables reach the router a moment after "rcu ready"; a sender retries this long
SERVE_BUDGET_S = 60.0


async def _deliver(mesh: Mesh, key: str, payload: bytes) -> bytes:
    """Query ``key`` with ``payload`` until someone answers (the forwarder's retry)."""
    deadline = time.monotonic() + SERVE_BUDGET_S
    while True:
        try:
            return await mesh.request(key, payload, timeout=REPLY_TIMEOUT_S, qos=QoS.BULK)
        except QueryTimeout:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


async def _node(config: str) -> None:
    async with Mesh.open(MeshConfig(zenoh_config=pathlib.Path(config))) as mesh:
        print("ready", flush=True)
        while line := await asyncio.to_thread(sys.stdin.readline):
            cmd, qid, key, hexdata = line.split()
            assert cmd == "send"
            try:
                print(f"ack {qid} {(await _deliver(mesh, key, bytes.fromhex(hexdata))).hex()}", flush=True)
            except (QueryTimeout, RemoteError) as exc:
                print(f"err {qid} {exc}", flush=True)


if __name__ == "__main__":
    asyncio.run(_node(sys.argv[1]))
    sys.exit(0)

import pytest  # noqa: E402  (the node process above needs none of the test machinery)

from conftest import Proc, get_free_ports  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"

pytestmark = pytest.mark.timeout(300)


def photo(uav: int, seq: int, jpeg: bytes, *, photo_id: str | None = None, **kw) -> messages.Photo:
    """A photo of ``uav`` as its agent sends it; ``photo_id`` defaults to the old form mission/uav/seq."""
    base = dict(sender=f"uav{uav}", seq=seq, t_ns=time.time_ns(), uav_id=uav, photo_seq=seq,
                photo_id=photo_id or f"{MISSION_ID}/{uav}/{seq}", mission_id=MISSION_ID,
                capture_t_ns=time.time_ns(), lat_deg=-33.87, lon_deg=151.19, alt_amsl_m=35.0,
                pos_enu_m=(1.0, 2.0, 10.0), att_rpy_rad=(0.0, 0.0, 1.5), cam_pos_enu_m=(1.0, 2.0, 10.0),
                cam_quat_xyzw=(0.5, -0.5, 0.5, -0.5), intrinsics=(303.0, 337.0, 320.0, 240.0),
                width=640, height=480, jpeg=jpeg)
    base.update(kw)
    return messages.Photo(**base)


def jpeg_bytes(tag: str) -> bytes:
    """Distinct fake JPEG bytes per tag (detection is off: intake stores bytes, it does not decode)."""
    return b"\xff\xd8\xff" + hashlib.sha256(tag.encode()).digest() * 8 + b"\xff\xd9"


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> pathlib.Path:
    """A small plan of the mission, so the RCU serves at once instead of planning."""
    from rcu.planning.pipeline import plan_mission
    from skynet.mission import load_mission

    p = tmp_path_factory.mktemp("plan") / "plan.json"
    p.write_text(plan_mission(load_mission(MISSION), particles=10, iterations=5).to_json())
    return p


def _rcu_config(tmp: pathlib.Path, mesh_table: str) -> pathlib.Path:
    cfg = tmp / "rcu.toml"
    cfg.write_text(f"""site = "{SITE}"
store = "{tmp / 'store'}"
mesh_retry_s = 0.5
[mesh]
{mesh_table}
open_timeout_s = 20.0
[detect]
enabled = false
[linkmon]
enabled = false
""")
    return cfg


def _start_rcu(spawn, cfg: pathlib.Path, plan_file: pathlib.Path):
    return spawn(sys.executable, "-m", "skynet", "rcu", "--config", str(cfg), "--plan", str(plan_file))


async def _stop(rcu) -> int:
    rcu.popen.send_signal(signal.SIGTERM)
    return await asyncio.to_thread(rcu.popen.wait, 90)


_qids = iter(range(1_000_000))


def _send(node: Proc, p: messages.Photo, key: str | None = None) -> messages.PhotoAck:
    """``node`` delivers ``p`` on ``key`` (default: its own photo key); the PhotoAck."""
    key = key or keys.uav_photo(SITE, p.uav_id, p.photo_seq)
    qid = f"q{next(_qids)}"
    node.send(f"send {qid} {key} {p.encode().hex()}")
    line = node.wait_line(f"ack {qid} ", SERVE_BUDGET_S + REPLY_TIMEOUT_S + 30)
    return messages.PhotoAck.decode(bytes.fromhex(line.split()[2]))


# --------------------------------------------------------------------------- authenticated mesh


async def test_uav2_cannot_deliver_photos_as_uav1_on_the_secure_mesh(spawn, tmp_path, plan_file) -> None:
    from rcu.intake import PhotoStore
    from skynet import certs, secure

    site = certs.create_site(tmp_path / "certs", SITE, 2)
    conf = tmp_path / "config"
    (port,) = get_free_ports(1)
    gw_ep = f"tls/127.0.0.1:{port}"
    gw = secure.secure_config("gateway", site.dir, "router", [gw_ep], [], SITE, conf)
    rcu_json = secure.secure_config("rcu", site.dir, "client", [], [gw_ep], SITE, conf)
    uav = {n: secure.secure_config(f"uav{n}", site.dir, "client", [], [gw_ep], SITE, conf) for n in (1, 2)}
    async with Mesh.open(MeshConfig(zenoh_config=gw)):
        rcu = _start_rcu(spawn, _rcu_config(tmp_path, f'zenoh_config = "{rcu_json}"'), plan_file)
        await rcu.await_line("rcu ready", 90)
        uav1, uav2 = (spawn(sys.executable, __file__, str(uav[n])) for n in (1, 2))
        for node in (uav1, uav2):
            await node.await_line("ready", 60)

        # positive control: uav2's own photo reaches the RCU and is stored, so the
        # refusals below are the RCU's, not the ACL's
        own = await asyncio.to_thread(_send, uav2, photo(2, 3, jpeg_bytes("uav2 own")))
        assert own.stored and not own.duplicate

        target = f"{MISSION_ID}/1/7"
        forged = photo(1, 7, jpeg_bytes("forged"))                  # claims uav1 in every field
        # on a key uav2 may query that does not parse as a photo key
        a = await asyncio.to_thread(_send, uav2, forged, f"skynet/{SITE}/uav/2/photo/x")
        assert not a.stored and "not a photo key" in a.message, a
        # on its own, valid key: uav_id 2 as the key says, but uav1's sender and photo id
        b = await asyncio.to_thread(_send, uav2, photo(2, 7, jpeg_bytes("forged"), sender="uav1",
                                                       photo_id=target))
        assert not b.stored and "sender 'uav1'" in b.message, b
        c = await asyncio.to_thread(_send, uav2, photo(2, 7, jpeg_bytes("forged"), photo_id=target))
        assert not c.stored and "does not name the key's uav 2" in c.message, c
        # uav1's genuine photo with that id is stored: no conflict with a forgery
        real = photo(1, 7, jpeg_bytes("uav1 real"))
        ok = await asyncio.to_thread(_send, uav1, real)
        assert ok.stored and not ok.duplicate and ok.sha256 == hashlib.sha256(real.jpeg).hexdigest()
        assert await _stop(rcu) == 0
    assert "refused" in rcu.stderr and "WARNING" in rcu.stderr
    with PhotoStore(tmp_path / "store") as st:
        assert sorted(st.photo_ids()) == sorted([target, f"{MISSION_ID}/2/3"])
        assert st.get(target).jpeg == real.jpeg and st.record(target).uav_id == 1


# --------------------------------------------------------------------------- plain mesh


async def test_one_mission_flown_twice_keeps_every_photo_and_a_conflict_stays_queued(
        spawn, free_port, tmp_path, plan_file) -> None:
    from agent.forwarder import Forwarder, PhotoQueue
    from rcu.intake import PhotoStore

    router = MeshConfig(mode=Mode.ROUTER, listen=(f"tcp/127.0.0.1:{free_port}",))
    async with Mesh.open(router) as mesh:
        rcu = _start_rcu(spawn, _rcu_config(tmp_path, f'connect = ["tcp/127.0.0.1:{free_port}"]'), plan_file)
        await rcu.await_line("rcu ready", 90)
        # two flights of uav1 (agent starts with nonces f1, f2), camera indices 0..2 each
        flights = {f: [photo(1, i, jpeg_bytes(f"{f}/{i}"), photo_id=f"{MISSION_ID}/1/{f}/{i}") for i in range(3)]
                   for f in ("f1a9", "f2c4")}
        queue = PhotoQueue(tmp_path / "queue", budget_bytes=1 << 20)
        fwd = Forwarder(queue, mesh, SITE, 1, timeout_s=REPLY_TIMEOUT_S, retry_s=0.2)
        task = asyncio.create_task(fwd.run())
        try:
            for f in flights.values():
                for p in f:
                    queue.put(p.encode())
            deadline = time.monotonic() + SERVE_BUDGET_S + 6 * REPLY_TIMEOUT_S
            while len(queue):                  # acknowledged as stored, one by one
                assert time.monotonic() < deadline, fwd.last_error
                await asyncio.sleep(0.1)
            assert fwd.acked == 6
            # the old id form: flight 2's index 0 has flight 1's id, with other bytes
            clash = photo(1, 0, jpeg_bytes("second sortie"), photo_id=f"{MISSION_ID}/1/0")
            first = photo(1, 0, jpeg_bytes("first sortie"), photo_id=f"{MISSION_ID}/1/0")
            queue.put(first.encode())
            while len(queue):
                assert time.monotonic() < deadline, fwd.last_error
                await asyncio.sleep(0.1)
            refused_before = fwd.failures
            queue.put(clash.encode())
            while fwd.failures < refused_before + 2 and fwd.acked == 7:   # refused twice, or acked
                assert time.monotonic() < deadline, fwd.last_error
                await asyncio.sleep(0.1)
            assert fwd.acked == 7, "the conflicting photo was acknowledged as stored: the drone deleted it"
            assert len(queue) == 1 and "conflict" in fwd.last_error   # kept at the head of the queue
        finally:
            task.cancel()
        # every photo of both flights is served back as stored (a resend is a duplicate of the same bytes)
        for f in flights.values():
            for p in f:
                key = keys.uav_photo(SITE, 1, p.photo_seq)
                ack = messages.PhotoAck.decode(await _deliver(mesh, key, p.encode()))
                assert ack.stored and ack.duplicate and ack.sha256 == hashlib.sha256(p.jpeg).hexdigest()
        assert await _stop(rcu) == 0
    with PhotoStore(tmp_path / "store") as st:
        assert st.count() == 7
        for p in [*flights["f1a9"], *flights["f2c4"], first]:
            assert st.get(p.photo_id).jpeg == p.jpeg
    counters = _mcap_counters(tmp_path / "store" / "rcu.mcap")
    assert counters["conflicts"] >= 2 and counters["stored"] == 7


async def test_a_1_mib_plan_query_payload_leaves_a_bounded_log(spawn, free_port, tmp_path, plan_file) -> None:
    from mcap.reader import make_reader

    router = MeshConfig(mode=Mode.ROUTER, listen=(f"tcp/127.0.0.1:{free_port}",))
    big = bytes(range(256)) * 4096                    # 1 MiB
    async with Mesh.open(router) as mesh:
        rcu = _start_rcu(spawn, _rcu_config(tmp_path, f'connect = ["tcp/127.0.0.1:{free_port}"]'), plan_file)
        await rcu.await_line("rcu ready", 90)
        plan = await _deliver(mesh, keys.plan(SITE, MISSION_ID), big)
        assert plan == plan_file.read_bytes()        # still answered
        assert await _stop(rcu) == 0
    on_key, longest = [], 0
    with (tmp_path / "store" / "rcu.mcap").open("rb") as fh:
        for _schema, channel, msg in make_reader(fh).iter_messages():
            if not channel.topic.endswith("/scene"):  # the plan drawn for Foxglove's 3D panel: ~60 KB
                longest = max(longest, len(msg.data))
            if channel.topic == mesh_topic(keys.plan(SITE, MISSION_ID), "rcu"):  # /rcu/plan/M
                # a query that is no message is kept whole as skynet.Undecodable (base64)
                on_key.append(base64.b64decode(json.loads(msg.data)["data"]))
    # one record of the query, its head only: a few hundred bytes tell an operator what came
    assert len(on_key) == 1 and 0 < len(on_key[0]) <= 1024 and big.startswith(on_key[0])
    # no record anywhere near the payload: the plan's own reply is logged as its size only,
    # a log line is a few hundred bytes
    assert longest < 16 * 1024, longest
    assert f"{len(big)} bytes" in rcu.stderr


def _peak_rss_mb(pid: int) -> float:
    """The process's peak resident set (VmHWM), MB."""
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"/proc/{pid}/status has no VmHWM")


async def test_decompression_bombs_are_stored_but_never_decoded_by_the_rcu(
        spawn, free_port, tmp_path, plan_file) -> None:
    import sqlite3

    from rcu.intake import PhotoStore
    from test_detect import jpeg_claiming, png_bomb

    router = MeshConfig(mode=Mode.ROUTER, listen=(f"tcp/127.0.0.1:{free_port}",))
    cfg = _rcu_config(tmp_path, f'connect = ["tcp/127.0.0.1:{free_port}"]').read_text()
    cfg_path = tmp_path / "rcu-detect.toml"
    cfg_path.write_text(cfg.replace("[detect]\nenabled = false", "[detect]\nenabled = true"))
    bombs = [photo(1, 1, png_bomb(12_000)), photo(1, 2, jpeg_claiming(12_000, 12_000))]
    async with Mesh.open(router) as mesh:
        rcu = spawn(sys.executable, "-m", "skynet", "rcu", "--config", str(cfg_path), "--plan", str(plan_file),
                    "--mission", str(MISSION))
        await rcu.await_line("rcu ready", 90)
        before_mb = _peak_rss_mb(rcu.pid)
        for p in bombs:
            ack = messages.PhotoAck.decode(await _deliver(mesh, keys.uav_photo(SITE, 1, p.photo_seq), p.encode()))
            assert ack.stored and not ack.duplicate           # intake keeps the drone's data as it came
        index = tmp_path / "store" / "detections.sqlite"
        deadline = time.monotonic() + 120                      # two detection attempts on a loaded machine
        rows: list = []
        while len(rows) < 2:
            assert time.monotonic() < deadline, rcu.stderr
            await asyncio.sleep(0.2)
            if index.exists():
                db = sqlite3.connect(f"file:{index}?mode=ro", uri=True)
                rows = list(db.execute("SELECT photo_id, n, error FROM detection ORDER BY rowid"))
                db.close()
        grew_mb = _peak_rss_mb(rcu.pid) - before_mb
        assert await _stop(rcu) == 0
    # marked undetectable, with the reason; nothing found
    assert [(r[0], r[1]) for r in rows] == [(p.photo_id, 0) for p in bombs]
    assert "not a JPEG" in rows[0][2] and "not decoded" in rows[1][2], rows
    # a decode of 12000 x 12000 needs 144 MB as grey bytes (576 MB as float32): 64 MB is far below
    assert grew_mb < 64, grew_mb
    with PhotoStore(tmp_path / "store") as st:
        assert [st.get(p.photo_id).jpeg == p.jpeg for p in bombs] == [True, True]


def _mcap_counters(path: pathlib.Path) -> dict:
    import json

    from mcap.reader import make_reader

    with path.open("rb") as fh:
        for _schema, channel, msg in make_reader(fh).iter_messages():
            if channel.topic == "/rcu/counters":
                return json.loads(msg.data)
    raise AssertionError(f"{path}: no /rcu/counters")
