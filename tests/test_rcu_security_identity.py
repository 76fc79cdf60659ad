"""rcu.photo_identity: a photo's claims (sender, uav_id, photo_seq, photo_id,
mission_id) must all match the key the mesh vouches for."""

from __future__ import annotations

import dataclasses

import pytest

from rcu.photo_identity import KEY_QUOTE_MAX_CHARS, PhotoRefused, check_identity
from skynet import messages

KEY = "skynet/bridge/uav/1/photo/7"


def photo(**kw) -> messages.Photo:
    base = dict(sender="uav1", seq=3, t_ns=1, uav_id=1, photo_seq=7, photo_id="m1/1/7", mission_id="m1",
                capture_t_ns=1, lat_deg=0.0, lon_deg=0.0, alt_amsl_m=0.0, pos_enu_m=(0.0, 0.0, 0.0),
                att_rpy_rad=(0.0, 0.0, 0.0), cam_pos_enu_m=(0.0, 0.0, 0.0), cam_quat_xyzw=(0.0, 0.0, 0.0, 1.0),
                intrinsics=(1.0, 1.0, 1.0, 1.0), width=1, height=1, jpeg=b"\xff\xd8\xff")
    base.update(kw)
    return messages.Photo(**base)


@pytest.mark.parametrize("photo_id", ["m1/1/7", "m1/1/9f3c2a/7"])   # the old form, and with a flight nonce
def test_a_photo_that_matches_its_key_and_mission_passes(photo_id):
    check_identity(KEY, photo(photo_id=photo_id), "m1")
    check_identity(KEY, photo(photo_id=photo_id))         # an RCU serving no mission checks the rest


@pytest.mark.parametrize("key, change, named", [
    ("skynet/bridge/uav/1/photo/x", {}, "not a photo key"),          # does not parse: never skipped
    ("skynet/bridge/uav/1/state", {}, "not a photo key"),
    ("skynet/bridge/uav/2/photo/7", {}, "uav_id 1"),
    (KEY, {"uav_id": 2}, "uav_id 2"),
    (KEY, {"sender": "uav2"}, "sender 'uav2'"),
    (KEY, {"sender": "gcs"}, "sender 'gcs'"),
    (KEY, {"photo_seq": 8}, "photo_seq 8"),
    (KEY, {"photo_id": "m1/2/7"}, "key's uav 1"),
    (KEY, {"photo_id": "m1/2/f1/7"}, "key's uav 1"),
    (KEY, {"photo_id": "m1/1/8"}, "seq 7"),
    (KEY, {"photo_id": "m1/1/f1/8"}, "seq 7"),
    (KEY, {"photo_id": "m2/1/7"}, "mission 'm1'"),
    (KEY, {"photo_id": "m1/1/f1/x/7"}, "is not mission/uav/index"),
    (KEY, {"photo_id": "m1//7"}, "is not mission/uav/index"),
    (KEY, {"photo_id": "m1-1-7"}, "is not mission/uav/index"),
    (KEY, {"mission_id": "m2", "photo_id": "m2/1/7"}, "not this RCU's mission 'm1'"),
])
def test_each_mismatch_is_refused_naming_it(key, change, named):
    with pytest.raises(PhotoRefused, match=named):
        check_identity(key, dataclasses.replace(photo(), **change), "m1")


def test_a_long_key_is_quoted_cut():
    long_key = "skynet/bridge/uav/2/photo/" + "x" * 10_000
    with pytest.raises(PhotoRefused) as e:
        check_identity(long_key, photo(), "m1")
    assert len(str(e.value)) < KEY_QUOTE_MAX_CHARS + 200 and "10026 chars" in str(e.value)
