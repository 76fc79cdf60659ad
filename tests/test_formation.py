"""Formation geometry (skynet/formation.py): eqs. 4.9, 4.10, 5.16-5.18 and the fit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from skynet import formation as fm

finite = st.floats(-500, 500, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
quat = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4).filter(
    lambda q: np.linalg.norm(q) > 0.2)


def _offsets(draw_seed: int, n: int) -> np.ndarray:
    """A non-degenerate random shape of n members (members >= 1 m apart, not collinear)."""
    rng = np.random.default_rng(draw_seed)
    while True:
        r = rng.uniform(-5, 5, size=(n, 3))
        r -= r.mean(axis=0)
        if fm.min_pair_distance(r) > 1.0 and np.linalg.matrix_rank(r - r[0], tol=0.5) >= 2:
            return r


CH6 = np.array([[0.0, 2, 0], [-2, -1, 0], [2, -1, 0]])


def test_identity_heading_north_and_positions_by_hand():
    r = fm.yaw_rotation(np.pi / 2)
    np.testing.assert_allclose(r, np.eye(3), atol=1e-12)
    # Heading east: forward (y_F) -> +x, right (x_F) -> -y.
    re = fm.yaw_rotation(0.0)
    p = fm.positions([10.0, 20.0, 5.0], re, CH6)
    np.testing.assert_allclose(p, [[12, 20, 5], [9, 22, 5], [9, 18, 5]], atol=1e-12)


def test_velocity_includes_omega_cross_r():
    # A formation turning at 0.5 rad/s while hovering: member 1 at 2 m forward
    # (north) moves west at 1 m/s (ω × r = 0.5 z × 2 y = -1 x).
    v = fm.velocities([0, 0, 0], np.eye(3), [0, 0, 0.5], CH6)
    np.testing.assert_allclose(v[0], [-1.0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(v[1], [0.5, -1.0, 0], atol=1e-12)


@given(yaw=angle, rate=st.floats(-1, 1, allow_nan=False), v=vec3)
def test_velocity_matches_finite_difference_of_positions(yaw, rate, v):
    dt = 1e-6
    p0 = fm.positions(np.zeros(3), fm.yaw_rotation(yaw), CH6)
    p1 = fm.positions(v * dt, fm.yaw_rotation(yaw + rate * dt), CH6)
    _, vel = fm.member_references(np.zeros(3), v, yaw, rate, CH6)
    np.testing.assert_allclose((p1 - p0) / dt, vel, atol=1e-3 * (1 + np.abs(v).max()))


@given(p_f=vec3, q=quat, seed=st.integers(0, 10_000), n=st.integers(3, 6))
def test_fit_recovers_pose_full_rotation(p_f, q, seed, n):
    r = _offsets(seed, n)
    rot = Rotation.from_quat(q).as_matrix()
    meas = fm.positions(p_f, rot, r)
    got = fm.fit(meas, r, yaw_only=False)
    np.testing.assert_allclose(got.pos_enu_m, p_f, atol=1e-6)
    np.testing.assert_allclose(got.r_of, rot, atol=1e-6)
    assert got.rms_m < 1e-6


@given(p_f=vec3, yaw=angle, seed=st.integers(0, 10_000), n=st.integers(3, 6),
       missing=st.integers(0, 5))
def test_fit_yaw_only_with_one_member_missing(p_f, yaw, seed, n, missing):
    r = _offsets(seed, n)
    meas = fm.positions(p_f, fm.yaw_rotation(yaw), r)
    meas[missing % n] = np.nan
    got = fm.fit(meas, r)
    assert not got.used[missing % n] and got.used.sum() == n - 1
    np.testing.assert_allclose(got.pos_enu_m, p_f, atol=1e-6)
    assert abs(math.remainder(got.yaw_rad - yaw, 2 * math.pi)) < 1e-6


@given(p_f=vec3, yaw=angle)
def test_fit_full_3d_with_member_masked_out_keeps_z_up(p_f, yaw):
    meas = fm.positions(p_f, fm.yaw_rotation(yaw), CH6)
    got = fm.fit(meas, CH6, mask=[True, False, True], yaw_only=False)
    np.testing.assert_allclose(got.pos_enu_m, p_f, atol=1e-5)
    np.testing.assert_allclose(got.r_of, fm.yaw_rotation(yaw), atol=1e-5)


def test_fit_least_squares_with_noise_beats_the_plain_mean():
    rng = np.random.default_rng(3)
    truth = np.array([5.0, -3.0, 12.0])
    offsets = np.array([[0.0, 0, 2], [3, 0, -1], [-3, 0, -1], [0, 3, 0]]) - [0, 0.75, 0]
    meas = fm.positions(truth, fm.yaw_rotation(0.3), offsets) + rng.normal(0, 0.05, (4, 3))
    got = fm.fit(meas, offsets)
    assert np.linalg.norm(got.pos_enu_m - truth) < 0.1
    assert abs(got.yaw_rad - 0.3) < 0.05


def test_fit_without_members_raises():
    with pytest.raises(fm.FormationError):
        fm.fit(np.full((3, 3), np.nan), CH6)


@given(q=quat, e=vec3)
def test_error_in_formation_frame_rotates_back(q, e):
    rot = Rotation.from_quat(q).as_matrix()
    e_f = fm.error_formation(e, rot)
    np.testing.assert_allclose(rot @ e_f, e, atol=1e-9)          # R_OF e^F = e
    np.testing.assert_allclose(np.linalg.norm(e_f), np.linalg.norm(e), rtol=1e-9)
    # A member displaced by R_OF d from its slot has e^F = -d (eq. 5.16, 5.17).
    ref = fm.positions(np.zeros(3), rot, CH6)
    act = ref + (rot @ np.array([0.5, -0.2, 0.1]))
    np.testing.assert_allclose(fm.error_formation(fm.error_inertial(ref, act), rot),
                               np.tile([-0.5, 0.2, -0.1], (3, 1)), atol=1e-9)


def test_error_formation_concrete_heading_east():
    # Heading east, an error of +1 m north is 1 m to the left, i.e. x_F = -1.
    np.testing.assert_allclose(fm.error_formation([0.0, 1.0, 0.0], fm.yaw_rotation(0.0)),
                               [-1.0, 0, 0], atol=1e-12)


def test_shapes():
    tri = fm.triangle(2.0)
    np.testing.assert_allclose(tri.mean(axis=0), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(tri, axis=1), 2.0)
    line = fm.alignment(CH6, 2.5)
    np.testing.assert_allclose(line[:, 0], 0)
    assert line[0, 1] == pytest.approx(2.5)              # UAV 1 (foremost) stays in front
    assert fm.min_pair_distance(line) == pytest.approx(2.5)
    rot = fm.rotated(CH6, np.pi / 2)
    np.testing.assert_allclose(rot[0], CH6[0], atol=1e-12)  # UAV 1 on the axis keeps its path
    np.testing.assert_allclose(np.abs(rot[1:, 2]), 2.0, atol=1e-12)
    shr = fm.scaled(CH6, 0.5)
    np.testing.assert_allclose(shr, CH6 * 0.5)
    assert fm.formation_radius(CH6) == pytest.approx(math.sqrt(5))
    for s in fm.Shape:
        assert fm.shape_offsets(s, CH6).shape == (3, 3)


@settings(max_examples=50)
@given(yaw=angle)
def test_yaw_rotation_roundtrip_and_heading(yaw):
    r = fm.yaw_rotation(yaw)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert abs(math.remainder(float(fm.yaw_of_rotation(r)) - yaw, 2 * math.pi)) < 1e-9
    fwd = r @ [0.0, 1.0, 0.0]
    assert abs(math.remainder(float(fm.heading_yaw(fwd)) - yaw, 2 * math.pi)) < 1e-9


def test_batched_over_time():
    yaw = np.linspace(0, 1, 5)
    p = fm.positions(np.zeros((5, 3)), fm.yaw_rotation(yaw), CH6)
    assert p.shape == (5, 3, 3)
    e = fm.error_formation(p, fm.yaw_rotation(yaw))
    np.testing.assert_allclose(e, np.broadcast_to(CH6, (5, 3, 3)), atol=1e-12)
