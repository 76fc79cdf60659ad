"""skynet.mcapjson: every mesh message logged as JSON matches its JSON schema and reads back
to the same message; times are {sec, nsec}; big integers are strings; bad payloads are kept;
the JSON is the same (as parsed, number types included) as json.dumps's of the reference
conversion, for valid messages and odd maps alike."""

from __future__ import annotations

import base64
import json

import jsonschema
import msgpack
import orjson
import pytest
from hypothesis import given, settings, strategies as st
from test_messages import STRATEGIES

from skynet import mcapjson, messages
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


# --------------------------------------------------------------------------- the fast path writes the same JSON
# The reference: mesh_json's exact path (every value through mcapjson._to_json, then json.dumps),
# which the orjson fast path must match value for value.

def _ref_mesh_json(payload, expected=""):
    """(schema name, parsed JSON) as mesh_json's exact path writes them; raises where it raises."""
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=False)
        cls = messages.MESSAGE_TYPES[obj["k"]]
    except Exception:
        return UNDECODABLE, {"bytes": len(payload), "data": base64.b64encode(payload).decode("ascii"),
                             "expected": expected}
    return f"skynet.{cls.__name__}", json.loads(json.dumps(mcapjson._to_json(obj), separators=(",", ":"),
                                                           allow_nan=False))


def _typed(v):
    """``v`` with every number tagged by its type: 1 and 1.0 compare equal in Python, not here."""
    if isinstance(v, dict):
        return {k: _typed(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_typed(x) for x in v]
    return (type(v).__name__, v)


def _same_as_before(payload: bytes, expected: str = "") -> None:
    try:
        ref = _ref_mesh_json(payload, expected)
    except Exception as exc:
        with pytest.raises(type(exc)):
            mesh_json(payload, expected)
        return
    name, schema, data = mesh_json(payload, expected)
    assert (name, _typed(json.loads(data))) == (ref[0], _typed(ref[1]))
    assert schema["title"] == name


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_every_kind_takes_the_fast_path_with_the_same_json(msg: messages.Message) -> None:
    kind = mcapjson._kind(type(msg))
    assert mcapjson._fast_json(msgpack.unpackb(msg.encode()), kind) is not None
    _same_as_before(msg.encode())


@pytest.mark.parametrize("cls", list(STRATEGIES), ids=lambda c: c.KIND)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_any_message_is_logged_as_before_and_reads_back(cls, data) -> None:
    msg = data.draw(STRATEGIES[cls])
    _same_as_before(msg.encode())
    assert decode_logged(cls, mesh_json(msg.encode())[2]) == msg


def _state(**over) -> dict:
    d = SAMPLES[0].to_dict()
    d.update(over)
    return d


#: maps of a known kind that are not valid messages of it: each logged as its kind, as before
ODD = {
    "nan": _state(lat_deg=float("nan")),                 # json.dumps refuses it: ValueError, counted bad
    "infinity": _state(pos_enu_m=[1.0, float("inf"), 0.0]),
    "none": _state(mode=None),
    "null_in_text": _state(mode="null"),
    "time_key_in_text": _state(mode='x_ns":'),
    "negative_time": _state(t_ns=-5),
    "negative_big_time": _state(mono_ns=-(2**60)),
    "bool_time": _state(mono_ns=True),
    "float_time": _state(t_ns=1.5),
    "list_time": _state(t_ns=[2**60, 3]),
    "dict_time": _state(t_ns={"a_ns": 5, "b": 2**60}),
    "missing_time": {k: v for k, v in _state().items() if k != "t_ns"},
    "extra_time": _state(extra_ns=7),
    "nested_time": _state(pos_enu_m=[{"inner_ns": 9}, 2.0, 3.0]),
    "big_int_elsewhere": _state(uav_id=2**60),
    "big_int_in_list": _state(vel_enu_mps=[2**60, 0.0, 0.0]),
    "int_at_2_53": _state(uav_id=2**53, seq=2**53),
    "int_past_2_53": _state(uav_id=-(2**53) - 1, seq=2**53 + 1),
    "u64": _state(seq=2**64 - 1, battery_v=2**64 - 1),
    "bytes_elsewhere": _state(mode=b"\x00\x01"),
    "bytes_in_list": _state(pos_enu_m=[b"ab", 0.0, 0.0]),
    "wrong_version": _state(v=1),
    "unknown_field": _state(future={"x": [1, "two", 3.0]}),
    "int_for_float": _state(lat_deg=-33, battery_pct=2**40),
    "unicode": _state(mode="géométrie ✈ \u2028"),
    "ext_type": _state(mode=msgpack.ExtType(5, b"x")),
    "empty_seq": _state(seq=[]),
}


@pytest.mark.parametrize("name", list(ODD))
def test_odd_maps_of_a_kind_are_logged_as_before(name: str) -> None:
    _same_as_before(msgpack.packb(ODD[name], use_bin_type=True), "skynet.UavState")


@pytest.mark.parametrize("payload", [b"\x93garbage", b"", b"\xc1", msgpack.packb([1, 2]), msgpack.packb("k"),
                                     msgpack.packb({"k": "no_such_kind"}), msgpack.packb({"k": [1]}),
                                     msgpack.packb({"v": 2}), msgpack.packb({"k": "uav_state"}) + b"\x00"],
                         ids=repr)
def test_undecodable_payloads_are_kept_as_before(payload: bytes) -> None:
    _same_as_before(payload, "skynet.UavState")


_keys = st.sampled_from(["v", "k", "t_ns", "seq", "x_ns", "mode", "pos_enu_m", "pad", "lat_deg", "null"])
_leaves = (st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1)
           | st.sampled_from([0, 2**53, -(2**53), 2**53 + 1, -(2**53) - 1])
           | st.floats() | st.text(max_size=8) | st.binary(max_size=8))
