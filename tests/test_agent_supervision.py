"""The agent's photo path runs protected: a forwarder whose queue directory
vanished fails with an OSError that is logged, shown in UavStatus.health and
retried, while the control loop keeps ticking (real Lifecycle, real
PhotoQueue, real Forwarder)."""

from __future__ import annotations

import asyncio
import shutil

from agent.forwarder import Forwarder, PhotoQueue
from agent.service import PHOTO_RETRY
from agent.status import health_text
from skynet import messages
from skynet.lifecycle import Lifecycle
from skynet.messages import Phase
from skynet.supervision import SupervisorState, backoff


def photo_payload(seq: int) -> bytes:
    return messages.Photo(
        sender="uav1", seq=seq, t_ns=1, uav_id=1, photo_seq=seq, photo_id=f"m/1/20250612T081502Z-3fa9/{seq}", mission_id="m",
        capture_t_ns=1, lat_deg=0.0, lon_deg=0.0, alt_amsl_m=0.0, pos_enu_m=(0.0, 0.0, 0.0), att_rpy_rad=(0.0, 0.0, 0.0),
        cam_pos_enu_m=(0.0, 0.0, 0.0), cam_quat_xyzw=(0.0, 0.0, 0.0, 1.0), intrinsics=(100.0, 100.0, 50.0, 50.0),
        width=100, height=100, jpeg=b"\xff\xd8\xff\xd9").encode()


async def test_forwarder_oserror_is_retried_and_reported_while_control_ticks(tmp_path, caplog):
    qdir = tmp_path / "queue"
    queue = PhotoQueue(qdir, 1_000_000)
    queue.put(photo_payload(1))
    shutil.rmtree(qdir)  # the disk under the queue is gone: reading the photo raises FileNotFoundError
    forwarder = Forwarder(queue, None, "site", 1, timeout_s=1.0)
    ticks = 0
    changes = []

    async def control():
        nonlocal ticks
        while True:
            ticks += 1
            await asyncio.sleep(0.01)

    async with Lifecycle("agent uav1") as lc:
        ctl = lc.critical(control(), "control")
        sup = lc.protected(forwarder.run, "forwarder", backoff(first_s=0.02, factor=2.0, max_s=0.05),
                           on_change=lambda s: changes.append(s.state))
        await asyncio.sleep(0.3)
        assert sup.state in (SupervisorState.RETRYING, SupervisorState.RUNNING) and sup.failures >= 3
        assert "FileNotFoundError" in sup.last_error
        assert not ctl.done(), "the forwarder's failure cancelled control"
        before = ticks
        await asyncio.sleep(0.1)
        assert ticks > before
        health = health_text((), "", lc.problems())
        assert health.startswith("forwarder retrying") and "FileNotFoundError" in health
        status = messages.UavStatus(sender="uav1", seq=1, t_ns=1, uav_id=1, phase=Phase.FORMATION,
                                    formation_err_m=0.1, c_i=1, health=health, photo_queue=len(queue),
                                    photo_queue_bytes=queue.bytes, drops=0)
        assert messages.UavStatus.decode(status.encode()).health == health
        lc.stop.set()
        await lc.wait_stop()
    assert ctl.cancelled()
    assert SupervisorState.RETRYING in changes
    assert any("forwarder failed" in r.message and "FileNotFoundError" in r.message for r in caplog.records)


def test_the_photo_path_never_gives_up():
    err = OSError("ENOSPC")
    assert all(PHOTO_RETRY(a, err) is not None for a in range(1, 1000))
    assert PHOTO_RETRY(1000, err) == 30.0


def test_health_lists_failsafe_then_photos_then_tasks():
    assert health_text((), "", []) == "ok"
    assert health_text(("uav3 lost: hold",), "photo queue full: capture stopped", ["forwarder retrying"]) == \
        "uav3 lost: hold; photo queue full: capture stopped; forwarder retrying"
    assert len(health_text(("x" * 300,), "", [])) == 256
