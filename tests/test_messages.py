"""Wire messages: round trips and hostile input (hypothesis)."""

from __future__ import annotations

import dataclasses
import enum
import math

import msgpack
import pytest
from hypothesis import given, settings, strategies as st

from skynet import messages as m

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite)
ident = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789/-_", max_size=40)
u63 = st.integers(min_value=0, max_value=2**62)
uid = st.integers(min_value=1, max_value=255)
header = dict(sender=ident, seq=u63, t_ns=u63)
unit = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)
pos4 = st.tuples(*[st.floats(min_value=0.0, max_value=5e3, allow_nan=False)] * 4)

defect = st.builds(m.Defect, kind=st.sampled_from(["crack", "spall"]),
                   bbox_px=st.tuples(finite, finite, finite, finite), pos_enu_m=vec3,
                   size_m=st.floats(0, 10), score=st.floats(0, 1))

STRATEGIES = {
    m.UavState: st.builds(m.UavState, **header, uav_id=uid, pos_enu_m=vec3,
                          lat_deg=st.floats(-90, 90), lon_deg=st.floats(-180, 180),
                          alt_amsl_m=st.floats(-100, 1000), vel_enu_mps=vec3.filter(lambda v: max(map(abs, v)) <= 200),
                          att_rpy_rad=st.tuples(*[st.floats(-3.2, 3.2)] * 3), mode=st.text(max_size=16),
                          armed=st.booleans(), battery_pct=st.floats(0, 100), battery_v=st.floats(0, 30),
                          progress_s=finite, mono_ns=u63),
    m.UavStatus: st.builds(m.UavStatus, **header, uav_id=uid, phase=st.sampled_from(m.Phase),
                           formation_err_m=st.floats(0, 100), c_i=st.integers(0, 1), health=st.text(max_size=50),
                           photo_queue=st.integers(0, 1000), photo_queue_bytes=u63, drops=u63,
                           capture_enabled=st.booleans(), mission_id=ident, at_slot=st.booleans(),
                           progress_s=finite, photos_captured=st.integers(0, 10**6),
                           photos_acked=st.integers(0, 10**6)),
    m.Command: st.builds(m.Command, **header, uav_id=uid, action=st.sampled_from(m.CommandAction),
                         alt_rel_m=st.floats(0, 500), mission_id=ident),
    m.CommandReply: st.builds(m.CommandReply, **header, uav_id=uid, action=st.sampled_from(m.CommandAction),
                              accepted=st.booleans(), result=st.integers(-1, 255), message=st.text(max_size=100)),
    m.Photo: st.builds(m.Photo, **header, uav_id=uid, photo_seq=st.integers(0, 10**6), photo_id=ident,
                       mission_id=ident, capture_t_ns=u63, lat_deg=st.floats(-90, 90), lon_deg=st.floats(-180, 180),
                       alt_amsl_m=st.floats(-100, 1000), pos_enu_m=vec3, att_rpy_rad=st.tuples(*[st.floats(-3, 3)] * 3),
                       cam_pos_enu_m=vec3, cam_quat_xyzw=st.tuples(unit, unit, unit, unit), intrinsics=pos4,
                       width=st.integers(1, 4000), height=st.integers(1, 3000), jpeg=st.binary(max_size=2000)),
    m.PhotoAck: st.builds(m.PhotoAck, **header, photo_id=ident, stored=st.booleans(), duplicate=st.booleans(),
                          sha256=st.text(alphabet="0123456789abcdef", max_size=64), message=st.text(max_size=50)),
    m.Detection: st.builds(m.Detection, **header, photo_id=ident, uav_id=uid, photo_seq=st.integers(0, 10**6),
                           defects=st.lists(defect, max_size=5).map(tuple)),
    m.LinkProbe: st.builds(m.LinkProbe, **header, probe_id=u63, origin=ident, target=ident, t_send_ns=u63,
                           echo=st.booleans(), t_echo_ns=u63, pad=st.binary(max_size=100)),
    m.LinkReport: st.builds(m.LinkReport, **header, a=ident, b=ident, n=st.integers(0, 10**6),
                            delay_ms=st.floats(0, 1e4), jitter_ms=st.floats(0, 1e4), loss_pct=st.floats(0, 100)),
}


