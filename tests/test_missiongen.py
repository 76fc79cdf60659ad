"""skynet/missiongen.py, skynet/mission_toml.py and `skynet mission random`.

Every generated file must load (skynet.mission.load_mission), be feasible by
construction (judged here from the loaded Mission, independently of how the
generator built it, and by the planner's own feasibility check) and the
collection must be varied. The TOML emitter is checked by reading its text
back with tomllib.
"""

from __future__ import annotations

import math
import pathlib
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.config import FlightConfig
from agent.initcheck import InitParams, layered_routes
from agent.transfer import TRANSFER_MARGIN_M
from rcu.planning.pipeline import plan_mission
from skynet import formation as fm
from skynet.mission import load_mission, parse_mission
from skynet.mission_toml import toml_document
from skynet.missiongen import MAX_UAVS, MIN_UAVS, random_mission
from skynet.takeoff_layout import TAKEOFF_MARGIN_M

ROOT = pathlib.Path(__file__).resolve().parents[1]
SEEDS = range(0, 60)
SIZES = range(MIN_UAVS, MAX_UAVS + 1)


def generated(seed: int, k: int):
    return random_mission(np.random.default_rng(seed), k, name=f"t{seed}")


def loaded(seed: int, k: int, tmp: pathlib.Path):
    """The mission as a user gets it: written as TOML, read back by the loader."""
    path = tmp / f"m{seed}-{k}.toml"
    path.write_text(toml_document(generated(seed, k).table))
    return load_mission(path)


def _seg_dist(a, b, p) -> float:
    a, b, p = (np.asarray(v, float) for v in (a, b, p))
    ab = b - a
    t = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0, 1))
    return float(np.linalg.norm(a + t * ab - p))


@pytest.mark.parametrize("k", SIZES)
def test_every_generated_mission_loads_and_is_clear_by_construction(k, tmp_path):
    for seed in SEEDS:
        m = loaded(seed, k, tmp_path)
        r_q = m.formation.uav_radius
        off = m.offsets
        assert len(off) == k
        # 6.1 with room: neighbours 2 r_Q apart would touch at the first keeper error
        assert fm.min_pair_distance(off) >= 2 * r_q + 1.5 - 1e-6
        assert 5 <= len(m.obstacles) <= 20
        c, rad, h = m.obstacle_arrays()
        r_f = fm.formation_radius(off)
        yaw = math.atan2(*(m.target - m.start)[1::-1])
        r_of = fm.yaw_rotation(yaw - math.pi / 2)      # the formation flies towards the target
        slots_start = m.start + off @ r_of.T
        slots_end = m.target + off @ r_of.T
        takeoff = m.takeoff                              # given, or the loader's default row
        for i, o in enumerate(m.obstacles):
            # every slot at t = 0 and at the end clear of every cylinder by r_Q (their hulls),
            # plus the formation radius around the centroid (the slots turn with the path)
            for p in (m.start, m.target):
                assert np.linalg.norm(p[:2] - c[i]) >= rad[i] + r_f + r_q, (seed, o.name)
            for p in np.vstack([slots_start, slots_end]):
                assert np.linalg.norm(p[:2] - c[i]) >= rad[i] + r_q, (seed, o.name)
            # take-offs clear by r_Q plus the take-off drift margin, and every straight
            # transfer leg clear by r_Q: a slot lies within r_F of the start whatever the
            # path's first heading, so a leg to it lies within r_F of the leg to the start
            for t in takeoff:
                assert np.linalg.norm(t[:2] - c[i]) >= rad[i] + r_q + TAKEOFF_MARGIN_M, (seed, o.name)
                assert _seg_dist(t[:2], m.start[:2], c[i]) >= rad[i] + r_q + r_f, (seed, o.name)
        # two UAVs must not stand within 2 r_Q + margin at take-off
        assert fm.min_pair_distance(takeoff) >= 2 * r_q + TAKEOFF_MARGIN_M - 1e-6
        lo, hi = m.bounds
        assert np.all(takeoff[:, :2] >= lo[:2]) and np.all(takeoff[:, :2] <= hi[:2])
        assert m.reconfiguration.shapes and "alignment" in m.reconfiguration.shapes


def test_surfaces_face_outwards_in_the_flown_band(tmp_path):
    seen = 0
    for seed in SEEDS:
        m = loaded(seed, 3, tmp_path)
        if m.inspection is None:
            continue
        obs = {o.name: o for o in m.obstacles}
        d0, d1 = m.inspection.standoff
        assert 0 < d0 < d1
        for s in m.inspection.surface:
            seen += 1
            poly, n = np.array(s.polygon), np.array(s.normal)
            o = obs[s.obstacle]
            centre = poly.mean(axis=0)
            # outward: from the structure's axis towards the face, and level (a vertical face)
            assert (centre[:2] - np.array(o.center)) @ n[:2] > 0, (seed, s.name)
            assert abs(n[2]) < 1e-9
            # below the structure's top and inside the altitude band widened by the camera's
            # vertical reach (about +-1.25 m at 1.6 m stand-off): otherwise no photo sees it
            z0, z1 = m.leg.altitude
            assert poly[:, 2].max() <= o.height and z0 - 1.5 <= centre[2] <= z1 + 1.5, (seed, s.name)
    assert seen > 0


