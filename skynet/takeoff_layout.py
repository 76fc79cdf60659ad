"""Where the UAVs stand before take-off when the mission file does not say.

The default layout is one row on the ground behind the formation's start,
across the direction of flight (start to target), spaced ``2 r_Q`` plus a
margin so that no two UAVs start closer than the separation limit (eq. 6.1)
with room for take-off drift; it is moved back (then sideways) until every
position is inside the site bounds and clear of every obstacle cylinder by
``r_Q`` plus the margin (or, at the site's edge, placed ahead of the start).
The planner then assigns positions to formation
slots (rcu/planning/init_assign). Pure: arrays in, arrays out.
"""

from __future__ import annotations

import numpy as np

#: Added to the separation 2 r_Q between neighbours, and to r_Q around obstacles (m): GNSS
#: drift of a landed multicopter plus its take-off sway.
TAKEOFF_MARGIN_M = 1.5
#: Distances behind the start tried for the row, nearest first (m); negative ones are ahead
#: of it, for a start at the edge of the site (the UAVs transfer to their slots either way).
BACK_STEPS_M = (6.0, 10.0, 15.0, 20.0, 30.0, 40.0, 3.0, -6.0, -10.0, -15.0)
#: Sideways shifts tried at each distance, in units of the row's length.
SIDE_STEPS = (0.0, 0.5, -0.5, 1.0, -1.0)


def row_spacing_m(r_q: float) -> float:
    """Neighbour spacing of the default row (m)."""
    return 2.0 * r_q + TAKEOFF_MARGIN_M


def _clear(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, centres: np.ndarray, radii: np.ndarray,
           r_q: float) -> bool:
    if np.any(points[:, :2] < lo[:2]) or np.any(points[:, :2] > hi[:2]):
        return False
    if len(radii) == 0:
        return True
    d = np.linalg.norm(points[:, None, :2] - centres[None, :, :], axis=2)
    return bool(np.all(d >= radii[None, :] + r_q + TAKEOFF_MARGIN_M))


def default_takeoffs(start_enu_m, target_enu_m, n: int, r_q: float, bounds_min, bounds_max,
                     obstacle_centres_m, obstacle_radii_m) -> np.ndarray | None:
    """(n, 3) ground positions (ENU m, z = 0) for ``n`` UAVs, or None if no
    candidate row fits inside the bounds clear of the obstacles."""
    start = np.asarray(start_enu_m, float)
    d = np.asarray(target_enu_m, float)[:2] - start[:2]
    heading = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-9 else np.array([0.0, 1.0])
    across = np.array([heading[1], -heading[0]])
    spacing = row_spacing_m(r_q)
    along = (np.arange(n) - (n - 1) / 2.0) * spacing
    row_len = max(spacing * (n - 1), spacing)
    lo, hi = np.asarray(bounds_min, float), np.asarray(bounds_max, float)
    centres = np.asarray(obstacle_centres_m, float).reshape(-1, 2)
    radii = np.asarray(obstacle_radii_m, float).reshape(-1)
    for back in BACK_STEPS_M:
        for side in SIDE_STEPS:
            c = start[:2] - back * heading + side * row_len * across
            xy = c[None, :] + along[:, None] * across[None, :]
            pts = np.column_stack([xy, np.zeros(n)])
            if _clear(pts, lo, hi, centres, radii, r_q):
                return pts
    return None
