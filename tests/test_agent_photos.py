"""agent/photos: a capture is read, geotagged and queued; a full queue stops
capture (nothing dropped, the JPEG stays on the camera) until acks drain it."""

from __future__ import annotations

import io
import json

import re

from PIL import Image

from agent.autopilot.base import PhotoCaptured
from agent.camera import flight_nonce
from agent.config import PhotoConfig
from agent.forwarder import PhotoQueue
from agent.photos import CAPTURE_STOPPED, Photos
from skynet import frames, messages


def capture(tmp_path, index: int) -> PhotoCaptured:
    buf = io.BytesIO()
    Image.new("RGB", (32, 24), (90, 120, 60)).save(buf, "JPEG")
    jpg = tmp_path / f"IMG_{index:04d}.jpg"
    jpg.write_bytes(buf.getvalue())
    jpg.with_suffix(".json").write_text(json.dumps({
        "cam_pos_enu_m": [1.0, 2.0, 10.0], "cam_quat_xyzw": [0.0, 0.0, 0.0, 1.0],
        "intrinsics": [30.0, 30.0, 16.0, 12.0], "width": 32, "height": 24, "t_ns": 123}))
    return PhotoCaptured(index=index, t_utc_ns=1, lat_deg=47.0, lon_deg=8.0, alt_amsl_m=410.0, alt_rel_m=10.0,
                         quat_wxyz=(1.0, 0.0, 0.0, 0.0), file_url=f"file://{jpg}", ok=True)


FLIGHT = "20250612T081502Z-3fa9"


def make_photos(queue, changed=None, flight=FLIGHT) -> Photos:
    return Photos(PhotoConfig(), queue, None, uav_id=1, mission_id="m", flight=flight, origin=frames.Origin(47.0, 8.0, 400.0),
                  header=lambda: dict(sender="uav1", seq=1, t_ns=1), attitude=lambda: (0.0, 0.0, 0.0),
                  changed=(lambda: None) if changed is None else (lambda: changed.append(1)))


async def test_captures_queue_until_full_then_capture_stops_and_resumes_after_acks(tmp_path):
    cam = tmp_path / "cam"
    cam.mkdir()
    probe = PhotoQueue(tmp_path / "probe", 10**9)
    await make_photos(probe).on_capture(capture(cam, 1))
    size = probe.bytes
    queue = PhotoQueue(tmp_path / "queue", budget_bytes=int(2.5 * size))   # room for two photos, not three
    changed: list[int] = []
    photos = make_photos(queue, changed)
    await photos.on_capture(capture(cam, 1))
    assert len(queue) == 1 and photos.captured == 1 and photos.note() == "" and not changed
    photo = messages.Photo.decode(queue.read(queue.pending()[0]))
    assert photo.photo_id == f"m/1/{FLIGHT}/1" and photo.photo_seq == 1 and photo.capture_t_ns == 123 and photo.width == 32
    await photos.on_capture(capture(cam, 2))                            # fits, but no room for a third
    assert len(queue) == 2 and not photos.capture_enabled and changed
    assert photos.note() == CAPTURE_STOPPED
    await photos.on_capture(capture(cam, 3))                            # already on its way: refused by the queue
    assert len(queue) == 2 and (cam / "IMG_0003.jpg").exists()          # nothing dropped, the JPEG kept
    assert photos.note().startswith(CAPTURE_STOPPED) and "budget" in photos.note()
    await photos.fire([4])                                              # a trigger while stopped: skipped
    assert photos.index == 0
    for e in queue.pending():
        queue.ack(e)
    photos.on_ack(messages.PhotoAck(sender="rcu", seq=1, t_ns=1, photo_id=f"m/1/{FLIGHT}/1", stored=True), 0.1)
    assert photos.capture_enabled and photos.note() == ""


def test_flight_nonce_format():
    assert re.fullmatch(r"19700101T000000Z-[0-9a-f]{4}", flight_nonce(0.0))
    assert re.fullmatch(r"20250612T081502Z-[0-9a-f]{4}", flight_nonce(1749716102.9))
    assert re.fullmatch(r"\d{8}T\d{6}Z-[0-9a-f]{4}", flight_nonce())


async def test_a_second_flight_does_not_reuse_the_first_flights_photo_ids(tmp_path):
    """The camera index starts again after a reboot; the flight part keeps the ids apart."""
    cam = tmp_path / "cam"
    cam.mkdir()
    ids = []
    for k, flight in enumerate(("20250612T081502Z-3fa9", "20250612T101502Z-07c1")):
        queue = PhotoQueue(tmp_path / f"queue{k}", 10**9)
        await make_photos(queue, flight=flight).on_capture(capture(cam, 1))
        photo = messages.Photo.decode(queue.read(queue.pending()[0]))
        assert photo.photo_seq == 1                                      # the camera's own index, kept
        mission, uav, fl, index = photo.photo_id.split("/")
        assert (mission, uav, fl, index) == ("m", "1", flight, "1")
        ids.append(photo.photo_id)
    assert ids[0] != ids[1]
