"""Wire messages: round trips and hostile input (hypothesis)."""

from __future__ import annotations

import dataclasses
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
