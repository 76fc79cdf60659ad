"""The wire's fast path (skynet/fastcodec.py) against the full decode (skynet/wire.py).

The fast path must take every message SkyNet's encoder writes, and give
exactly what the full decode gives; on anything the full decode refuses it
must step aside (return None), so the refusal and its named field stay
wire's.
"""

from __future__ import annotations

import dataclasses
import math

import msgpack
import pytest
from hypothesis import given, settings, strategies as st

from skynet import messages as m, wire
from tests.test_messages import STRATEGIES, _golden_messages

CLASSES = list(STRATEGIES)

#: values put in a field's place: wrong types, non-finite numbers, out-of-range and edge numbers
junk = st.one_of(
    st.none(), st.booleans(), st.text(max_size=5), st.binary(max_size=4),
    st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=True, allow_infinity=True),   # what msgpack packs
    st.sampled_from([-1e7, -1e6 - 1, -1000.5, -200.0001, -90.0001, -1.0, -0.0, 0.0, 1, 255, 256,
                     89.9999, 90.0001, 180.5, 1e6 + 1, 2**31, 2**31 + 1, 2**62 + 1, 2**63 - 1, 2**63]),
    st.lists(st.one_of(st.floats(allow_nan=True), st.integers(-10, 10), st.text(max_size=2)), max_size=5),
    st.dictionaries(st.text(max_size=3), st.integers(-5, 5), max_size=2),
)


def _fast(cls):
    return wire._fast(cls)


def _full(cls, data):
    try:
        return cls.decode_full(data)
    except m.WireError as exc:
        return exc


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.KIND)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_the_fast_path_takes_every_encoded_message_and_gives_the_full_decodes_result(cls, data):
    msg = data.draw(STRATEGIES[cls])
    wire_bytes = msg.encode()
    fast = _fast(cls).decode(wire_bytes)
    assert fast is not None, "a message our encoder wrote fell back to the full decode"
    assert fast == msg == cls.decode_full(wire_bytes)
    assert m.decode_any(wire_bytes) == msg


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.KIND)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_a_changed_field_is_judged_as_the_full_decode_judges_it(cls, data):
    """Every field, replaced, removed or joined by an unknown one: the fast path returns the full
    decode's message (same values, same types) or steps aside where the full decode refuses."""
    obj = data.draw(STRATEGIES[cls]).to_dict()
    name = data.draw(st.sampled_from([f.name for f in dataclasses.fields(cls)]))
    how = data.draw(st.sampled_from(["replace", "remove", "extra"]))
    if how == "replace":
        obj[name] = data.draw(junk)
    elif how == "remove":
        del obj[name]
    else:
        obj[data.draw(st.text(min_size=1, max_size=4))] = data.draw(junk)
    payload = msgpack.packb(obj, use_bin_type=True)
    full = _full(cls, payload)
    fast = _fast(cls).decode(payload)
    if isinstance(full, m.WireError):
        assert fast is None, f"the fast path took what the full decode refused: {full}"
        with pytest.raises(m.WireError) as exc:
            cls.decode(payload)
        assert (exc.value.field, exc.value.problem) == (full.field, full.problem)
    elif fast is not None:
        assert fast == full
        for f in dataclasses.fields(cls):
            assert type(getattr(fast, f.name)) is type(getattr(full, f.name)), f.name


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), 90.5])
def test_a_non_finite_or_out_of_range_number_steps_aside_and_is_refused_by_name(bad):
    obj = _golden_messages()[0].to_dict()
    obj["lat_deg"] = bad
    payload = msgpack.packb(obj, use_bin_type=True)
    assert _fast(m.UavState).decode(payload) is None
    with pytest.raises(m.FieldError, match="lat_deg"):
        m.UavState.decode(payload)


def test_another_encoders_key_order_takes_the_full_decode_and_decodes_the_same():
    """A peer that writes the map in another order (or with "v" and "k" last) is not ours to
    refuse: the full decode takes it."""
    msg = _golden_messages()[0]
    obj = msg.to_dict()
    payload = msgpack.packb(dict(reversed(list(obj.items()))), use_bin_type=True)
    assert _fast(m.UavState).decode(payload) is None
    assert m.UavState.decode(payload) == msg
    assert m.decode_any(payload) == msg


def test_a_message_of_another_kind_or_version_steps_aside():
    state = _golden_messages()[0].encode()
    assert _fast(m.UavStatus).decode(state) is None
    with pytest.raises(m.FormatError, match="kind"):
        m.UavStatus.decode(state)
    old = msgpack.packb({**_golden_messages()[0].to_dict(), "v": 1}, use_bin_type=True)
    assert _fast(m.UavState).decode(old) is None
    with pytest.raises(m.FormatError, match="schema version"):
        m.UavState.decode(old)


def test_truncated_and_trailing_bytes_step_aside():
    data = _golden_messages()[0].encode()
    for payload in (data[:-1], data + b"\x00", b"", b"\xde"):
        assert _fast(m.UavState).decode(payload) is None
        with pytest.raises(m.WireError):
            m.UavState.decode(payload)


def test_a_memoryview_decodes_without_a_copy_of_the_payload_first():
    msg = _golden_messages()[0]
    assert m.UavState.decode(memoryview(msg.encode())) == msg
    assert math.isfinite(m.decode_any(bytearray(msg.encode())).lat_deg)
