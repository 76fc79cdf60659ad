"""The formation path cost J = J_F + J_R (eqs. 5.6-5.15, 6.4-6.5), vectorised over a swarm.

A candidate path is ``v`` free waypoints between the fixed start and target,
encoded as in (5.4): ``x = [x_1..x_v, y_1..y_v, z_1..z_v]``. :class:`CostModel`
is called with a whole swarm ``X`` of shape (P, 3v) and returns (P,) costs in
one numpy pass (no Python loop over particles).

Each of the v + 1 legs is split into ``segments_per_leg`` straight segments,
so L = (v + 1) * segments_per_leg, with midpoints M_l.

Our reading of (5.8)-(5.12): the obstacle reference point C_k sits on the
cylinder axis at the altitude min(z_l^M, z_k^max), so d_{l,k} (5.11) is the
distance from M_l to the cylinder's axis segment and the safe distance
d^S_{l,k} (5.8) is the radius r_k; r^S = r_Q + r_F + r_k (5.9). Inside an
IWP's corridor (the passage: half the gap either side of the IWP along
P_p P_q, ``iwp_zone_m`` either side across it), r_F is the lateral
half-width of that IWP's shape instead of the nominal radius (5.10), which
is what lets a single file pass a gap the triangle cannot.

``r_q`` here is r_Q plus the planner's safety margin (``[planner] margin_m``,
0.5 m by default), which absorbs the corner rounding of the trajectory and
the gaps between midpoints.

J_V (not in the thesis): in front of each vertical surface to inspect, the
altitude band narrows to the heights from which the level camera sees the
whole surface (assessment.view_bands); J_V is, like J3 (5.15), the sum over
the midpoints in that zone of the metres outside it, weighted by β3.

β weights (documented in docs/mission-file.md): β1 = 1 (length, m),
β2 = 1e5 (violation; J2 is an average over L·K pairs, so even a shallow
incursion over a few segments must outweigh metres of detour), β3 = 1
(altitude, sum of metres outside the band), β_R = 0.1 (IWP attraction, m).
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True, slots=True, eq=False)
class CostModel:
    """Everything the cost needs, as arrays (ENU m). See the module docstring."""

    start: np.ndarray            # (3,)
    target: np.ndarray           # (3,)
    lo: np.ndarray               # (3,) search bounds of a waypoint
    hi: np.ndarray               # (3,)
    waypoints: int               # v
    centers: np.ndarray          # (K, 2)
    radii: np.ndarray            # (K,)
    heights: np.ndarray          # (K,)
    r_q: float
    r_f: float
    z_band: tuple[float, float]
    beta: tuple[float, float, float] = (1.0, 1.0e5, 1.0)
    beta_r: float = 0.1
    segments_per_leg: int = 10
    iwp_xy: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))   # (M, 2)
    iwp_zone_m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))    # (M,)
    iwp_r_f: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))       # (M,)
    iwp_axis: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))  # (M, 2) unit P_p -> P_q
    iwp_half_gap: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))  # (M,)
    view_bands: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 9)))  # (S, 10) J_V

    @property
    def dim(self) -> int:
        return 3 * self.waypoints

    @property
    def lo_vec(self) -> np.ndarray:
        """Lower bounds of the search space (3v,), in the (5.4) layout."""
        return np.repeat(self.lo, self.waypoints)

    @property
    def hi_vec(self) -> np.ndarray:
        return np.repeat(self.hi, self.waypoints)

    def decode(self, x) -> np.ndarray:
        """Particle(s) (..., 3v) -> free waypoints (..., v, 3) (eq. 5.4 layout)."""
        x = np.asarray(x, float)
        v = self.waypoints
        return np.stack([x[..., :v], x[..., v:2 * v], x[..., 2 * v:]], axis=-1)

    def encode(self, wps) -> np.ndarray:
        """Free waypoints (..., v, 3) -> particle(s) (..., 3v)."""
        w = np.asarray(wps, float)
        return np.concatenate([w[..., 0], w[..., 1], w[..., 2]], axis=-1)

    def full_path(self, x) -> np.ndarray:
        """Start, the free waypoints, target: (..., v + 2, 3)."""
        w = self.decode(x)
        lead = w.shape[:-2]
        s = np.broadcast_to(self.start, lead + (1, 3))
        t = np.broadcast_to(self.target, lead + (1, 3))
        return np.concatenate([s, w, t], axis=-2)

    def nodes(self, x) -> np.ndarray:
        """Segment end nodes P_{i,l}, l = 0..L: (..., L + 1, 3)."""
        p = self.full_path(x)
        a, b = p[..., :-1, :], p[..., 1:, :]
        n = self.segments_per_leg
        frac = np.arange(n) / n
        pts = a[..., :, None, :] + (b - a)[..., :, None, :] * frac[:, None]
        lead = pts.shape[:-3]
        pts = pts.reshape(lead + (-1, 3))
        return np.concatenate([pts, p[..., -1:, :]], axis=-2)

    def terms(self, x) -> dict[str, np.ndarray]:
        """All cost terms for particle(s) ``x`` (P, 3v): J1, J2, J3, JR, JV and J, each (P,)."""
        x = np.atleast_2d(np.asarray(x, float))
        path = self.full_path(x)                                    # (P, v+2, 3)
        leg = np.diff(path, axis=1)
        j1 = np.sqrt(leg[..., 0] ** 2 + leg[..., 1] ** 2 + leg[..., 2] ** 2).sum(axis=1)   # (5.7), collinear sub-segments
        n = self.segments_per_leg
        frac = (np.arange(n) + 0.5) / n
        mid = np.empty((len(x), leg.shape[1], n, 3))                # M_l, built per axis (fast)
        for ax in range(3):
            mid[..., ax] = path[:, :-1, ax, None] + leg[..., ax, None] * frac
        mid = mid.reshape(len(x), -1, 3)
        j2 = self._violation(mid)
        j3 = altitude_cost(mid[..., 2], *self.z_band)
        jv = view_cost(mid, self.view_bands, self.z_band)
        if len(self.iwp_xy):
            nodes = self.nodes(x)
            dxy = nodes[:, 1:, None, :2] - self.iwp_xy[None, None]   # (P, L, M, 2)
            jr = np.sqrt(np.sum(dxy * dxy, axis=-1)).mean(axis=(1, 2))  # (6.5)
        else:
            jr = np.zeros(len(x))
        b1, b2, b3 = self.beta
        with np.errstate(invalid="ignore"):
            j = b1 * j1 + b2 * j2 + b3 * (j3 + jv) + self.beta_r * jr      # (5.6), (6.4), J_V
        return {"J1": j1, "J2": j2, "J3": j3, "JR": jr, "JV": jv, "J": j}

    def __call__(self, x) -> np.ndarray:
        """Total cost J for a swarm (P, 3v) -> (P,)."""
        return self.terms(x)["J"]

    def _violation(self, mid: np.ndarray) -> np.ndarray:
        """J2 (5.11)-(5.14) for midpoints (P, L, 3) -> (P,).

        Speed matters (one call per optimiser iteration for the whole swarm):
        float32, |M - C|² from one homogeneous matrix product, the height term
        only for obstacles lower than the highest midpoint, and
        mean(max(1 - d/r^S, 0)) computed as 1 - mean(min(d/r^S, 1)).
        """
        k = len(self.radii)
        if k == 0:
            return np.zeros(mid.shape[0])
        n_p, n_l = mid.shape[:2]
        x = mid[..., 0].reshape(-1)
        y = mid[..., 1].reshape(-1)
        z = mid[..., 2].reshape(-1)
        f32 = np.float32
        a = np.empty((len(x), 4), f32)
        a[:, 0] = x
        a[:, 1] = y
        a[:, 2] = x * x + y * y       # (not .sum(axis=1): numpy reduces a short axis slowly)
        a[:, 3] = 1.0
        c = self.centers
        b = np.empty((4, k), f32)
        b[:2] = -2.0 * c.T
        b[2] = 1.0
        b[3] = (c * c).sum(axis=1)
        d2 = a @ b                                                     # |M - C|², (P·L, K)
        np.maximum(d2, 0.0, out=d2)
        low = np.flatnonzero(self.heights < z.max())
        if len(low):                                                   # C_k at min(z, z_k^max):
            dz = np.maximum(z[:, None] - self.heights[low], 0.0).astype(f32)   # only above the top counts
            d2[:, low] += dz * dz
        d = np.sqrt(d2, out=d2).reshape(n_p, n_l, k)                   # (5.11)
        if len(self.iwp_xy):
            rel = mid[:, :, None, :2] - self.iwp_xy                    # (P, L, M, 2)
            e = self.iwp_axis
            ax = rel[..., 0] * e[:, 0] + rel[..., 1] * e[:, 1]         # along P_p -> P_q
            ac = rel[..., 1] * e[:, 0] - rel[..., 0] * e[:, 1]         # across, along the passage
            inside = (np.abs(ax) <= self.iwp_half_gap) & (np.abs(ac) <= self.iwp_zone_m)
            zone_rf = np.where(inside, self.iwp_r_f, np.inf).min(axis=-1)
            r_f = np.minimum(self.r_f, zone_rf)[:, :, None]
            d *= (1.0 / (self.r_q + r_f + self.radii)).astype(f32)     # (5.8)-(5.10)
        else:
            d *= (1.0 / (self.r_q + self.r_f + self.radii)).astype(f32)
        np.minimum(d, 1.0, out=d)                                      # (5.12): max(1 - d/r^S, 0)
        return 1.0 - d.mean(axis=(1, 2), dtype=np.float64)             # (5.13), (5.14)


def altitude_cost(z, z_min: float, z_max: float) -> np.ndarray:
    """J3 (5.15): Σ_l δ_l over the last axis of ``z`` (m); inf where any z <= 0."""
    z = np.asarray(z, float)
    delta = np.where(z > z_max, z - z_max, np.where(z < z_min, z_min - z, 0.0))
    out = delta.sum(axis=-1)
    return np.where(np.any(z <= 0, axis=-1), np.inf, out)


def view_limits(pts: np.ndarray, bands: np.ndarray, z_band: tuple[float, float]):
    """The view altitude limits at points ``pts`` (..., 3) ENU m for view ``bands``
    (S, 10) (assessment.view_bands): per band, which points are in its zone and
    the altitudes from which a level camera at the point's distance d sees the
    whole surface, [z_top - k d, z_bot + k d] (its mid-height when empty),
    clipped to the altitude band ``z_band``. Yields (zone, lo, hi), each (...,)."""
    for ox, oy, nx, ny, a_lo, a_hi, d_max, z_bot, z_top, k in bands:
        rx, ry = pts[..., 0] - ox, pts[..., 1] - oy
        depth = rx * nx + ry * ny
        along = ry * nx - rx * ny
        zone = (depth >= 0.0) & (depth <= d_max) & (along >= a_lo) & (along <= a_hi)
        mid_h = 0.5 * (z_bot + z_top)
        lo = np.clip(np.minimum(z_top - k * depth, mid_h), *z_band)
        hi = np.clip(np.maximum(z_bot + k * depth, mid_h), *z_band)
        yield zone, lo, hi


def view_cost(mid: np.ndarray, bands: np.ndarray, z_band: tuple[float, float]) -> np.ndarray:
    """J_V for midpoints ``mid`` (P, L, 3) ENU m: Σ over each view band's zone of
    the metres outside its limits (:func:`view_limits`) -> (P,)."""
    out = np.zeros(mid.shape[0])
    z = mid[..., 2]
    for zone, lo, hi in view_limits(mid, bands, z_band):
        out += np.where(zone, np.maximum(lo - z, 0.0) + np.maximum(z - hi, 0.0), 0.0).sum(axis=1)
    return out


def path_length(points) -> float:
    """Length of a polyline (N, 3), m (J1 of eq. 5.7 for one path)."""
    p = np.asarray(points, float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