def test_every_message_type_has_a_strategy():
    assert set(STRATEGIES) == set(m.MESSAGE_TYPES.values())


@pytest.mark.parametrize("cls", list(STRATEGIES), ids=lambda c: c.KIND)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_round_trip(cls, data):
    msg = data.draw(STRATEGIES[cls])
    wire = msg.encode()
    assert cls.decode(wire) == msg
    assert m.decode_any(wire) == msg


@pytest.mark.parametrize("cls", list(STRATEGIES), ids=lambda c: c.KIND)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_plausible_finds_the_kind_and_the_sender_in_every_encoded_message(cls, data):
    """The Zenoh-thread look (Message.plausible) passes every message as encoded, with its own
    sender, even the longest sender and the widest header, and refuses it under any other sender."""
    msg = data.draw(STRATEGIES[cls])
    # up to the longest sender the wire admits (64), in any characters
    msg = dataclasses.replace(msg, sender=data.draw(st.text(max_size=64)))
    wire = msg.encode()
    assert cls.plausible(wire) and cls.plausible(wire, m.sender_tag(msg.sender))
    assert not cls.plausible(wire, m.sender_tag(msg.sender + "x"))
    if msg.sender:
        assert not cls.plausible(wire, m.sender_tag(msg.sender[:-1]))


@pytest.mark.parametrize("cls", list(STRATEGIES), ids=lambda c: c.KIND)
@settings(max_examples=80, deadline=None)
@given(blob=st.binary(max_size=600))
def test_random_bytes_raise_only_wire_error(cls, blob):
    try:
        cls.decode(blob)
    except m.WireError:
        pass


@pytest.mark.parametrize("cls", list(STRATEGIES), ids=lambda c: c.KIND)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_truncated_payload_raises_wire_error(cls, data):
    wire = data.draw(STRATEGIES[cls]).encode()
    cut = data.draw(st.integers(min_value=0, max_value=len(wire) - 1))
    with pytest.raises(m.WireError):
        cls.decode(wire[:cut])


@settings(max_examples=60, deadline=None)
@given(msg=STRATEGIES[m.UavState], field=st.sampled_from([f.name for f in dataclasses.fields(m.UavState)]),
       junk=st.one_of(st.none(), st.text(max_size=5), st.floats(allow_nan=True), st.lists(st.integers(-2**63, 2**63 - 1), max_size=4),
                      st.dictionaries(st.text(max_size=3), st.integers(-2**63, 2**63 - 1), max_size=2), st.binary(max_size=4)))
def test_mutated_field_is_rejected_or_valid(msg, field, junk):
    obj = msg.to_dict()
    obj[field] = junk
    try:
        back = m.UavState.decode(msgpack.packb(obj, use_bin_type=True))
    except m.WireError as exc:
        assert exc.field.startswith(field) or exc.field == m.UavState.KIND
    else:
        assert all(math.isfinite(x) for x in back.pos_enu_m)


def test_oversized_payloads_are_rejected():
    with pytest.raises(m.SizeError):
        m.UavState.decode(b"\x00" * (m.SMALL_LIMIT + 1))
    with pytest.raises(m.SizeError):
        m.Photo.decode(b"\x00" * (m.PHOTO_LIMIT + 1))
    big = m.LinkProbe(sender="a", seq=0, t_ns=0, probe_id=0, origin="a", target="b", t_send_ns=0,
                      pad=b"x" * 8193)
    with pytest.raises(m.FieldError, match="pad"):  # over-long field
        m.LinkProbe.decode(msgpack.packb(big.to_dict(), use_bin_type=True))


def test_a_photo_may_carry_32_mib():
    jpeg = bytes(32 * 1024 * 1024)
    p = m.Photo(sender="uav1", seq=1, t_ns=1, uav_id=1, photo_seq=1, photo_id="x/1/1", mission_id="x",
                capture_t_ns=1, lat_deg=0, lon_deg=0, alt_amsl_m=0, pos_enu_m=(0, 0, 0), att_rpy_rad=(0, 0, 0),
                cam_pos_enu_m=(0, 0, 0), cam_quat_xyzw=(0, 0, 0, 1), intrinsics=(1, 1, 1, 1), width=1, height=1,
                jpeg=jpeg)
    assert m.Photo.decode(p.encode()).jpeg == jpeg


