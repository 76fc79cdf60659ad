"""The RCU daemon as a real ``skynet rcu`` subprocess, a client of a router
that this test process opens on a free port (the gateway's role).

Run 1 (detection off): the plan query is answered; the same photo twice is
stored once (the second ack says duplicate); a malformed payload gets an
error reply, a photo on another UAV's key an ack that refuses it, and the
daemon keeps serving; SIGTERM exits 0 with a readable
rcu.mcap. Run 2 on the same store (detection on): the photo is still there
(a re-send is a duplicate), the photo stored in run 1 but never detected is
detected now, and three new photos of the rendered defect sent faster than
detection (queue of 1: overflow) are all detected; the Detections arrive on skynet/{site}/rcu/detection/{uav}/{seq} located near
the true defect.
"""

from __future__ import annotations

import io
import math
import pathlib
import signal
import sys
import time

import numpy as np
import pytest

from skynet import keys, messages
from skynet.mesh import Mesh, MeshConfig, Mode, Policy, QoS, RemoteError

ROOT = pathlib.Path(__file__).resolve().parents[1]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"
SITE = "bridge"

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def rendered() -> tuple[messages.Photo, tuple[float, float, float]]:
    """A 640x480 photo of one synthetic defect from 3 m, and the defect's ENU position."""
    from PIL import Image

    from skynet.mission import load_mission
    from sitl.camera import CameraModel, SiteCamera
    from sitl.world import World
    from skynet.pinhole import camera_rotation_enu, matrix_to_quat_xyzw

    m = load_mission(MISSION)
    world = World.from_mission(m, seed=3)
    d = next(d for d in world.defects if d.kind.value == "spall")
    surf = world.site.surfaces[d.surface]
    p = np.asarray(d.pos_enu_m, float)
    normal = world.site.normal_at(d.surface, np.asarray(d.uv_m))
    pos = p + 3.0 * normal
    rot = camera_rotation_enu(math.atan2(-normal[1], -normal[0]), math.asin(np.clip(-normal[2], -1, 1)))
    model = CameraModel()
    img = SiteCamera(world, "/nonexistent", model).render(pos, rot, np.random.default_rng(0))
    buf = io.BytesIO()
    Image.fromarray(img, "RGB").save(buf, "JPEG", quality=90)
    assert surf is not None
    photo = messages.Photo(
        sender="uav1", seq=1, t_ns=time.time_ns(), uav_id=1, photo_seq=1, photo_id="bridge-ch6/1/1",
        mission_id="bridge-ch6", capture_t_ns=time.time_ns(), lat_deg=-33.87, lon_deg=151.19, alt_amsl_m=35.0,
        pos_enu_m=tuple(map(float, pos)), att_rpy_rad=(0.0, 0.0, 0.0), cam_pos_enu_m=tuple(map(float, pos)),
        cam_quat_xyzw=matrix_to_quat_xyzw(rot), intrinsics=model.intrinsics, width=model.width_px,
        height=model.height_px, jpeg=buf.getvalue())
    return photo, tuple(map(float, p))


def _config(tmp: pathlib.Path, router_port: int, detect: bool) -> pathlib.Path:
    cfg = tmp / f"rcu-{'det' if detect else 'nodet'}.toml"
    cfg.write_text(f"""site = "{SITE}"
store = "{tmp / 'store'}"
drain_timeout_s = 60.0
mesh_retry_s = 0.5
[mesh]
mode = "client"
connect = ["tcp/127.0.0.1:{router_port}"]
open_timeout_s = 20.0
[detect]
enabled = {'true' if detect else 'false'}
queue_max = 1
[linkmon]
enabled = true
""")
    return cfg


async def _send(mesh: Mesh, photo: messages.Photo) -> messages.PhotoAck:
    key = keys.uav_photo(SITE, photo.uav_id, photo.photo_seq)
    return messages.PhotoAck.decode(await mesh.request(key, photo.encode(), timeout=60, qos=QoS.BULK))


async def _stop(proc) -> int:
    import asyncio

    proc.popen.send_signal(signal.SIGTERM)
    return await asyncio.to_thread(proc.popen.wait, 90)


def _mcap_topics(path: pathlib.Path) -> dict[str, int]:
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    with path.open("rb") as fh:
        for _schema, channel, _msg in make_reader(fh).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


