"""agent/drone_log: the map gets no fix without a 3D position; the camera's transform from
the body reproduces the Photo's camera pose; messages pass the official Foxglove schemas; fix and
transform come at their rate, whatever the telemetry's."""

from __future__ import annotations

import json
import math
import pathlib

import jsonschema
import numpy as np
import pytest

from agent.drone_log import TRANSFORM_HZ, DroneLog, body_quat, log_photo, valid_fix
from skynet import foxglove_msgs as fx
from skynet import messages
from skynet.mcaplog import McapLog, read_messages

SCHEMAS = pathlib.Path(__file__).resolve().parent / "data" / "foxglove_schemas"
T0 = 1_800_000_000_000_000_000


def test_no_fix_before_a_3d_position_nor_on_null_island() -> None:
    assert valid_fix(-33.87, 151.19, 20.0, True)
    assert not valid_fix(-33.87, 151.19, 20.0, False)     # the EKF does not use GPS yet
    assert not valid_fix(0.0, 0.0, 0.0, True)             # ArduPilot before its GPS lock
    assert not valid_fix(math.nan, 151.19, 20.0, True)


def test_camera_transform_reproduces_the_photo_camera_pose(tmp_path: pathlib.Path) -> None:
    att = (0.05, 0.1, 1.2)
    pos = (10.0, 20.0, 5.0)
    q_body = body_quat(att)
    # a camera 0.2 m ahead and 0.1 m below the body centre, looking forward and 30 deg down
    mount_t = (0.2, 0.0, -0.1)
    # camera z (optical axis) = body x tilted down, camera x = -body y, camera y = down
    look = fx.quat_rpy(0.0, math.radians(30), 0.0)
    cam_in_body = fx.quat_mul(look, (0.5, -0.5, 0.5, -0.5))
    cam_q = fx.quat_mul(q_body, cam_in_body)
    cam_pos = tuple(np.add(pos, fx.rotate(q_body, mount_t)))
    photo = messages.Photo(sender="uav2", seq=1, t_ns=T0, uav_id=2, photo_seq=1, photo_id="m/2/f/1", mission_id="m",
                           capture_t_ns=T0, lat_deg=0.0, lon_deg=0.0, alt_amsl_m=0.0, pos_enu_m=pos, att_rpy_rad=att,
                           cam_pos_enu_m=cam_pos, cam_quat_xyzw=cam_q, intrinsics=(800.0, 800.0, 320.0, 240.0),
                           width=640, height=480, jpeg=b"\xff\xd8\xff\xd9")
    path = tmp_path / "a.mcap"
    with McapLog(path, recorder="uav2") as log:
        log_photo(log, photo)
        DroneLog(log, 2).state(T0, np.array(pos), att, -33.9, 151.2, 20.0, True)
    rows = [(t, s, json.loads(d)) for t, s, _lt, d in read_messages(path)]
    for _topic, schema, msg in rows:
        jsonschema.validate(msg, json.loads((SCHEMAS / f"{schema.split('.')[1]}.json").read_text()))
    got = {(t, s): m for t, s, m in rows}
    tfs = [m for _t, s, m in rows if s == "foxglove.FrameTransform"]
    cam_tf = next(m for m in tfs if m["child_frame_id"] == "uav2_camera")
    assert cam_tf["parent_frame_id"] == "uav2"
    tr = cam_tf["translation"]
    assert np.allclose([tr["x"], tr["y"], tr["z"]], mount_t, atol=1e-9)
    r = cam_tf["rotation"]
    q = (r["x"], r["y"], r["z"], r["w"])
    assert min(np.abs(np.subtract(q, cam_in_body)).max(), np.abs(np.add(q, cam_in_body)).max()) < 1e-9
    cal = got[("/uav2/camera/calibration", "foxglove.CameraCalibration")]
    assert cal["K"] == [800.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0] and cal["frame_id"] == "uav2_camera"
    assert got[("/uav2/camera/image", "foxglove.CompressedImage")]["frame_id"] == "uav2_camera"
    assert ("/uav2/fix", "foxglove.LocationFix") in got and ("/uav2/scene", "foxglove.SceneUpdate") in got


def test_fix_and_transform_come_at_their_rate_from_faster_telemetry(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "a.mcap"
    telemetry_hz, seconds = 25.0, 2.0
    with McapLog(path, recorder="uav2") as log:
        dl = DroneLog(log, 2)
        for k in range(int(telemetry_hz * seconds)):
            t = T0 + int(k * 1e9 / telemetry_hz)
            dl.state(t, np.array([0.1 * k, 0.0, 10.0]), (0.0, 0.0, 0.0), -33.9, 151.2, 20.0, True)
    rows = [(t, topic) for topic, _schema, t, _d in read_messages(path)]
    for topic in ("/uav2/tf", "/uav2/fix"):
        stamps = [t for t, tp in rows if tp == topic]
        # the first state, then one per 1/TRANSFORM_HZ: the telemetry's 40 ms grid rounds each gap up to 120 ms
        assert stamps[0] == T0 and len(stamps) == pytest.approx(seconds * TRANSFORM_HZ / 1.2, abs=1)
        assert min(b - a for a, b in zip(stamps, stamps[1:])) >= 1e9 / TRANSFORM_HZ