def _state(**kw):
    base = dict(sender="uav1", seq=1, t_ns=5, uav_id=1, pos_enu_m=(1.0, 2.0, 3.0), lat_deg=1.0, lon_deg=2.0,
                alt_amsl_m=3.0, vel_enu_mps=(0.0, 0.0, 0.0), att_rpy_rad=(0.0, 0.0, 0.0), mode="GUIDED", armed=True,
                battery_pct=90.0, battery_v=16.0)
    base.update(kw)
    return m.UavState(**base)


def test_unknown_fields_are_ignored_and_wrong_version_rejected():
    obj = _state().to_dict()
    obj["from_the_future"] = [1, 2, 3]
    assert m.UavState.decode(msgpack.packb(obj)) == _state()
    for other in (m.SCHEMA_VERSION - 1, m.SCHEMA_VERSION + 1):   # an older and a newer peer
        obj["v"] = other
        with pytest.raises(m.FormatError, match="schema version"):
            m.UavState.decode(msgpack.packb(obj))


def test_errors_name_the_field():
    obj = _state().to_dict()
    obj["pos_enu_m"] = [1.0, float("nan"), 3.0]
    with pytest.raises(m.FieldError) as ei:
        m.UavState.decode(msgpack.packb(obj))
    assert ei.value.field == "pos_enu_m[1]"
    obj = _state().to_dict()
    del obj["armed"]
    with pytest.raises(m.FieldError, match="armed: missing"):
        m.UavState.decode(msgpack.packb(obj))
    obj = _state().to_dict()
    obj["uav_id"] = 0
    with pytest.raises(m.FieldError, match="uav_id"):
        m.UavState.decode(msgpack.packb(obj))


def test_kind_mismatch_is_rejected():
    wire = _state().encode()
    with pytest.raises(m.FormatError, match="kind"):
        m.UavStatus.decode(wire)


# --------------------------------------------------------------------------- wire compatibility
# The bytes below were written by the codec before it was compiled per class
# (commit c011bd8): the encoding must stay byte for byte what peers running
# that code send and expect, and their bytes must still decode.

def _golden_messages():
    """One message of every kind, every field set away from its default."""
    hdr = dict(sender="uav2", seq=7, t_ns=1_700_000_000_123_456_789)
    return [
        m.UavState(**hdr, uav_id=2, pos_enu_m=(12.5, -3.25, 30.0), lat_deg=45.06, lon_deg=7.66,
                   alt_amsl_m=310.0, vel_enu_mps=(1.5, 0.2, -0.1), att_rpy_rad=(0.01, -0.02, 1.2), mode="GUIDED",
                   armed=True, battery_pct=87.5, battery_v=16.2, progress_s=42.0, mono_ns=123_456_789),
        m.UavStatus(**hdr, uav_id=2, phase=m.Phase.FORMATION, formation_err_m=0.5, c_i=1, health="ok",
                    photo_queue=3, photo_queue_bytes=13_000_000, drops=1, capture_enabled=False,
                    mission_id="bridge-ch6", at_slot=True, progress_s=12.25, photos_captured=9, photos_acked=6),
        m.Command(**hdr, uav_id=2, action=m.CommandAction.TAKEOFF, alt_rel_m=20.0, mission_id="bridge-ch6"),
        m.CommandReply(**hdr, uav_id=2, action=m.CommandAction.LAND, accepted=False, result=4,
                       message="denied"),
        m.Photo(**hdr, uav_id=2, photo_seq=5, photo_id="bridge-ch6/2/ab12/5", mission_id="bridge-ch6",
                capture_t_ns=1_700_000_000_000_000_000, lat_deg=45.06, lon_deg=7.66, alt_amsl_m=310.0,
                pos_enu_m=(1.0, 2.0, 3.0), att_rpy_rad=(0.0, 0.1, -0.2), cam_pos_enu_m=(1.0, 2.0, 2.9),
                cam_quat_xyzw=(0.0, 0.0, 0.70710678, 0.70710678), intrinsics=(800.0, 800.0, 320.0, 240.0),
                width=640, height=480, jpeg=b"\xff\xd8\xff\xe0JFIF\x00\xff\xd9"),
        m.PhotoAck(**hdr, photo_id="bridge-ch6/2/ab12/5", stored=True, duplicate=True, sha256="ab" * 32,
                   message="stored"),
        m.Detection(**hdr, photo_id="bridge-ch6/2/ab12/5", uav_id=2, photo_seq=5, defects=(
            m.Defect(kind="crack", bbox_px=(1.0, 2.0, 30.0, 40.0), pos_enu_m=(5.0, 6.0, 7.0), size_m=0.3,
                     score=0.9),)),
        m.LinkProbe(**hdr, probe_id=99, origin="uav2", target="rcu", t_send_ns=1_700_000_000_000_000_001,
                    echo=True, t_echo_ns=1_700_000_000_000_000_002, pad=b"\x00" * 8),
        m.LinkReport(**hdr, a="uav2", b="rcu", n=100, delay_ms=1.5, jitter_ms=0.25, loss_pct=0.5),
    ]


