"""Independent feasibility check of per-UAV trajectories (written apart from the cost).

It shares nothing with cost.py: it takes the mission and the sampled UAV
positions at common times and measures, exactly, for every sample and every
midpoint between consecutive samples:

* ``obstacle``: distance from each UAV to each solid cylinder >= r_Q;
* ``bounds``: each UAV inside [bounds_min, bounds_max];
* ``altitude``: the formation centroid inside the altitude band of (5.15),
  widened to include the start and target altitudes (a mission may start or
  end outside the band, as the ch5 example's target at 34 m does);
* ``separation``: every pair of UAVs at least 2 r_Q apart at equal times (6.1);
* ``comm_range``: every pair within d_com (6.1);
* ``progress``: the formation centroid's progress along the start->target
  axis never falls more than ``PROGRESS_TOL_M`` below its best so far (no
  doubling back) and never passes the target's projection by more than that
  (no overshoot).

Each check reports its smallest margin (m, negative = violated); the worst
violation names the check, the UAV(s), the time and the amount.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from skynet.mission import Mission

#: how far (m) the centroid may fall back along start->target, or pass beyond the target's projection:
#: above the trajectory's corner rounding and sampling jitter (cm), well below a real doubling back
PROGRESS_TOL_M = 1.0


@dataclasses.dataclass(frozen=True, slots=True)
class Violation:
    """The worst breach of one check: margin ``amount_m`` (< 0), UAV ids, time (s)."""

    check: str
    uavs: tuple[int, ...]
    t_s: float
    amount_m: float
    detail: str

    def to_dict(self) -> dict[str, Any]:
        return {"check": self.check, "uavs": list(self.uavs), "t_s": self.t_s,
                "amount_m": self.amount_m, "detail": self.detail}


@dataclasses.dataclass(frozen=True, slots=True)
class Feasibility:
    """``feasible``, the ``worst`` violation (None when feasible) and per-check margins (m)."""

    feasible: bool
    worst: Violation | None
    margins: dict[str, float]

    def to_dict(self) -> dict[str, Any]:
        return {"feasible": self.feasible, "worst_violation": None if self.worst is None else self.worst.to_dict(),
                "margins": dict(self.margins)}


def _densify(t: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Add midpoints between consecutive samples: t (T,), p (..., T, 3)."""
    tm = np.empty(2 * len(t) - 1)
    tm[0::2], tm[1::2] = t, 0.5 * (t[1:] + t[:-1])
    pm = np.empty(p.shape[:-2] + (2 * p.shape[-2] - 1, 3))
    pm[..., 0::2, :] = p
    pm[..., 1::2, :] = 0.5 * (p[..., 1:, :] + p[..., :-1, :])
    return tm, pm


def obstacle_margin(m: Mission, points) -> float:
    """Smallest (distance to any solid cylinder - r_Q) over ``points`` (N, 3), m;
    inf without obstacles. Used for the initialisation transfers."""
    if not m.obstacles or len(points) == 0:
        return float("inf")
    p = np.asarray(points, float)
    c, rad, h = m.obstacle_arrays()
    dxy = np.hypot(p[:, None, 0] - c[:, 0], p[:, None, 1] - c[:, 1])
    inside = (dxy < rad) & (p[:, None, 2] < h)
    dist = np.where(inside, -np.minimum(rad - dxy, h - p[:, None, 2]),
                    np.hypot(np.maximum(dxy - rad, 0.0), np.maximum(p[:, None, 2] - h, 0.0)))
    return float(dist.min() - m.formation.uav_radius)


def progress_margin(points, start, target, tol_m: float = PROGRESS_TOL_M) -> np.ndarray:
    """The ``progress`` margin (m, negative = violated) at each of ``points`` (T, 3):
    with s the progress along the horizontal start->target axis, the lesser of
    tol - (max so far of s - s) (doubling back) and tol + D - s (beyond the
    target's projection, D = |target - start|)."""
    p = np.asarray(points, float)
    a, b = np.asarray(start, float)[:2], np.asarray(target, float)[:2]
    d = float(np.linalg.norm(b - a))
    if d < 1e-9:
        return np.full(len(p), np.inf)
    s = (p[:, :2] - a) @ ((b - a) / d)
    return np.minimum(tol_m - (np.maximum.accumulate(s) - s), tol_m + d - s)