async def test_rcu_daemon_plan_intake_restart_detection(spawn, free_port, tmp_path, rendered) -> None:
    from skynet.plan import Plan

    photo, truth_pos = rendered
    router = MeshConfig(mode=Mode.ROUTER, listen=(f"tcp/127.0.0.1:{free_port}",))
    argv = [sys.executable, "-m", "skynet", "rcu", "--mission", str(MISSION)]
    store = tmp_path / "store"
    async with Mesh.open(router) as mesh:
        # ---- run 1: detection off
        rcu = spawn(*argv, "--config", str(_config(tmp_path, free_port, detect=False)))
        await rcu.await_line("rcu ready", 90)
        async with mesh.liveliness(keys.alive_all(SITE, "rcu")) as lv:   # the token reaches the router
            ev = await lv.recv(30)
            assert ev.alive and ev.key == keys.alive(SITE, "rcu", 0)

        plan = Plan.from_json((await mesh.request(keys.plan(SITE, "bridge-ch6"), None, timeout=30)).decode())
        assert plan.mission_id == "bridge-ch6" and plan.uav_ids == (1, 2, 3)
        assert Plan.from_json((store / "plan.json").read_text()).to_json() == plan.to_json()

        first = await _send(mesh, photo)
        assert first.stored and not first.duplicate and first.photo_id == photo.photo_id
        again = await _send(mesh, photo)
        assert again.stored and again.duplicate and again.sha256 == first.sha256

        with pytest.raises(RemoteError, match="bad photo"):
            await mesh.request(keys.uav_photo(SITE, 2, 5), b"\x93not a photo", timeout=30, qos=QoS.BULK)
        # a valid Photo on another UAV's key: refused (not stored), the ack names the mismatch
        refused = messages.PhotoAck.decode(await mesh.request(keys.uav_photo(SITE, 2, 1), photo.encode(),
                                                              timeout=30, qos=QoS.BULK))
        assert not refused.stored and "uav_id 1 does not match the key's uav 2" in refused.message
        # still serving
        assert (await _send(mesh, photo)).duplicate
        plan_again = await mesh.request(keys.plan(SITE, "bridge-ch6"), None, timeout=30)
        assert Plan.from_json(plan_again.decode()).mission_id == "bridge-ch6"

        assert await _stop(rcu) == 0
        topics = _mcap_topics(store / "rcu.mcap")
        # one topic per drone's photos (the seq is in the message), namespaced by the RCU
        assert topics["/rcu/uav1/photo"] == 3
        assert topics["/rcu/uav1/photo/reply"] == 3
        # uav2's key got the garbage payload (its head kept as skynet.Undecodable) and the refused photo
        assert topics["/rcu/uav2/photo"] == 2
        assert topics["/log"] >= 2
        assert not any("/rcu/detection/" in t for t in topics)
        assert "/rcu/scene" in topics          # the plan's scene for Foxglove's 3D panel

        # ---- run 2 on the same store: detection on
        async with mesh.subscribe(keys.detection_all(SITE), Policy.QUEUE) as dets:
            rcu = spawn(*argv, "--config", str(_config(tmp_path, free_port, detect=True)))
            await rcu.await_line("rcu ready", 90)
            again = await _send(mesh, photo)
            assert again.stored and again.duplicate           # stored in run 1, survived the restart
            # three more photos of the same defect, faster than detection: the queue (1 deep)
            # overflows and the rest are picked up from the store
            for seq in (2, 3, 4):
                more = messages.Photo.from_dict({**photo.to_dict(), "photo_seq": seq,
                                                 "photo_id": f"bridge-ch6/1/{seq}"})
                ack2 = await _send(mesh, more)
                assert ack2.stored and not ack2.duplicate
            got: dict[str, messages.Detection] = {}
            while len(got) < 4:
                s = await dets.recv(120)
                d = messages.Detection.decode(s.payload)
                assert s.key == keys.detection(SITE, d.uav_id, d.photo_seq)
                got[d.photo_id] = d
            assert set(got) == {f"bridge-ch6/1/{k}" for k in (1, 2, 3, 4)}   # 1/1: the backlog of run 1
            for d in got.values():
                dist = min(math.dist(x.pos_enu_m, truth_pos) for x in d.defects)
                assert dist < 0.3, d
            assert await _stop(rcu) == 0
    # the old log was kept, the new one has the detections; defects.json merged both views into one
    assert len(list(store.glob("rcu-*.mcap"))) == 1
    topics = _mcap_topics(store / "rcu.mcap")
    assert topics["/rcu/detection/uav1"] == 4
    assert topics["/uav1/camera/annotations"] == 4   # each photo's boxes, for the image panel
    import json

    doc = json.loads((store / "defects.json").read_text())
    near = [x for x in doc["defects"] if math.dist(x["pos_enu_m"], truth_pos) < 0.3]
    assert len(near) == 1 and sorted(near[0]["photo_ids"]) == [f"bridge-ch6/1/{k}" for k in (1, 2, 3, 4)]
    from rcu.intake import PhotoStore

    with PhotoStore(store) as ps:                       # indexed in the store too
        assert ps.count() == 4
        assert {pid for pid, _ in ps.detections()} == {f"bridge-ch6/1/{k}" for k in (1, 2, 3, 4)}


