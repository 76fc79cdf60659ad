"""skynet.mcapjson: every mesh message logged as JSON matches its JSON schema and reads back
to the same message; times are {sec, nsec}; big integers are strings; bad payloads are kept."""

from __future__ import annotations

import base64
import json

import jsonschema
import pytest

from skynet import messages
from skynet.mcapjson import JS_SAFE_INT, UNDECODABLE, decode_logged, mesh_json

T = 1_800_000_000_123_456_789
HDR = dict(sender="uav1", seq=2**60, t_ns=T)

SAMPLES = [
    messages.UavState(**HDR, uav_id=1, pos_enu_m=(1.0, 2.0, 3.0), lat_deg=-33.9, lon_deg=151.2, alt_amsl_m=20.0,
                      vel_enu_mps=(0.1, 0.2, 0.3), att_rpy_rad=(0.0, 0.1, 1.5), mode="GUIDED", armed=True,
                      battery_pct=90.0, battery_v=12.3, progress_s=4.5, mono_ns=123_456_789_000),
    messages.UavStatus(**HDR, uav_id=1, phase=messages.Phase.FORMATION, formation_err_m=0.2, c_i=1, health="ok",
                       photo_queue=2, photo_queue_bytes=2**55, drops=0),
    messages.Command(**HDR, uav_id=2, action=messages.CommandAction.HOLD),
    messages.CommandReply(**HDR, uav_id=2, action=messages.CommandAction.HOLD, accepted=True, result=0,
                          message="ok"),
    messages.Photo(**HDR, uav_id=1, photo_seq=3, photo_id="m/1/f/3", mission_id="m", capture_t_ns=T - 5,
                   lat_deg=1.0, lon_deg=2.0, alt_amsl_m=3.0, pos_enu_m=(1.0, 2.0, 3.0), att_rpy_rad=(0.0, 0.0, 0.0),
                   cam_pos_enu_m=(1.0, 2.0, 3.0), cam_quat_xyzw=(0.0, 0.0, 0.0, 1.0),
                   intrinsics=(800.0, 800.0, 320.0, 240.0), width=640, height=480, jpeg=b"\xff\xd8\x00\xff\xd9"),
    messages.PhotoAck(**HDR, photo_id="m/1/f/3", stored=True),
    messages.Detection(**HDR, photo_id="m/1/f/3", uav_id=1, photo_seq=3, defects=(
        messages.Defect(kind="crack", bbox_px=(1.0, 2.0, 30.0, 40.0), pos_enu_m=(5.0, 6.0, 7.0), size_m=0.1,
                        score=0.9),)),
    messages.LinkProbe(**HDR, probe_id=2**62, origin="uav1", target="rcu", t_send_ns=T, pad=b"\x00" * 16),
    messages.LinkReport(**HDR, a="uav1", b="rcu", n=10, delay_ms=3.0, jitter_ms=0.5, loss_pct=0.0),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_json_matches_its_schema_and_reads_back(msg: messages.Message) -> None:
    name, schema, data = mesh_json(msg.encode())
    assert name == f"skynet.{type(msg).__name__}"
    obj = json.loads(data)
    jsonschema.validate(obj, schema)
    assert obj["t_ns"] == {"sec": T // 10**9, "nsec": T % 10**9}
    assert obj["seq"] == str(2**60)   # above 2^53: a string, exact in JavaScript
    assert decode_logged(type(msg), data) == msg
    assert decode_logged(type(msg), msg.encode()) == msg   # older logs: msgpack


def test_no_integer_in_the_json_passes_2_53() -> None:
    def ints(v):
        if isinstance(v, dict):
            return [i for x in v.values() for i in ints(x)]
        if isinstance(v, list):
            return [i for x in v for i in ints(x)]
        return [v] if isinstance(v, int) and not isinstance(v, bool) else []
    for msg in SAMPLES:
        assert all(abs(i) <= JS_SAFE_INT for i in ints(json.loads(mesh_json(msg.encode())[2]))), msg


def test_an_undecodable_payload_is_kept_whole() -> None:
    name, schema, data = mesh_json(b"\x93garbage", "skynet.Photo")
    obj = json.loads(data)
    jsonschema.validate(obj, schema)
    assert name == UNDECODABLE and obj["expected"] == "skynet.Photo"
    assert base64.b64decode(obj["data"]) == b"\x93garbage" and obj["bytes"] == 8


def test_decode_logged_names_what_is_wrong() -> None:
    with pytest.raises(messages.WireError):
        decode_logged(messages.UavState, b'{"v": 2, "k": "uav_state", "uav_id": "x"}')
    with pytest.raises(messages.WireError):
        decode_logged(messages.UavState, b"{not json")