def doubles_back(points, start, target, tol_m: float = PROGRESS_TOL_M) -> bool:
    """Whether the path ``points`` (T, 3) doubles back or overshoots (see :func:`progress_margin`)."""
    return bool(np.min(progress_margin(points, start, target, tol_m), initial=np.inf) < 0)


def check(m: Mission, t_s, positions: dict[int, np.ndarray], tol_m: float = 1e-6) -> Feasibility:
    """Check UAV ``positions`` {id: (T, 3) ENU m} sampled at common times ``t_s`` (T,)."""
    ids = list(positions)
    n_t = len(np.asarray(t_s))
    for i in ids:
        if np.shape(positions[i]) != (n_t, 3):
            raise ValueError(f"UAV {i}: positions {np.shape(positions[i])} do not match {n_t} times")
    t, p = _densify(np.asarray(t_s, float), np.stack([np.asarray(positions[i], float) for i in ids]))
    r_q = m.formation.uav_radius
    found: list[Violation] = []
    margins: dict[str, float] = {}

    def record(name: str, margin: np.ndarray, who, detail: str):
        # margin (N, T): per UAV (or pair) and time
        k = np.unravel_index(int(np.argmin(margin)), margin.shape)
        val = float(margin[k])
        margins[name] = val
        if val < -tol_m:
            found.append(Violation(name, who(k[0]), float(t[k[1]]), val, detail(k)))

    if m.obstacles:
        c, rad, h = m.obstacle_arrays()
        dxy = np.hypot(p[..., None, 0] - c[:, 0], p[..., None, 1] - c[:, 1])       # (N, T, K)
        dr = np.maximum(dxy - rad, 0.0)
        dz = np.maximum(p[..., None, 2] - h, 0.0)
        inside = (dxy < rad) & (p[..., None, 2] < h)
        dist = np.where(inside, -np.minimum(rad - dxy, h - p[..., None, 2]), np.hypot(dr, dz))
        kk = np.argmin(dist, axis=-1)
        md = np.min(dist, axis=-1) - r_q
        record("obstacle", md, lambda i: (ids[i],),
               lambda k: f"closest obstacle {m.obstacles[int(kk[k])].name!r}")
    lo, hi = m.bounds
    mb = np.minimum((p - lo).min(axis=-1), (hi - p).min(axis=-1))
    record("bounds", mb, lambda i: (ids[i],), lambda k: "outside the site bounds")
    z0, z1 = m.leg.altitude
    z0 = min(z0, m.leg.start[2], m.leg.target[2])
    z1 = max(z1, m.leg.start[2], m.leg.target[2])
    zc = p[..., 2].mean(axis=0)[None]
    record("altitude", np.minimum(zc - z0, z1 - zc), lambda i: tuple(ids),
           lambda k: f"centroid outside the altitude band [{z0}, {z1}] m")
    if len(ids) >= 2:
        pairs = [(a, b) for a in range(len(ids)) for b in range(a + 1, len(ids))]
        d = np.stack([np.linalg.norm(p[a] - p[b], axis=-1) for a, b in pairs])
        record("separation", d - 2 * r_q, lambda i: (ids[pairs[i][0]], ids[pairs[i][1]]),
               lambda k: f"UAVs closer than 2 r_Q = {2 * r_q} m")
        record("comm_range", m.formation.comm_range - d, lambda i: (ids[pairs[i][0]], ids[pairs[i][1]]),
               lambda k: f"UAVs farther apart than comm_range = {m.formation.comm_range} m")
    centroid = p.mean(axis=0)
    record("progress", progress_margin(centroid, m.start, m.target)[None], lambda i: tuple(ids),
           lambda k: f"the centroid doubles back or passes an end of start->target by more than {PROGRESS_TOL_M} m")
    worst = min(found, key=lambda v: v.amount_m) if found else None
    return Feasibility(worst is None, worst, margins)
