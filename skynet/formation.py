"""Formation geometry: the virtual rigid body of thesis sections 4.3.3, 5.2.5 and 6.2.

Pure numpy. Frames:

* ``{O}``: the site's local ENU frame, metres, z up (ARCHITECTURE.md).
* ``{F}``: the formation frame, origin at the formation centroid P_F. Our
  convention (documented in docs/mission-file.md): **x_F right, y_F forward
  (along the direction of travel), z_F up**. The planner's formation frame is
  yaw-only: it turns with the path heading and never pitches or rolls, so a
  formation flying north has ``R_OF = I`` and its offsets read directly as
  east/north/up. (The thesis draws z_F down, Fig. 4.2; with z up the
  offsets of a mission file keep the sign a user expects for "above".)

Member slot offsets ``r_i`` (the ΔT_n of eq. 5.18) are rows of an ``(N, 3)``
array in ``{F}``. Every function broadcasts over leading time axes: a
centroid ``(..., 3)`` with rotations ``(..., 3, 3)`` and offsets ``(N, 3)``
or ``(..., N, 3)`` gives member positions ``(..., N, 3)``.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

__all__ = [
    "FormationError", "Shape", "FormationFit",
    "positions", "velocities", "error_inertial", "error_formation", "member_references",
    "yaw_rotation", "yaw_of_rotation", "heading_yaw", "omega_from_yaw_rate",
    "triangle", "alignment", "rotated", "scaled", "shape_offsets", "formation_radius",
    "min_pair_distance", "max_pair_distance", "fit",
]


class FormationError(ValueError):
    """A formation-geometry problem (no members to fit, bad shapes)."""


class Shape(enum.StrEnum):
    """Formation topologies of section 6.2.1 (Fig. 6.1); each reads and writes as its value."""

    NOMINAL = "nominal"        # the mission's own offsets (a triangle in both examples)
    TRIANGLE = "triangle"      # an equilateral horizontal triangle, UAV 1 forward
    ALIGNMENT = "alignment"    # single file along the direction of travel (narrow passages)
    ROTATION = "rotation"      # the nominal shape rotated rigidly about the forward axis
    SHRINK = "shrink"          # the nominal shape scaled towards the centroid


# --- kinematics: eqs. 4.9, 4.10, 5.16-5.18 ------------------------------------------------

def positions(p_f, r_of, offsets) -> np.ndarray:
    """Member positions P_i = P_F + R_OF r_i (eq. 4.9), ENU m.

    ``p_f`` (..., 3), ``r_of`` (..., 3, 3), ``offsets`` (N, 3) or (..., N, 3) in {F}.
    Returns (..., N, 3).
    """
    p_f = np.asarray(p_f, float)
    r_of = np.asarray(r_of, float)
    r = np.asarray(offsets, float)
    rotated_ = np.einsum("...ij,...nj->...ni", r_of, r)
    return p_f[..., None, :] + rotated_


def velocities(v_f, r_of, omega_f, offsets, offset_rates=None) -> np.ndarray:
    """Member reference velocities (eq. 4.10), ENU m/s.

    V_i = V_F + R_OF dr_i/dt + ω_F × (R_OF r_i). ``v_f`` (..., 3),
    ``omega_f`` (..., 3) is the formation's angular velocity in {O} (rad/s),
    ``offset_rates`` the time derivative of the offsets in {F} (m/s; zero for
    a rigid formation, non-zero during a transformation). Returns (..., N, 3).
    """
    v_f = np.asarray(v_f, float)
    r_of = np.asarray(r_of, float)
    w = np.asarray(omega_f, float)
    arm = np.einsum("...ij,...nj->...ni", r_of, np.asarray(offsets, float))
    out = v_f[..., None, :] + np.cross(w[..., None, :], arm)
    if offset_rates is not None:
        out = out + np.einsum("...ij,...nj->...ni", r_of, np.asarray(offset_rates, float))
    return out


def error_inertial(pos_ref_enu_m, pos_enu_m) -> np.ndarray:
    """Position error e_n = P_n,d - P_n in {O} (eq. 5.16), m."""
    return np.asarray(pos_ref_enu_m, float) - np.asarray(pos_enu_m, float)


def error_formation(err_enu_m, r_of) -> np.ndarray:
    """Error in the formation frame e^F = R_FO e = R_OF^T e (eq. 5.17), m.

    ``err_enu_m`` (..., 3) or (..., N, 3) with ``r_of`` (..., 3, 3).
    """
    e = np.asarray(err_enu_m, float)
    r_of = np.asarray(r_of, float)
    if e.ndim == r_of.ndim:  # (..., N, 3) against (..., 3, 3)
        return np.einsum("...ji,...nj->...ni", r_of, e)
    return np.einsum("...ji,...j->...i", r_of, e)


def member_references(p_f, v_f, yaw_rad, yaw_rate_rps, offsets, offset_rates=None):
    """T_n = T_F* + ΔT_n (eq. 5.18, 6.8) for a yaw-only formation frame.

    Centroid reference ``p_f``/``v_f`` (..., 3) ENU, heading ``yaw_rad`` (...)
    and its rate (rad/s); offsets (N, 3) or (..., N, 3) in {F}. Returns
    ``(pos (..., N, 3), vel (..., N, 3))`` in ENU m and m/s.
    """
    r_of = yaw_rotation(yaw_rad)
    omega = omega_from_yaw_rate(yaw_rate_rps)
    return (positions(p_f, r_of, offsets),
            velocities(v_f, r_of, omega, offsets, offset_rates))


# --- yaw-only formation attitude --------------------------------------------------------

def yaw_rotation(yaw_rad) -> np.ndarray:
    """R_OF of a formation heading along ENU yaw ``yaw_rad`` (from east, CCW).

    y_F (forward) -> (cos ψ, sin ψ, 0); x_F (right) -> (sin ψ, -cos ψ, 0);
    z_F -> up. Heading north (ψ = π/2) gives the identity. Shape (..., 3, 3).
    """
    a = np.asarray(yaw_rad, float) - np.pi / 2
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def yaw_of_rotation(r_of) -> np.ndarray:
    """The heading ψ (ENU yaw of the forward axis y_F) of rotation(s) R_OF, rad."""
    r = np.asarray(r_of, float)
    return np.arctan2(r[..., 1, 1], r[..., 0, 1])


def heading_yaw(vel_enu, fallback_rad: float = np.pi / 2) -> np.ndarray:
    """ENU yaw of the horizontal part of direction(s) ``vel_enu`` (..., 3), rad.

    Where the horizontal speed is ~0 (vertical motion), ``fallback_rad`` is used.
    """
    v = np.asarray(vel_enu, float)
    h = np.hypot(v[..., 0], v[..., 1])
    return np.where(h > 1e-9, np.arctan2(v[..., 1], v[..., 0]), fallback_rad)


def omega_from_yaw_rate(yaw_rate_rps) -> np.ndarray:
    """Angular velocity ω_F = (0, 0, dψ/dt) of a yaw-only formation, rad/s, (..., 3)."""
    r = np.asarray(yaw_rate_rps, float)
    z = np.zeros_like(r)
    return np.stack([z, z, r], -1)


# --- shapes (section 6.2.1) -------------------------------------------------------------

def triangle(radius_m: float) -> np.ndarray:
    """Equilateral horizontal triangle of circumradius ``radius_m``: UAV 1 forward,
    UAV 2 rear left, UAV 3 rear right. Offsets (3, 3) in {F}, centroid at 0."""
    ang = np.pi / 2 + np.array([0.0, 2 * np.pi / 3, -2 * np.pi / 3])
    return np.stack([radius_m * np.cos(ang), radius_m * np.sin(ang), np.zeros(3)], -1)


def alignment(offsets, spacing_m: float) -> np.ndarray:
    """Single file along the forward axis y_F, ``spacing_m`` apart, centred on 0.

    Members keep their forward order (the foremost stays in front; ties broken
    by x then index), so the transformation does not swap members; heights are
    set to the mean height so the column is level.
    """
    r = np.asarray(offsets, float)
    n = len(r)
    order = np.lexsort((np.arange(n), r[:, 0], -r[:, 1]))  # foremost first
    out = np.zeros_like(r)
    out[order, 1] = spacing_m * ((n - 1) / 2 - np.arange(n))
    out[:, 2] = r[:, 2].mean()
    return out


def axis_rotation(axis, angle_rad: float) -> np.ndarray:
    """The rotation matrix of ``angle_rad`` about ``axis`` (Rodrigues' formula)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * kx + (1.0 - math.cos(angle_rad)) * (kx @ kx)


def align(a, b, weights=None) -> np.ndarray:
    """The rotation C minimising Σ w_i ||a_i - C b_i||² (Kabsch, by SVD; a proper
    rotation, det +1). Rows of ``b`` must span at least a plane."""
    w = np.ones(len(a)) if weights is None else np.asarray(weights, float)
    u, _, vt = np.linalg.svd((np.asarray(a, float) * w[:, None]).T @ np.asarray(b, float))
    d = 1.0 if np.linalg.det(u @ vt) >= 0.0 else -1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


def rotated(offsets, angle_rad: float, axis=(0.0, 1.0, 0.0)) -> np.ndarray:
    """The shape rotated rigidly by ``angle_rad`` about ``axis`` in {F} (default the
    forward axis: a horizontal triangle becomes a vertical one, Fig. 6.4c)."""
    return np.asarray(offsets, float) @ axis_rotation(axis, angle_rad).T


def scaled(offsets, factor: float) -> np.ndarray:
    """The shape scaled towards its centroid by ``factor`` (shrink for factor < 1)."""
    r = np.asarray(offsets, float)
    c = r.mean(axis=0)
    return c + factor * (r - c)


def shape_offsets(shape: Shape, nominal, *, spacing_m: float = 2.0, angle_rad: float = np.pi / 2,
                  factor: float = 0.5) -> np.ndarray:
    """Offsets of ``shape`` derived from the ``nominal`` offsets (N, 3)."""
    nominal = np.asarray(nominal, float)
    if shape is Shape.NOMINAL:
        return nominal.copy()
    if shape is Shape.TRIANGLE:
        if len(nominal) != 3:
            raise FormationError("a triangle needs exactly 3 members")
        return triangle(formation_radius(nominal))
    if shape is Shape.ALIGNMENT:
        return alignment(nominal, spacing_m)
    if shape is Shape.ROTATION:
        return rotated(nominal, angle_rad)
    if shape is Shape.SHRINK:
        return scaled(nominal, factor)
    raise FormationError(f"unknown shape {shape!r}")


def formation_radius(offsets) -> float:
    """r_F = max_i ||r_i|| (eq. 5.10), the distance of the farthest member from the
    formation origin (the centroid), m."""
    r = np.asarray(offsets, float)
    return float(np.max(np.linalg.norm(r, axis=-1))) if len(r) else 0.0


def min_pair_distance(points) -> float:
    """Smallest distance between two rows of ``points`` (N, 3); inf if N < 2."""
    p = np.asarray(points, float)
    if len(p) < 2:
        return math.inf
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    return float(d[np.triu_indices(len(p), 1)].min())


def max_pair_distance(points) -> float:
    """Largest distance between two rows of ``points`` (N, 3); 0 if N < 2."""
    p = np.asarray(points, float)
    if len(p) < 2:
        return 0.0
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    return float(d.max())


# --- inverse kinematics: fit P_F, R_OF to measured member positions (section 4.3.3) -----

@dataclasses.dataclass(frozen=True, slots=True)
class FormationFit:
    """Least-squares fit of the virtual body to measured member positions.

    ``pos_enu_m`` is the fitted P_F, ``r_of`` the fitted R_OF, ``yaw_rad`` its
    heading (ENU yaw of y_F), ``rms_m`` the RMS residual over the members used,
    ``used`` a boolean mask of the members that entered the fit.
    """

    pos_enu_m: np.ndarray
    r_of: np.ndarray
    yaw_rad: float
    rms_m: float
    used: np.ndarray


def fit(measured_enu_m, offsets, *, mask=None, yaw_only: bool = True,
        yaw_hint_rad: float = np.pi / 2) -> FormationFit:
    """Estimate P_F and R_OF from measured member positions (the "inverse kinematics").

    Minimises Σ_i ||P_i - P_F - R_OF r_i||² over the members present. Members
    are absent where ``mask`` is False or their row holds a NaN, so a fit
    works with a member missing. ``yaw_only`` (the planner's and the agent's
    convention) restricts R_OF to a rotation about z, closed-form 2-D
    Procrustes; otherwise the full SO(3) fit is Kabsch's
    (:func:`align`). With two members a full 3-D fit is
    underdetermined (roll about their baseline); it is resolved by keeping z_F
    closest to up. With one member, the heading is ``yaw_hint_rad``.

    Raises FormationError when no member is present.
    """
    p = np.asarray(measured_enu_m, float)
    r = np.asarray(offsets, float)
    if p.shape != r.shape or p.ndim != 2 or p.shape[1] != 3:
        raise FormationError(f"measured {p.shape} and offsets {r.shape} must both be (N, 3)")
    used = np.all(np.isfinite(p), axis=1)
    if mask is not None:
        used &= np.asarray(mask, bool)
    k = int(used.sum())
    if k == 0:
        raise FormationError("no member position to fit the formation to")
    pu, ru = p[used], r[used]
    pc, rc = pu.mean(axis=0), ru.mean(axis=0)
    a, b = pu - pc, ru - rc  # centred: a_i ≈ R b_i
    if yaw_only or k == 1:
        # 2-D Procrustes about z: rotation angle maximising Σ a_h · Rz b_h.
        s = float(np.sum(b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0]))
        c = float(np.sum(b[:, 0] * a[:, 0] + b[:, 1] * a[:, 1]))
        if math.hypot(s, c) > 1e-12:
            yaw = math.atan2(s, c) + np.pi / 2
        else:
            yaw = yaw_hint_rad
        rot = yaw_rotation(yaw)
    else:
        if np.linalg.matrix_rank(b, tol=1e-9) >= 2:
            rot = align(a, b)
        else:
            # Degenerate (collinear members): add "z_F is up" as a weak vector pair.
            scale = float(np.sum(b * b)) or 1.0
            aa = np.vstack([a, [0.0, 0.0, 1.0]])
            bb = np.vstack([b, [0.0, 0.0, 1.0]])
            w = np.r_[np.ones(len(a)), 1e-6 * scale]
            rot = align(aa, bb, weights=w)
        yaw = float(yaw_of_rotation(rot))
    p_f = pc - rot @ rc
    res = pu - (p_f + ru @ rot.T)
    rms = float(np.sqrt(np.mean(np.sum(res * res, axis=1))))
    return FormationFit(p_f, rot, float(np.arctan2(np.sin(yaw), np.cos(yaw))), rms, used)