GOLDEN_HEX = {
    'uav_state':'de0012a17602a16ba97561765f7374617465a673656e646572a475617632a373657107a4745f6e73cf17979cfe3d85cd15a67561765f696402a9706f735f656e755f6d93cb4029000000000000cbc00a000000000000cb403e000000000000a76c61745f646567cb404687ae147ae148a76c6f6e5f646567cb401ea3d70a3d70a4aa616c745f616d736c5f6dcb4073600000000000ab76656c5f656e755f6d707393cb3ff8000000000000cb3fc999999999999acbbfb999999999999aab6174745f7270795f72616493cb3f847ae147ae147bcbbf947ae147ae147bcb3ff3333333333333a46d6f6465a6475549444544a561726d6564c3ab626174746572795f706374cb4055e00000000000a9626174746572795f76cb4030333333333333aa70726f67726573735f73cb4045000000000000a76d6f6e6f5f6e73ce075bcd15',
    'uav_status':'de0013a17602a16baa7561765f737461747573a673656e646572a475617632a373657107a4745f6e73cf17979cfe3d85cd15a67561765f696402a57068617365a9666f726d6174696f6eaf666f726d6174696f6e5f6572725f6dcb3fe0000000000000a3635f6901a66865616c7468a26f6bab70686f746f5f717565756503b170686f746f5f71756575655f6279746573ce00c65d40a564726f707301af636170747572655f656e61626c6564c2aa6d697373696f6e5f6964aa6272696467652d636836a761745f736c6f74c3aa70726f67726573735f73cb4028800000000000af70686f746f735f636170747572656409ac70686f746f735f61636b656406',
    'command':'89a17602a16ba7636f6d6d616e64a673656e646572a475617632a373657107a4745f6e73cf17979cfe3d85cd15a67561765f696402a6616374696f6ea774616b656f6666a9616c745f72656c5f6dcb4034000000000000aa6d697373696f6e5f6964aa6272696467652d636836',
    'command_reply':'8aa17602a16bad636f6d6d616e645f7265706c79a673656e646572a475617632a373657107a4745f6e73cf17979cfe3d85cd15a67561765f696402a6616374696f6ea46c616e64a86163636570746564c2a6726573756c7404a76d657373616765a664656e696564',
    'photo':'de0015a17602a16ba570686f746fa673656e646572a475617632a373657107a4745f6e73cf17979cfe3d85cd15a67561765f696402a970686f746f5f73657105a870686f746f5f6964b36272696467652d6368362f322f616231322f35aa6d697373696f6e5f6964aa6272696467652d636836ac636170747572655f745f6e73cf17979cfe362a0000a76c61745f646567cb404687ae147ae148a76c6f6e5f646567cb401ea3d70a3d70a4aa616c745f616d736c5f6dcb4073600000000000a9706f735f656e755f6d93cb3ff0000000000000cb4000000000000000cb4008000000000000ab6174745f7270795f72616493cb0000000000000000cb3fb999999999999acbbfc999999999999aad63616d5f706f735f656e755f6d93cb3ff0000000000000cb4000000000000000cb4007333333333333ad63616d5f717561745f78797a7794cb0000000000000000cb0000000000000000cb3fe6a09e65dc27dfcb3fe6a09e65dc27dfaa696e7472696e7369637394cb4089000000000000cb4089000000000000cb4074000000000000cb406e000000000000a57769647468cd0280a6686569676874cd01e0a46a706567c40bffd8ffe04a46494600ffd9',
    'photo_ack':'8aa17602a16ba970686f746f5f61636ba673656e646572a475617632a373657107a4745f6e73cf17979cfe3d85cd15a870686f746f5f6964b36272696467652d6368362f322f616231322f35a673746f726564c3a96475706c6963617465c3a6736861323536d94061626162616261626162616261626162616261626162616261626162616261626162616261626162616261626162616261626162616261626162616261626162a76d657373616765a673746f726564',
    'detection':'89a17602a16ba9646574656374696f6ea673656e646572a475617632a373657107a4745f6e73cf17979cfe3d85cd15a870686f746f5f6964b36272696467652d6368362f322f616231322f35a67561765f696402a970686f746f5f73657105a7646566656374739185a46b696e64a5637261636ba762626f785f707894cb3ff0000000000000cb4000000000000000cb403e000000000000cb4044000000000000a9706f735f656e755f6d93cb4014000000000000cb4018000000000000cb401c000000000000a673697a655f6dcb3fd3333333333333a573636f7265cb3feccccccccccccd',
    'link_probe':'8ca17602a16baa6c696e6b5f70726f6265a673656e646572a475617632a373657107a4745f6e73cf17979cfe3d85cd15a870726f62655f696463a66f726967696ea475617632a6746172676574a3726375a9745f73656e645f6e73cf17979cfe362a0001a46563686fc3a9745f6563686f5f6e73cf17979cfe362a0002a3706164c4080000000000000000',
    'link_report':'8ba17602a16bab6c696e6b5f7265706f7274a673656e646572a475617632a373657107a4745f6e73cf17979cfe3d85cd15a161a475617632a162a3726375a16e64a864656c61795f6d73cb3ff8000000000000a96a69747465725f6d73cb3fd0000000000000a86c6f73735f706374cb3fe0000000000000',
}


