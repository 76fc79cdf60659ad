"""Candidate corridors (rcu/planning/corridors.py) and the corridor-seeded swarm (pipeline.py)."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest

from rcu.planning import corridors
from rcu.planning.feasibility import doubles_back
from rcu.planning.optimisers import optimise
from rcu.planning.pipeline import build_cost, initial_population, non_doubling
from skynet.mission import load_mission

VIADUCT = pathlib.Path(__file__).parent / "data" / "viaduct.toml"
#: the least cost found on the viaduct by any optimiser at 10x the default budget (bench/planner.py)
VIADUCT_BEST_J = 144.72
#: the issue's target: every seeded θ-PSO run within 3 % of the best-known cost
WITHIN = 0.03


@pytest.fixture(scope="module")
def viaduct():
    m = load_mission(VIADUCT)
    return m, build_cost(m, [])


def _gap(c: corridors.Corridor, y: float, piers_x) -> tuple[int, int]:
    """The pair of adjacent piers (indices into sorted ``piers_x``) the corridor crosses the row y between."""
    xy = c.xy
    i = int(np.flatnonzero((xy[:-1, 1] <= y) & (xy[1:, 1] > y))[0])
    x = xy[i, 0] + (xy[i + 1, 0] - xy[i, 0]) * (y - xy[i, 1]) / (xy[i + 1, 1] - xy[i, 1])
    j = int(np.searchsorted(piers_x, x))
    return j - 1, j


def test_viaduct_corridors_pass_distinct_gaps(viaduct):
    m, cm = viaduct
    found = corridors.for_cost(cm)
    row_a = sorted(o.center[0] for o in m.obstacles if o.center[1] == 55.0)
    row_b = sorted(o.center[0] for o in m.obstacles if o.center[1] == 105.0)
    gaps = [(_gap(c, 55.0, row_a), _gap(c, 105.0, row_b)) for c in found]
    assert len(found) == corridors.DEFAULT_CORRIDORS
    assert len(set(gaps)) == len(gaps)                                 # one corridor per pair of gaps
    assert len({c.sides for c in found}) == len(found)                # distinct homotopy classes
    # The shortest: right of the first row's pier on the straight line (A4-A5, the 17 m gap), then B4-B5.
    assert gaps[0] == ((3, 4), (3, 4))
    assert len(found[0].xy) > 2                                       # the straight line is blocked
    assert {g[0] for g in gaps} >= {(2, 3), (3, 4)} and {g[1] for g in gaps} >= {(2, 3), (3, 4), (4, 5)}
    lengths = [c.length_m for c in found]
    assert lengths == sorted(lengths)
    # Every corridor clears every pier by the cost's safe radius r^S (5.9): its seeds start collision-free.
    for c in found:
        x = cm.encode(corridors.waypoints(cm, c))
        assert cm.terms(x[None])["J2"][0] == 0.0


def test_one_obstacle_on_the_line_gives_left_and_right_of_equal_length():
    found = corridors.enumerate_corridors([0.0, 0.0], [100.0, 0.0], [[50.0, 0.0]], [5.0], [-50.0, -50.0],
                                          [150.0, 50.0])
    assert len(found) == 2
    assert {c.sides for c in found} == {(1,), (-1,)}
    assert found[0].length_m == pytest.approx(found[1].length_m)     # mirror images about the line
    # Around a 5 m circle: longer than the line, by at most the circumscribing polygon's detour
    assert 100.0 < found[0].length_m < 100.0 + 2 * 5.0


def test_seeded_theta_pso_on_the_viaduct_within_3_percent_of_best(viaduct):
    m, cm = viaduct
    for seed in range(1, 6):
        rng = np.random.default_rng(seed)
        x0 = initial_population(m, cm, m.planner.particles, rng)
        res = optimise("theta-pso", cm, cm.lo_vec, cm.hi_vec, x0, m.planner.iterations, rng)
        assert res.cost <= (1 + WITHIN) * VIADUCT_BEST_J, seed
        assert not doubles_back(cm.full_path(res.x), m.start, m.target)


def test_a_doubling_back_best_falls_back_to_a_monotone_path(viaduct):
    m, cm = viaduct
    cs = corridors.for_cost(cm)
    best = corridors.waypoints(cm, cs[0])
    bad = best.copy()
    bad[-1, :2] = m.target[:2] + [0.0, 8.0]                            # 8 m past the target, then back
    x = cm.encode(bad)
    assert doubles_back(cm.full_path(x), m.start, m.target)
    x0 = initial_population(m, cm, 20, np.random.default_rng(1), corridors=cs)
    out, kind = non_doubling(cm, x, x0, cs)
    assert not doubles_back(cm.full_path(out), m.start, m.target)
    # The corridor itself is a candidate, so the fallback is no dearer than it.
    assert kind in ("monotone", "corridor", "initial")
    assert cm(out[None])[0] <= cm(cm.encode(best)[None])[0]


#: least cost found on bridge-ch5 by any optimiser at 10x the default budget (bench/planner.py)
CH5_BEST_J = 109.45
#: the issue's target for the median: within 1 % of the best-known cost
MEDIAN_WITHIN = 0.01


@pytest.mark.parametrize("seed", [15, 18, 30])
def test_ch5_seeds_that_doubled_back_now_find_the_best_corridor(seed):
    # Unseeded (the thesis's start), θ-PSO at these seeds ended at J = 123.8, 118.7 and 124.2,
    # each plan overshooting the target and doubling back to it.
    m = load_mission(pathlib.Path(__file__).parents[1] / "deploy" / "missions" / "bridge-ch5.toml")
    cm = build_cost(m, [])
    rng = np.random.default_rng(seed)
    x0 = initial_population(m, cm, m.planner.particles, rng)
    res = optimise("theta-pso", cm, cm.lo_vec, cm.hi_vec, x0, m.planner.iterations, rng)
    assert res.cost <= (1 + MEDIAN_WITHIN) * CH5_BEST_J
    assert not doubles_back(cm.full_path(res.x), m.start, m.target)


def test_gathered_puts_the_spare_waypoints_at_the_iwp_the_corridor_passes(viaduct):
    _, cm0 = viaduct
    cs = corridors.for_cost(cm0)
    assert all(corridors.gathered(cm0, c) is None for c in cs)           # no IWP: nothing to gather at
    c = cs[0]
    leg = c.xy[1] - c.xy[0]
    side = np.array([-leg[1], leg[0]]) / np.linalg.norm(leg)
    on = c.xy[0] + 0.5 * leg                                            # mid-way along the first leg
    for off_m, passes in ((2.0, True), (20.0, False)):                  # the IWP's zone is 5 m
        cm = dataclasses.replace(cm0, iwp_xy=(on + off_m * side)[None], iwp_zone_m=np.array([5.0]),
                                 iwp_r_f=np.array([cm0.r_f]), iwp_axis=np.array([[1.0, 0.0]]),
                                 iwp_half_gap=np.array([2.0]))
        g = corridors.gathered(cm, c)
        if not passes:
            assert g is None
            continue
        assert g.shape == (cm.waypoints, 3)
        at = np.linalg.norm(g[:, :2] - on, axis=1) < 1e-6               # at the IWP's foot on the corridor
        assert at.sum() == cm.waypoints - (len(c.xy) - 2)              # every waypoint but the corners
        for corner in c.xy[1:-1]:
            assert np.min(np.linalg.norm(g[:, :2] - corner, axis=1)) < 1e-6
        assert not doubles_back(cm.full_path(cm.encode(g)), cm.start, cm.target)
        assert np.all(g >= cm.lo) and np.all(g <= cm.hi)
