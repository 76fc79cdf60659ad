"""The view altitude J_V (rcu/planning/cost.py:view_cost, assessment.view_bands): the
planned path passes each vertical surface at an altitude from which the level
camera sees its whole height, whatever the seed."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from rcu.planning import plan_mission
from rcu.planning.assessment import footprint_m, view_bands
from rcu.planning.cost import view_cost
from skynet.mission import load_mission

CH6 = pathlib.Path(__file__).resolve().parents[1] / "deploy" / "missions" / "bridge-ch6.toml"


def test_view_cost_counts_the_metres_outside_what_a_level_camera_needs() -> None:
    # one face at x = 0 looking west (-x), 4 m wide (y 0..4), 9..11 m high; k = 0.5 m of
    # half footprint per metre of distance; zone 5 m deep, 1 m beyond each edge
    bands = np.array([[0.0, 0.0, -1.0, 0.0, -5.0, 1.0, 5.0, 9.0, 11.0, 0.5]])
    # along = y n_x - x n_y = -y: y in [-1, 5]
    mid = np.array([[[-4.0, 2.0, 10.0],      # d 4: sees 9..11 from z in [9, 11]: inside
                     [-1.0, 2.0, 10.7],      # d 1: half 0.5 < 1: no altitude sees it all -> mid 10: 0.7 out
                     [-2.0, 2.0, 8.5],       # d 2: half 1 -> exactly z 10: 1.5 out
                     [-2.0, 7.0, 3.0],       # beyond the zone's width: free
                     [1.0, 2.0, 3.0],        # behind the face: free
                     [-6.0, 2.0, 3.0]]])     # deeper than d_max: free
    assert view_cost(mid, bands, (7.0, 15.0))[0] == pytest.approx(0.7 + 1.5)
    # the altitude band wins over the view: a face above z_max is seen from z_max
    assert view_cost(np.array([[[-1.0, 2.0, 12.0]]]), bands, (7.0, 9.5))[0] == pytest.approx(2.5)


def test_view_bands_of_ch6_are_its_three_faces() -> None:
    m = load_mission(CH6)
    b = view_bands(m, 3.0)
    assert b.shape == (3, 10)
    np.testing.assert_allclose(b[:, 7:9], [[9.2, 11.4]] * 3)
    assert b[0, 9] == pytest.approx(float(footprint_m(m.camera, 1.0)[1]) / 2)   # s_h / 2f
    np.testing.assert_allclose(b[0, 2:4], [-1.0, 0.0])                    # pier 5 west face looks west


@pytest.mark.parametrize("seed", [1, 3, 4])
def test_every_seed_inspects_every_surface_of_ch6(seed: int) -> None:
    """Without J_V these seeds passed pier 5 or light pole 4 up to 0.6 m too high or
    0.2 m too close, and the planned footprints covered 0.73-0.82 of a face."""
    plan = plan_mission(load_mission(CH6), seed=seed)
    assert plan.feasible, plan.feasibility
    cov = {e["name"]: e["coverage"] for e in plan.assessment["surfaces"]}
    # the bound of tests/test_coverage.py: a defect outside every photo cannot be found, and the
    # loopback needs recall >= 0.8 on defects spread evenly over the faces
    assert all(c >= 0.9 for c in cov.values()), cov