@pytest.mark.parametrize("k", (2, 3, 4, 6))
def test_generated_missions_plan_feasible(k):
    """The planner's own independent feasibility check (rcu/planning/feasibility.py) on the
    mission's own modest budget: what the RCU does at the start of a flight."""
    for seed in range(1, 16):
        m = parse_mission(generated(seed, k).table, default_id="t")
        plan = plan_mission(m)
        assert plan.feasible, (seed, k, plan.feasibility.get("worst_violation"))


def test_the_collection_is_varied():
    gens = [generated(seed, 2 + seed % 5) for seed in SEEDS]
    assert {g.shape for g in gens} == {"triangle", "line"}
    assert {g.gap for g in gens} == {"narrow", "wide", "none"}
    assert {g.takeoffs_given for g in gens} == {True, False}
    assert any("inspection" in g.table for g in gens) and any("inspection" not in g.table for g in gens)
    n_obs = [len(g.table["obstacle"]) for g in gens]
    assert min(n_obs) <= 8 and max(n_obs) >= 16
    radii = [o["radius"] for g in gens for o in g.table["obstacle"]]
    assert min(radii) < 0.5 and max(radii) > 5.0                  # poles and buildings
    shapes = set()
    for g in gens[:20]:
        plan = plan_mission(parse_mission(g.table, default_id="t"))
        shapes |= {i.shape for i in plan.iwps}
    assert shapes & {"alignment", "shrink"}                        # some flights reconfigure


def test_same_seed_same_mission_and_seeds_differ():
    a, b = (toml_document(generated(7, 4).table) for _ in range(2))
    assert a == b
    assert toml_document(generated(8, 4).table) != a


def test_generator_refuses_formation_sizes_outside_2_to_6():
    for k in (1, 7):
        with pytest.raises(ValueError, match="n_uavs"):
            generated(1, k)


def _cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "skynet", "mission", *argv], capture_output=True, text=True,
                          cwd=ROOT, timeout=60)


def test_cli_writes_a_loadable_file_deterministically(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    for out in (a, b):
        p = _cli("random", "--seed", "11", "--uavs", "5", "--out", str(out))
        assert p.returncode == 0, p.stderr
    assert a.read_bytes() == b.read_bytes()
    m = load_mission(a)
    assert len(m.offsets) == 5 and m.id == "random-11-k5"
    assert a.read_text().startswith("# Generated by `skynet mission random --seed 11 --uavs 5`")


def test_cli_default_is_three_uavs(tmp_path):
    out = tmp_path / "m.toml"
    assert _cli("random", "--seed", "3", "--out", str(out)).returncode == 0
    assert len(load_mission(out).offsets) == 3


@pytest.mark.parametrize("argv,word", [(("--seed", "1", "--uavs", "7"), "--uavs"),
                                       (("--seed", "1", "--uavs", "1"), "--uavs"),
                                       (("--seed", "-3"), "--seed"),
                                       (("--uavs", "3"), "--seed")])
def test_cli_bad_arguments_exit_2_naming_the_flag(argv, word, tmp_path):
    p = _cli("random", *argv, "--out", str(tmp_path / "m.toml"))
    assert p.returncode == 2
    assert word in p.stderr
    assert not (tmp_path / "m.toml").exists()


# --- the TOML emitter -----------------------------------------------------------------

scalars = (st.booleans() | st.integers(-2**63, 2**63 - 1) | st.text()
           | st.floats(allow_nan=False))
arrays = st.recursive(st.lists(scalars, max_size=4), lambda inner: st.lists(inner, max_size=3), max_leaves=12)
keys = st.text(min_size=1, max_size=8)


def _tables(depth: int):
    leaf = st.dictionaries(keys, scalars | arrays, max_size=4)
    if depth == 0:
        return leaf
    sub = _tables(depth - 1)
    return st.dictionaries(keys, scalars | arrays | sub | st.lists(sub, min_size=1, max_size=3), max_size=5)


@settings(max_examples=300, deadline=None)
@given(doc=_tables(2))
def test_emitter_round_trips_through_tomllib(doc):
    assert tomllib.loads(toml_document(doc, "a comment\nover two lines")) == doc


def test_emitter_writes_arrays_of_tables_and_nested_tables():
    doc = {"obstacle": [{"name": "a", "center": [1.0, 2.0]}, {"name": "b", "center": [3.0, 4.0]}],
           "inspection": {"standoff": [1.0, 5.0], "surface": [{"name": "s", "polygon": [[0.0, 0.0, 1.0]]}]}}
    text = toml_document(doc)
    assert text.count("[[obstacle]]") == 2 and "[inspection]" in text and "[[inspection.surface]]" in text
    assert tomllib.loads(text) == doc


@pytest.mark.parametrize("k", SIZES)
def test_site_ceiling_clears_the_agents_transfer_layers(k, tmp_path):
    """The agents climb to layered transfer altitudes K steps above the highest slot
    (agent/initcheck/routes.py) and a UAV above bounds_max holds on the bounds failsafe for
    good: the generated ceiling must clear the highest layer."""
    params = InitParams(r_q_m=0.5, margin_m=TRANSFER_MARGIN_M, arrive_tol_m=FlightConfig().slot_tolerance_m)
    for seed in SEEDS:
        m = loaded(seed, k, tmp_path)
        slots = m.start + m.offsets                     # only the slots' heights set the layers
        routes, h = layered_routes(m.takeoff, slots, params)
        # 1 m: the climb's overshoot above its target altitude
        assert h.max() + 1.0 <= m.bounds[1][2], (seed, k, h.max(), m.bounds[1][2])