def test_golden_messages_cover_every_kind():
    assert {g.KIND for g in _golden_messages()} == set(m.MESSAGE_TYPES)


@pytest.mark.parametrize("msg", _golden_messages(), ids=lambda g: g.KIND)
def test_encoding_is_byte_for_byte_the_previous_codecs(msg):
    assert msg.encode().hex() == GOLDEN_HEX[msg.KIND]


@pytest.mark.parametrize("msg", _golden_messages(), ids=lambda g: g.KIND)
def test_previous_codecs_bytes_decode_to_the_same_message(msg):
    data = bytes.fromhex(GOLDEN_HEX[msg.KIND])
    assert type(msg).decode(data) == msg
    assert m.decode_any(data) == msg


def _reference_wire(v):
    """The wire form as ARCHITECTURE.md states it, value by value: enums by value,
    tuples as arrays, nested messages as maps."""
    if isinstance(v, enum.Enum):
        return v.value
    if isinstance(v, tuple):
        return [_reference_wire(x) for x in v]
    if dataclasses.is_dataclass(v):
        return {f.name: _reference_wire(getattr(v, f.name)) for f in dataclasses.fields(v)}
    return v


@pytest.mark.parametrize("cls", list(STRATEGIES), ids=lambda c: c.KIND)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_encoding_matches_the_reference_map(cls, data):
    msg = data.draw(STRATEGIES[cls])
    ref = {"v": m.SCHEMA_VERSION, "k": cls.KIND, **_reference_wire(msg)}
    assert msg.encode() == msgpack.packb(ref, use_bin_type=True)
