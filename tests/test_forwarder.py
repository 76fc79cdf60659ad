"""Photo queue: durable, bounded, survives restart; nothing half-written. The forwarder deletes a\nphoto only on an ack that names it (photo_id and sha256), against a fake RCU over real Zenoh."""

import asyncio
import contextlib
import hashlib
import logging
import time
import tracemalloc

import pytest

from agent.forwarder import Forwarder, PhotoQueue, QueueFull
from skynet import keys, messages
from skynet.mesh import Mesh, MeshConfig


def test_fifo_survives_restart(tmp_path):
    q = PhotoQueue(tmp_path, 10_000)
    a = q.put(b"a" * 100)
    q.put(b"b" * 200)
    assert len(q) == 2 and q.bytes == 300
    q2 = PhotoQueue(tmp_path, 10_000)  # a restarted agent
    assert [q2.read(e) for e in q2.pending()] == [b"a" * 100, b"b" * 200]
    q2.ack(q2.pending()[0])
    q3 = PhotoQueue(tmp_path, 10_000)
    assert [q3.read(e) for e in q3.pending()] == [b"b" * 200]
    e = q3.put(b"c")
    assert e.seq > a.seq + 1  # sequence numbers never reused


def test_budget_refuses_and_keeps_everything(tmp_path):
    q = PhotoQueue(tmp_path, 250)
    q.put(b"x" * 200)
    with pytest.raises(QueueFull, match="budget"):
        q.put(b"y" * 100)
    assert len(q) == 1 and q.read(q.pending()[0]) == b"x" * 200


def test_interrupted_write_is_discarded(tmp_path):
    q = PhotoQueue(tmp_path, 1000)
    q.put(b"ok")
    (tmp_path / "0000000009.tmp").write_bytes(b"partial")
    q2 = PhotoQueue(tmp_path, 1000)
    assert [q2.read(e) for e in q2.pending()] == [b"ok"]
    assert not list(tmp_path.glob("*.tmp"))


# ------------------------------------------------------------------ acks from a fake RCU over real Zenoh

SITE = "s"


def photo_payload(seq: int, jpeg: bytes = b"\xff\xd8photo\xff\xd9") -> bytes:
    return messages.Photo(
        sender="uav1", seq=seq, t_ns=1, uav_id=1, photo_seq=seq, photo_id=f"m/1/f/{seq}", mission_id="m",
        capture_t_ns=1, lat_deg=0.0, lon_deg=0.0, alt_amsl_m=0.0, pos_enu_m=(0.0, 0.0, 0.0),
        att_rpy_rad=(0.0, 0.0, 0.0), cam_pos_enu_m=(0.0, 0.0, 0.0), cam_quat_xyzw=(0.0, 0.0, 0.0, 1.0),
        intrinsics=(100.0, 100.0, 50.0, 50.0), width=100, height=100, jpeg=jpeg).encode()