_values = st.recursive(_leaves, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(_keys, inner, max_size=3),
                       max_leaves=8)


@settings(max_examples=400, deadline=None)
@given(kind=st.sampled_from(list(messages.MESSAGE_TYPES)), body=st.dictionaries(_keys, _values, max_size=8))
def test_any_map_of_a_kind_is_logged_as_before(kind: str, body: dict) -> None:
    _same_as_before(msgpack.packb({**body, "k": kind}, use_bin_type=True), "skynet.Photo")


def test_a_map_with_a_non_text_key_is_logged() -> None:
    """Before, an integer value under an integer key crashed the writer thread (AttributeError)."""
    name, _schema, data = mesh_json(msgpack.packb({"v": 2, "k": "uav_state", 1: 5, 2: "x"}), "")
    assert name == "skynet.UavState" and json.loads(data) == {"v": 2, "k": "uav_state", "1": 5, "2": "x"}


_json_leaves = (st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=8)
                | st.binary(max_size=4))
_json_values = st.recursive(_json_leaves, lambda inner: st.lists(inner, max_size=3) | st.lists(inner, max_size=3).map(tuple)
                            | st.dictionaries(st.text(max_size=4) | st.integers(0, 3), inner, max_size=3),
                            max_leaves=10)


@settings(max_examples=400, deadline=None)
@given(obj=_json_values)
def test_dumps_writes_what_json_dumps_writes(obj) -> None:
    try:
        ref = json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except Exception as exc:
        with pytest.raises(type(exc)):
            mcapjson.dumps(obj)
        return
    assert _typed(json.loads(mcapjson.dumps(obj))) == _typed(json.loads(ref))


def test_dumps_of_foxglove_messages_is_orjson_and_the_same() -> None:
    from skynet import foxglove_msgs as fx
    for schema, msg in (fx.frame_transform(T, "site", "uav1", (1.0, 2.5, -3.25), (0.0, 0.1, 0.2, 0.97)),
                        fx.poses_in_frame(T, "site", [((1.0, 2.0, 3.0), fx.IDENTITY)] * 3),
                        fx.scene_update([fx.entity(T, "uav1", "uav1", cubes=[fx.cube((0, 0, 0), (1, 1, 1),
                                                                                   fx.color(0.1, 0.2, 0.3))])])):
        data = mcapjson.dumps(msg)
        assert data == orjson.dumps(msg), schema
        assert _typed(json.loads(data)) == _typed(json.loads(json.dumps(msg))), schema