async def test_rcu_without_mission_or_with_a_bad_one_exits_2(tmp_path, free_port) -> None:
    import subprocess

    cfg = tmp_path / "rcu.toml"
    cfg.write_text(f'site = "{SITE}"\nstore = "{tmp_path / "s"}"\n[mesh]\nconnect = ["tcp/127.0.0.1:{free_port}"]\n')
    r = subprocess.run([sys.executable, "-m", "skynet", "rcu", "--config", str(cfg)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "neither a mission file nor a plan file" in r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('[site]\nname = "x"\n')
    r = subprocess.run([sys.executable, "-m", "skynet", "rcu", "--config", str(cfg), "--mission", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "site.origin" in r.stderr, r.stderr


def test_config_example_loads_and_unit_verifies() -> None:
    import shutil
    import subprocess

    from rcu import config

    cfg = config.load(ROOT / "deploy" / "etc" / "rcu.toml")
    assert cfg.mesh.mode is Mode.CLIENT and cfg.store == pathlib.Path("/var/lib/skynet/rcu")
    assert cfg.drain_timeout_s < 90  # TimeoutStopSec of the unit
    unit = (ROOT / "deploy" / "systemd" / "skynet-rcu.service").read_text()
    for line in ("Type=notify", "Restart=on-failure", "TimeoutStopSec=90", "StateDirectory=skynet/rcu"):
        assert line in unit
    if shutil.which("systemd-analyze") is None:
        return
    r = subprocess.run(["systemd-analyze", "verify", str(ROOT / "deploy" / "systemd" / "skynet-rcu.service")],
                       capture_output=True, text=True, timeout=60)
    # the unit's ExecStart binary does not exist on a build machine: only that may be reported
    problems = [ln for ln in (r.stdout + r.stderr).splitlines()
                if ln.strip() and "/opt/skynet/.venv/bin/skynet" not in ln and "Failed to" not in ln]
    assert not problems, problems


async def test_rcu_waits_for_the_gateway_and_serves_a_plan_file(spawn, free_port, tmp_path) -> None:
    """No router at start: the daemon retries, becomes ready once the router
    is up, and serves the given plan file unchanged; systemd hears READY,
    WATCHDOG and STOPPING on $NOTIFY_SOCKET."""
    import asyncio
    import socket

    from skynet.mission import load_mission
    from rcu.planning.pipeline import plan_mission
    from skynet.plan import Plan

    plan_file = tmp_path / "given.json"
    plan_file.write_text(plan_mission(load_mission(MISSION), particles=10, iterations=5).to_json())
    import tempfile

    sock_path = pathlib.Path(tempfile.mkdtemp(prefix="rcu-", dir="/tmp")) / "notify"   # < 108 bytes
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(sock_path))
    notify.settimeout(60)
    rcu = spawn(sys.executable, "-m", "skynet", "rcu", "--config", str(_config(tmp_path, free_port, detect=True)),
                "--plan", str(plan_file),
                env={"NOTIFY_SOCKET": str(sock_path), "WATCHDOG_USEC": "1000000"})
    deadline = time.monotonic() + 90
    while "gateway not reachable" not in rcu.stderr:    # it tried and failed at least once
        assert rcu.popen.poll() is None, rcu.stderr
        assert time.monotonic() < deadline, rcu.stderr
        await asyncio.sleep(0.1)
    router = MeshConfig(mode=Mode.ROUTER, listen=(f"tcp/127.0.0.1:{free_port}",))
    async with Mesh.open(router) as mesh:
        await rcu.await_line("rcu ready", 90)
        data = await mesh.request(keys.plan(SITE, "bridge-ch6"), None, timeout=30)
        assert Plan.from_json(data.decode()).to_json() == Plan.from_json(plan_file.read_text()).to_json()
        heard: list[str] = []
        while not any(m.startswith("WATCHDOG=1") for m in heard):
            heard.append((await asyncio.to_thread(notify.recv, 4096)).decode())
        assert heard[0].startswith("READY=1")
        assert await _stop(rcu) == 0
        rest = []
        while "STOPPING=1" not in rest:
            rest.append((await asyncio.to_thread(notify.recv, 4096)).decode())
    notify.close()
    sock_path.unlink()
    sock_path.parent.rmdir()
    assert (tmp_path / "store" / "plan.json").read_bytes() == plan_file.read_bytes()


def test_detection_index_keeps_every_field_across_a_reopen(tmp_path) -> None:
    # a restarted RCU merges views from the index: an oblique view must stay
    # down-weighted (view_cos), a partial one partial
    from rcu.detect import Found
    from rcu.detection_index import DetectionIndex

    found = [Found("uav1-7", messages.Defect(kind="crack", bbox_px=(1, 2, 30, 40), pos_enu_m=(1.0, 2.0, 3.0),
                                             size_m=0.25, score=0.9), False, 0.42),
             Found("uav1-7", messages.Defect(kind="spall", bbox_px=(5, 6, 7, 8), pos_enu_m=(4.0, 5.0, 6.0),
                                             size_m=0.1, score=0.6), True, 0.97)]
    idx = DetectionIndex(tmp_path / "detections.sqlite")
    idx.add("uav1-7", 1, 7, found)
    idx.close()
    again = DetectionIndex(tmp_path / "detections.sqlite")
    try:
        assert again.found() == found
        assert again.done() == {"uav1-7"}
        assert [f.weight for f in again.found()] == pytest.approx([f.weight for f in found])
    finally:
        again.close()
