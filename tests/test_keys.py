"""Key expressions: builders and parsers agree; bad keys are refused."""

import pytest
from hypothesis import given, strategies as st

from skynet import keys

site = st.from_regex(r"[A-Za-z0-9_\-]{1,12}", fullmatch=True)
uid = st.integers(1, 255)
seq = st.integers(0, 10**9)


@given(site, uid)
def test_state_status_cmd_round_trip(s, u):
    assert keys.parse(keys.uav_state(s, u)) == keys.Key(s, "state", uav_id=u)
    assert keys.parse(keys.uav_status(s, u)) == keys.Key(s, "status", uav_id=u)
    assert keys.parse(keys.uav_cmd(s, u)) == keys.Key(s, "cmd", uav_id=u)


@given(site, uid, seq)
def test_photo_and_detection_round_trip(s, u, n):
    assert keys.parse(keys.uav_photo(s, u, n)) == keys.Key(s, "photo", uav_id=u, seq=n)
    assert keys.parse(keys.detection(s, u, n)) == keys.Key(s, "detection", uav_id=u, seq=n)


def test_plan_link_alive():
    assert keys.plan("bridge", "m1") == "skynet/bridge/plan/m1"
    assert keys.parse("skynet/bridge/plan/m1").mission == "m1"
    assert keys.parse(keys.link("bridge", "probe", "uav1", "rcu")).rest == ("probe", "uav1", "rcu")
    k = keys.parse(keys.alive("bridge", "uav", 3))
    assert (k.role, k.ident) == ("uav", "3")
    assert keys.uav_state_all("bridge") == "skynet/bridge/uav/*/state"
    assert keys.uav_photo_all("bridge", 2) == "skynet/bridge/uav/2/photo/*"


@pytest.mark.parametrize("bad", ["", "skynet", "other/bridge/uav/1/state", "skynet/b/uav/0/state",
                                 "skynet/b/uav/x/state", "skynet/b/uav/1/fly", "skynet/b/uav/1/photo/-",
                                 "skynet/b/plan/a/b"])
def test_parse_rejects(bad):
    with pytest.raises(keys.KeyExprError):
        keys.parse(bad)


@pytest.mark.parametrize("s", ["a/b", "*", "", "x$y"])
def test_builders_reject_bad_chunks(s):
    with pytest.raises(keys.KeyExprError):
        keys.uav_state(s, 1)
    with pytest.raises(keys.KeyExprError):
        keys.uav_state("ok", 256)
