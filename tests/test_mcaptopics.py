"""skynet.mcaptopics: each process logs under its own namespace, each drone's topics under /uavN."""

from __future__ import annotations

import pytest

from skynet import keys
from skynet.mcaptopics import camera_frame, mesh_topic, uav_frame, uav_topic


@pytest.mark.parametrize("key, recorder, topic", [
    (keys.uav_state("s", 2), "uav2", "/uav2/state"),                       # its own state, by its agent
    (keys.uav_state("s", 3), "uav2", "/uav2/neighbours/uav3/state"),       # heard from a neighbour
    (keys.uav_status("s", 1), "uav2", "/uav2/neighbours/uav1/status"),
    (keys.uav_photo("s", 1, 7), "rcu", "/rcu/uav1/photo"),                # one topic for every photo
    (keys.uav_photo("s", 1, 7) + "/reply", "rcu", "/rcu/uav1/photo/reply"),
    (keys.detection("s", 3, 9), "rcu", "/rcu/detection/uav3"),            # one topic per drone
    (keys.plan("s", "m1") + "/query", "rcu", "/rcu/plan/m1/query"),
    (keys.link("s", "report", "uav1", "rcu"), "gateway", "/gateway/link/report/uav1/rcu"),
    (keys.link("s", "report", "uav1", "rcu"), "uav1", "/uav1/link/report/uav1/rcu"),
    (keys.alive("s", "uav", 2), "gateway", "/gateway/alive/uav/2"),
    ("not/a/skynet/key", "view", "/view/other/not/a/skynet/key"),
])
def test_mesh_topic(key: str, recorder: str, topic: str) -> None:
    assert mesh_topic(key, recorder) == topic


def test_a_photo_seq_does_not_make_a_topic() -> None:
    assert len({mesh_topic(keys.uav_photo("s", 1, n), "rcu") for n in range(100)}) == 1


def test_drone_topics_and_frames() -> None:
    assert uav_topic(4, "camera", "image") == "/uav4/camera/image"
    assert uav_frame(4) == "uav4" and camera_frame(4) == "uav4_camera"