async def until(pred, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f"{what} not within {timeout_s} s"
        await asyncio.sleep(0.02)


async def test_forged_acks_keep_the_photo_queued_and_only_a_true_ack_deletes_it(tmp_path, free_port, caplog):
    queue = PhotoQueue(tmp_path / "queue", 1_000_000)
    entry = queue.put(photo_payload(7))
    answer = {"mode": "other photo_id"}
    answered: list[str] = []

    async def fake_rcu(key: str, payload: bytes) -> bytes:
        """Says "stored" every time; what it names depends on ``answer``."""
        photo = messages.Photo.decode(payload)
        sha = hashlib.sha256(photo.jpeg).hexdigest()
        pid = photo.photo_id
        if answer["mode"] == "other photo_id":
            pid = "m/1/f/8"
        elif answer["mode"] == "other sha256":
            sha = hashlib.sha256(b"other bytes").hexdigest()
        answered.append(answer["mode"])
        return messages.PhotoAck(sender="rcu", seq=len(answered), t_ns=time.time_ns(), photo_id=pid,
                                 stored=True, sha256=sha).encode()

    ep = f"tcp/127.0.0.1:{free_port}"
    async with Mesh.open(MeshConfig(listen=(ep,))) as agent_mesh, \
            Mesh.open(MeshConfig(listen=("tcp/127.0.0.1:0",), connect=(ep,))) as rcu_mesh:
        rcu_mesh.queryable(keys.uav_photo_all(SITE, 1), fake_rcu)
        # a short hold so that the refused photo is offered again within the test (default 30 s);
        # the query timeout is the default's order: a loaded machine may take seconds to answer
        fwd = Forwarder(queue, agent_mesh, SITE, 1, timeout_s=20.0, retry_s=0.05, mismatch_hold_s=0.05)
        task = asyncio.create_task(fwd.run())
        try:
            with caplog.at_level(logging.WARNING, logger="agent.forwarder"):
                for mode in ("other photo_id", "other sha256"):
                    answer["mode"] = mode
                    n = fwd.mismatched
                    # two more refused acks: the photo was offered again after the first, and at
                    # least one of them was answered in this mode
                    await until(lambda: fwd.mismatched >= n + 2 or not entry.path.exists(), 30,
                                f"two acks with {mode}")
                    assert entry.path.exists() and len(queue) == 1, f"an ack with {mode} deleted the photo"
                    assert queue.read(queue.pending()[0]) == photo_payload(7)
            assert fwd.mismatched >= 4 and fwd.acked == 0
            refused = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
            assert any("photo_id 'm/1/f/8'" in m for m in refused), refused
            assert any("sha256" in m and "is not the photo's" in m for m in refused), refused
            answer["mode"] = "true"
            await until(lambda: len(queue) == 0, 20, "the true ack deleting the photo")
            assert not entry.path.exists() and fwd.acked == 1
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task


async def test_a_photo_waiting_for_the_rcu_is_not_held_in_memory_between_tries(tmp_path, free_port):
    queue = PhotoQueue(tmp_path / "queue", 100_000_000)
    photo_bytes = 4_500_000                      # a 12 MP frame's JPEG, as queued in flight
    queue.put(photo_payload(3, b"\xff\xd8" + bytes(photo_bytes) + b"\xff\xd9"))
    async with Mesh.open(MeshConfig(listen=(f"tcp/127.0.0.1:{free_port}",))) as mesh:   # no RCU on it
        fwd = Forwarder(queue, mesh, SITE, 1, timeout_s=1.0, retry_s=3.0)
        tracemalloc.start()
        task = asyncio.create_task(fwd.run())
        try:
            await until(lambda: fwd.failures >= 1, 20, "the first try failing")
            _, peak = tracemalloc.get_traced_memory()
            await asyncio.sleep(0.5)                 # inside the 3 s wait before the retry
            held, _ = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
    # the try itself held the photo (read, then decoded): the control that the test sees it
    assert peak > photo_bytes, peak
    # waiting, nothing of it: less than a tenth of one copy is left (the mesh's and asyncio's own)
    assert held < photo_bytes / 10, held
    assert len(queue) == 1 and fwd.acked == 0


async def test_a_photo_in_flight_is_held_once_not_twice(tmp_path, free_port):
    """While the RCU takes the photo, the forwarder holds its queued bytes only: the decoded copy
    (whose JPEG is the photo a second time) is gone before the request."""
    queue = PhotoQueue(tmp_path / "queue", 100_000_000)
    photo_bytes = 4_500_000                      # a 12 MP frame's JPEG, as queued in flight
    queue.put(photo_payload(4, b"\xff\xd8" + bytes(photo_bytes) + b"\xff\xd9"))
    traced_at_rcu: list[int] = []

    async def rcu(key: str, payload: bytes) -> bytes:
        # traced now: the forwarder's read of the queue entry, this handler's own copy of the
        # request, and whatever else the forwarder keeps while it waits for this answer
        traced_at_rcu.append(tracemalloc.get_traced_memory()[0])
        photo = messages.Photo.decode(payload)
        return messages.PhotoAck(sender="rcu", seq=1, t_ns=time.time_ns(), photo_id=photo.photo_id, stored=True,
                                 sha256=hashlib.sha256(photo.jpeg).hexdigest()).encode()

    ep = f"tcp/127.0.0.1:{free_port}"
    async with Mesh.open(MeshConfig(listen=(ep,))) as agent_mesh, \
            Mesh.open(MeshConfig(listen=("tcp/127.0.0.1:0",), connect=(ep,))) as rcu_mesh:
        rcu_mesh.queryable(keys.uav_photo_all(SITE, 1), rcu)
        token = rcu_mesh.token(keys.alive(SITE, "rcu", 0))
        fwd = Forwarder(queue, agent_mesh, SITE, 1, timeout_s=10.0, retry_s=0.2)
        tracemalloc.start()
        task = asyncio.create_task(fwd.run())
        try:
            await until(lambda: fwd.acked == 1, 30, "the photo delivered")
        finally:
            tracemalloc.stop()
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            token.close()
    assert len(queue) == 0 and traced_at_rcu
    # two copies (the forwarder's read, the handler's request), not three: the decoded one is gone
    assert 1.9 * photo_bytes < traced_at_rcu[-1] < 2.5 * photo_bytes, traced_at_rcu


async def test_a_photo_that_found_no_rcu_waits_for_one_to_join_then_goes_at_once(tmp_path, free_port):
    queue = PhotoQueue(tmp_path / "queue", 1_000_000)
    queue.put(photo_payload(5))

    async def rcu(key: str, payload: bytes) -> bytes:
        photo = messages.Photo.decode(payload)
        return messages.PhotoAck(sender="rcu", seq=1, t_ns=time.time_ns(), photo_id=photo.photo_id, stored=True,
                                 sha256=hashlib.sha256(photo.jpeg).hexdigest()).encode()

    ep = f"tcp/127.0.0.1:{free_port}"
    async with Mesh.open(MeshConfig(listen=(ep,))) as agent_mesh:
        # retry_s 0.05: offered 20 times a second if it were retried blindly; an RCU's token is
        # waited for up to 60 s, far beyond this test's waits
        fwd = Forwarder(queue, agent_mesh, SITE, 1, timeout_s=5.0, retry_s=0.05, absent_retry_s=60.0)
        task = asyncio.create_task(fwd.run())
        try:
            await until(lambda: fwd.failures >= 1, 20, "the first offer finding nobody")
            await asyncio.sleep(1.0)
            assert fwd._watching and not fwd.rcus_alive      # the mesh is followed, and no RCU is on it
            assert fwd.sent == 1 and len(queue) == 1, fwd.sent   # not offered again to nobody
            async with Mesh.open(MeshConfig(listen=("tcp/127.0.0.1:0",), connect=(ep,))) as rcu_mesh:
                rcu_mesh.queryable(keys.uav_photo_all(SITE, 1), rcu)
                token = rcu_mesh.token(keys.alive(SITE, "rcu", 0))
                t_join = time.monotonic()
                # offered when the token arrives: a link's set-up and one query, not the 60 s wait
                await until(lambda: len(queue) == 0, 20, "the photo delivered once the RCU joined")
                assert time.monotonic() - t_join < 20
                assert fwd.acked == 1 and fwd.rcus_alive
                token.close()
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