# --- initialisation transfer layers (agent/initcheck/routes.py: layered_routes) -------------------

#: Extra clearance over 2 r_Q between two UAVs' transfer layers (tracking error plus speed times
#: state latency), m. The agents fly their transfers on it; the mission loader checks the site's
#: ceiling leaves room for every layer.
TRANSFER_LAYER_MARGIN_M = 1.0
#: How close to its slot a UAV counts as arrived, by default (agent [flight] slot_tolerance_m), m.
DEFAULT_SLOT_TOLERANCE_M = 0.6


def transfer_layer_step_m(r_q: float, slot_tolerance_m: float = DEFAULT_SLOT_TOLERANCE_M) -> float:
    """The vertical spacing of the agents' transfer layers (m): D = 2 r_Q + margin (6.1 plus
    margin), plus the arrival tolerance, so a UAV arrived at its slot is never on a lower layer."""
    return 2.0 * r_q + TRANSFER_LAYER_MARGIN_M + slot_tolerance_m


def transfer_top_m(slot_z_max_m: float, takeoff_z_max_m: float, n: int, r_q: float,
                   slot_tolerance_m: float = DEFAULT_SLOT_TOLERANCE_M) -> float:
    """The altitude of the highest of ``n`` transfer layers (m): the first one step above the
    highest slot and take-off, each next one step above it."""
    return max(slot_z_max_m, takeoff_z_max_m) + n * transfer_layer_step_m(r_q, slot_tolerance_m)
