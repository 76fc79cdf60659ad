"""Formation initialisation: assign UAVs to slots and build their transfer paths (section 4.3.3).

Slots are the members' positions at the formation start. The assignment
minimises the total take-off-to-slot distance
(``scipy.optimize.linear_sum_assignment``); for up to 7 UAVs every
permutation is also scored so that, among assignments, the one with the
fewest crossing transfer paths wins (ties: shortest total distance). Two
transfers "cross" when they come within
2 r_Q of each other on their horizontal legs. The transfer path climbs vertically from take-off to
the slot's altitude and then flies straight to the slot; these are the
paths the agents' crossing, conflict and deadlock checks (Fig. 4.3) run on.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import linear_sum_assignment


def segment_distance(p1, q1, p2, q2) -> float:
    """Smallest distance between 3-D segments p1-q1 and p2-q2 (m)."""
    p1, q1, p2, q2 = (np.asarray(v, float) for v in (p1, q1, p2, q2))
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    if a <= 1e-12 and e <= 1e-12:
        return float(np.linalg.norm(r))
    if a <= 1e-12:
        s, t = 0.0, np.clip(f / e, 0, 1)
    else:
        c = d1 @ r
        if e <= 1e-12:
            t, s = 0.0, np.clip(-c / a, 0, 1)
        else:
            b = d1 @ d2
            den = a * e - b * b
            s = np.clip((b * f - c * e) / den, 0, 1) if den > 1e-12 else 0.0
            t = (b * s + f) / e
            if t < 0:
                t, s = 0.0, np.clip(-c / a, 0, 1)
            elif t > 1:
                t, s = 1.0, np.clip((b - c) / a, 0, 1)
    return float(np.linalg.norm(p1 + d1 * s - (p2 + d2 * t)))


def crossings(takeoff, slots, perm, r_q: float) -> int:
    """Number of transfer pairs whose horizontal legs (from above the take-off point at
    the slot's altitude, to the slot) come within 2 r_Q of each other."""
    n = len(takeoff)
    tk = np.asarray(takeoff, float)
    sl = np.asarray(slots, float)

    def leg(i):
        s = sl[perm[i]]
        return np.array([tk[i, 0], tk[i, 1], s[2]]), s
    return sum(segment_distance(*leg(i), *leg(j)) < 2 * r_q for i in range(n) for j in range(i + 1, n))


def assign(takeoff, slots, r_q: float) -> tuple[np.ndarray, dict]:
    """Slot index per take-off row, and a summary (naive and chosen crossings, distance)."""
    tk, sl = np.asarray(takeoff, float), np.asarray(slots, float)
    cost = np.linalg.norm(tk[:, None] - sl[None], axis=-1)
    _, perm = linear_sum_assignment(cost)
    best = (crossings(tk, sl, perm, r_q), float(cost[np.arange(len(tk)), perm].sum()), tuple(perm))
    if len(tk) <= 7:
        for p in itertools.permutations(range(len(tk))):
            cand = (crossings(tk, sl, p, r_q), float(cost[np.arange(len(tk)), list(p)].sum()), tuple(p))
            if cand[:2] < best[:2]:
                best = cand
    ident = tuple(range(len(tk)))
    summary = {"naive_crossings": crossings(tk, sl, ident, r_q), "crossings": best[0],
               "total_distance_m": best[1]}
    return np.array(best[2], int), summary


def transfer_path(takeoff, slot, speed_mps: float, spacing_m: float = 0.25) -> np.ndarray:
    """[t, x, y, z] samples (K, 4): vertical climb to the slot's altitude, then straight."""
    a = np.asarray(takeoff, float)
    b = np.asarray(slot, float)
    corner = np.array([a[0], a[1], b[2]])
    pts = [a]
    for p0, p1 in ((a, corner), (corner, b)):
        L = float(np.linalg.norm(p1 - p0))
        n = max(int(np.ceil(L / spacing_m)), 1)
        pts.extend(p0 + (p1 - p0) * (k / n) for k in range(1, n + 1))
    pts = np.array(pts)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    return np.column_stack([s / speed_mps, pts])
