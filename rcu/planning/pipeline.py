"""The planning pipeline: mission -> :class:`~skynet.plan.Plan` (pure; no I/O).

1. candidate IWPs (6.1-6.3), 2. the swarm cost J = J_F + J_R (5.6-5.15,
6.4-6.5) plus the view altitude J_V (cost.py), 3. candidate corridors (corridors.py, not in the thesis) and the
initial population, half of it in the corridors, 4. the optimiser (θ-PSO
by default), then a short pattern search on J from its best path
(refine.py, not in the thesis; the same for every optimiser, so they compare
fairly); a best path that doubles back or overshoots the target is
replaced by the cheapest one that does not (:func:`non_doubling`), 5. the
centroid reference and per-UAV trajectories with reconfiguration phases
(6.6-6.9), 6. slot assignment and transfer paths, 7. camera triggers
(4.1-4.3), 8. the independent feasibility check. An infeasible result is
still a Plan, with ``plan.feasible`` False and the worst violation in
``plan.feasibility``; callers must look (the CLI exits 3).
"""

from __future__ import annotations

import time

import numpy as np

from skynet import formation as fm

from skynet.mission import Mission
from skynet.plan import Plan, Reconfiguration, UavPlan

from . import assessment, corridors as corridors_mod, feasibility, init_assign, iwp as iwp_mod, refine, trajectory
from .cost import CostModel
from .optimisers import Progress, optimise

#: the site margin is capped below half the box, so a small site keeps a non-empty box
MAX_MARGIN_FRAC = 0.49
#: the trajectories' first sampling period (s); it shrinks until no member moves more than
#: MAX_SAMPLE_STEP_M between samples (aiming at SAMPLE_STEP_AIM of it), down to MIN_SAMPLE_DT_S
FIRST_SAMPLE_DT_S = 0.1
MAX_SAMPLE_STEP_M = 0.5
SAMPLE_STEP_AIM = 0.9
MIN_SAMPLE_DT_S = 1e-3
#: the fraction of the swarm started in the candidate corridors (corridors.py); the rest as in the thesis
CORRIDOR_FRAC = 0.5
#: spread (m, per axis) of the corridor particles around their corridor; the first of each is exact
CORRIDOR_NOISE_M = 0.5


def build_cost(m: Mission, iwps: list[iwp_mod.Iwp]) -> CostModel:
    """The vectorised cost model of mission ``m`` with candidate ``iwps``."""
    c, r, h = m.obstacle_arrays()
    lo, hi = m.bounds
    # Waypoints stay r_F + r_Q inside the site so every member does (the box is convex).
    r_f = fm.formation_radius(m.offsets)
    margin = np.array([1.0, 1.0, 0.0]) * (r_f + m.formation.uav_radius)
    margin = np.minimum(margin, MAX_MARGIN_FRAC * (hi - lo))
    lo, hi = lo + margin, hi - margin
    lo = np.minimum(lo, np.minimum(m.start, m.target))
    hi = np.maximum(hi, np.maximum(m.start, m.target))
    p = m.planner
    # the formation's reach from its centroid, in any shape it flies (the view bands' zones)
    reach = max([r_f] + [float(np.max(np.linalg.norm(np.asarray(i.offsets, float), axis=1))) for i in iwps])
    return CostModel(
        start=m.start, target=m.target, lo=lo, hi=hi, waypoints=p.waypoints, centers=c, radii=r, heights=h,
        r_q=m.formation.uav_radius + p.margin_m, r_f=r_f, z_band=tuple(m.leg.altitude),
        beta=tuple(p.beta), beta_r=p.beta_r, segments_per_leg=p.segments_per_leg,
        iwp_xy=np.array([i.xy for i in iwps], float).reshape(-1, 2),
        iwp_zone_m=np.array([i.hold_m for i in iwps], float),
        iwp_r_f=np.array([i.half_width_m for i in iwps], float),
        iwp_axis=np.array([i.axis for i in iwps], float).reshape(-1, 2),
        iwp_half_gap=np.array([i.gap_m / 2 for i in iwps], float),
        view_bands=assessment.view_bands(m, reach + m.formation.uav_radius))


def initial_population(m: Mission, cm: CostModel, n: int, rng: np.random.Generator,
                       iwps: list[iwp_mod.Iwp] = (), corridors: list | None = None) -> np.ndarray:
    """(n, 3v) particles. ``CORRIDOR_FRAC`` of them start in the candidate corridors
    (``corridors``, by default :func:`corridors.for_cost`; ``()`` for none): on each
    corridor's evenly spread waypoints (:func:`corridors.waypoints`) and, for a
    corridor that passes an IWP, on its waypoints gathered there
    (:func:`corridors.gathered`), an equal share each, the first exactly on it,
    the others within ``CORRIDOR_NOISE_M``.
    The rest as the thesis does (section 5.2.4, step 4): waypoints spread evenly
    (by arc length) along a guide line plus Gaussian noise of ``init_spread``
    times the site size per axis, clipped to the box. The guide is the straight
    start-target line; with candidate IWPs, half of these follow start -> IWPs ->
    target instead (the IWPs are known before the optimisation, section 6.2.4)."""
    if corridors is None:
        corridors = corridors_mod.for_cost(cm)
    shape = (cm.waypoints, 3)
    gathered = [corridors_mod.gathered(cm, c) for c in corridors]
    templates = ([corridors_mod.waypoints(cm, c) for c in corridors]
                 + [g for g in gathered if g is not None])
    n_c = int(round(CORRIDOR_FRAC * n)) if len(templates) else 0
    ks = np.arange(n_c) * len(templates) // max(n_c, 1)              # template of each seed
    exact = np.r_[True, ks[1:] != ks[:-1]][:n_c]
    seeds = np.array([templates[k] for k in ks]).reshape((n_c,) + shape)
    seeds += rng.normal(0.0, CORRIDOR_NOISE_M, seeds.shape) * ~exact[:, None, None]
    seeds = np.clip(seeds, cm.lo, cm.hi)
    v = cm.waypoints
    frac = np.arange(1, v + 1) / (v + 1)
    guides = [np.array([m.start, m.target])]
    if len(iwps):
        d = m.target[:2] - m.start[:2]
        order = sorted(iwps, key=lambda c: float((np.array(c.xy) - m.start[:2]) @ d))
        mids = []
        for c in order:
            a = float(np.clip((np.array(c.xy) - m.start[:2]) @ d / max(d @ d, 1e-9), 0, 1))
            mids.append([c.xy[0], c.xy[1], m.start[2] + a * (m.target[2] - m.start[2])])
        guides.append(np.vstack([m.start, mids, m.target]))
    sigma = m.planner.init_spread * (cm.hi - cm.lo)
    n_r = n - n_c
    which = np.arange(n_r) % len(guides)
    w = np.empty((n_r, v, 3))
    for g, guide in enumerate(guides):
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(guide, axis=0), axis=1))]
        line = np.column_stack([np.interp(frac * s[-1], s, guide[:, k]) for k in range(3)])
        sel = which == g
        w[sel] = line[None] + rng.normal(0.0, 1.0, (int(sel.sum()), v, 3)) * sigma
    w = np.clip(w, cm.lo, cm.hi)
    return cm.encode(np.concatenate([seeds, w]))


def plan_mission(mission: Mission, *, algorithm: str | None = None, seed: int | None = None,
                 rng: np.random.Generator | None = None, particles: int | None = None,
                 iterations: int | None = None, waypoints: int | None = None,
                 progress: Progress | None = None) -> Plan:
    """Plan ``mission``; keyword arguments override its ``[planner]`` settings.

    ``rng`` wins over ``seed``; with neither, ``[planner] seed`` is used, so the
    same mission and seed always give the same plan. ``progress(k, n, best)``
    is called after each optimiser iteration.
    """
    t0 = time.perf_counter()
    m = mission.replace_planner(algorithm=algorithm, seed=seed, particles=particles, iterations=iterations,
                                waypoints=waypoints)
    p = m.planner
    seed_used = None if rng is not None else p.seed
    if rng is None:
        rng = np.random.default_rng(p.seed)
    candidates = iwp_mod.find_iwps(m)
    cm = build_cost(m, candidates)
    corridors = corridors_mod.for_cost(cm)
    x0 = initial_population(m, cm, p.particles, rng, candidates, corridors)
    res = optimise(p.algorithm, cm, cm.lo_vec, cm.hi_vec, x0, p.iterations, rng, progress=progress,
                   inertia=p.inertia, c1=p.c1, c2=p.c2)
    t_ref = time.perf_counter()
    refined = refine.refine(cm, res.x)            # the same for every optimiser (refine.py)
    refine_s = time.perf_counter() - t_ref
    best_x, fallback = refined.x, None
    if feasibility.doubles_back(cm.full_path(best_x), m.start, m.target):
        best_x, fallback = non_doubling(cm, refined.x, x0, corridors)
    terms = {k: float(v[0]) for k, v in cm.terms(best_x[None]).items()}
    path = cm.full_path(best_x)

    ids = m.formation.ids
    offsets = m.offsets
    dt = FIRST_SAMPLE_DT_S
    while True:
        ref = trajectory.centroid_reference(path, speed_mps=m.leg.ground_speed_mps, accel_mps2=m.leg.accel_mps2,
                                            spacing_m=p.sample_spacing_m, smoothing_m=p.smoothing_m, dt=dt)
        used = [c for c in candidates if iwp_mod.passes(c, ref.path_xyz[:, :2])]
        phases = [_phases(ref, c, m) for c in used]
        # Slot assignment from the take-off positions (initialisation).
        slots_enu = fm.positions(ref.pos[0], fm.yaw_rotation(ref.yaw[0]), offsets)
        takeoff = m.takeoff
        if takeoff is not None:
            perm, init_summary = init_assign.assign(takeoff, slots_enu, m.formation.uav_radius)
        else:
            perm, init_summary = np.arange(len(ids)), {"naive_crossings": 0, "crossings": 0, "total_distance_m": 0.0}
        samples = {}
        for i, uid in enumerate(ids):
            slot = int(perm[i])
            rc = [(ph, np.asarray(c.offsets[slot])) for ph, c in zip(phases, used)]
            samples[uid] = trajectory.member_samples(ref, offsets[slot], rc)[0]
        step = max(trajectory.max_step(s) for s in samples.values())
        if step <= MAX_SAMPLE_STEP_M or dt < MIN_SAMPLE_DT_S:
            break
        dt *= SAMPLE_STEP_AIM * MAX_SAMPLE_STEP_M / step

    reconf = []
    for ph, c in zip(phases, used):
        j = int(np.argmin(np.linalg.norm(ref.pos[:, :2] - np.array(c.xy), axis=1)))
        dd, dv, new = {}, {}, {}
        for i, uid in enumerate(ids):
            slot = int(perm[i])
            new[uid] = tuple(float(x) for x in c.offsets[slot])
            pair_d, pair_v = [], []
            for a, b in ((ph[0], ph[1]), (ph[2], ph[3])):
                d_n = trajectory.path_length_between(samples[uid], a, b)
                d_f = trajectory.path_length_between(ref.as_array(), a, b)
                pair_d.append(d_n - d_f)
                pair_v.append((d_n - d_f) / max(b - a, 1e-9))
            dd[uid], dv[uid] = tuple(pair_d), tuple(pair_v)
        reconf.append(Reconfiguration((c.xy[0], c.xy[1], float(ref.pos[j, 2])), c.shape, c.obstacles, c.gap_m,
                                      tuple(float(x) for x in ph), new, dd, dv))

    triggers, summary = assessment.assess(m, samples)
    if m.camera is not None:
        summary["primitives_total"] = sum(s["primitives"] for s in summary["surfaces"])
    feas = feasibility.check(m, ref.t, {u: s[:, 1:4] for u, s in samples.items()})
    uavs = []
    for i, uid in enumerate(ids):
        slot = int(perm[i])
        tk = None if takeoff is None else tuple(float(x) for x in takeoff[i])
        tr = (init_assign.transfer_path(takeoff[i], slots_enu[slot], m.formation.transfer_speed_mps)
              if takeoff is not None else np.zeros((0, 4)))
        uavs.append(UavPlan(uid, slot, tuple(float(x) for x in offsets[slot]), samples[uid], tk, tr,
                            tuple(triggers[uid])))
    init_summary["assignment"] = {str(uid): int(perm[i]) for i, uid in enumerate(ids)}
    if takeoff is not None:   # reported, not part of the feasibility verdict (the agents check transfers)
        init_summary["transfer_obstacle_margin_m"] = min(
            feasibility.obstacle_margin(m, u.transfer[:, 1:4]) for u in uavs)
    costs = {"J": terms["J"], "J1": terms["J1"], "J2": terms["J2"], "J3": terms["J3"], "JR": terms["JR"],
             "JV": terms["JV"], "initial": res.initial_cost, "beta": list(p.beta), "beta_r": p.beta_r,
             "optimiser_s": res.elapsed_s, "optimiser_J": res.cost, "refine_s": refine_s,
             "refine_evaluations": refined.evaluations, "candidate_iwps": len(candidates), "corridors": len(corridors)}
    if fallback is not None:
        costs["doubling_back_fallback"] = fallback
    return Plan(m.id, m.site.name, tuple(float(x) for x in m.site.origin), m.leg.ground_speed_mps, p.algorithm,
                seed_used, path, ref.as_array(), tuple(uavs),
                tuple(reconf), costs, res.history, res.evaluations, time.perf_counter() - t0,
                res.iterations_to_converge, feas.to_dict(), summary, init_summary,
                bounds_min=tuple(float(x) for x in m.site.bounds_min),
                bounds_max=tuple(float(x) for x in m.site.bounds_max),
                uav_radius_m=float(m.formation.uav_radius), altitude=tuple(float(x) for x in m.leg.altitude))


def non_doubling(cm: CostModel, x: np.ndarray, x0: np.ndarray, corridors) -> tuple[np.ndarray, str]:
    """The cheapest path that does not double back (feasibility.doubles_back) among the
    optimiser's best ``x`` made monotone (corridors.monotone), the corridors and the
    initial population ``x0``; and which it was ("monotone", "corridor", "initial").
    The monotone one never doubles back, so there is always one."""
    cands = [("monotone", corridors_mod.monotone(cm, x)[None]),
             ("corridor", cm.encode(np.array([corridors_mod.waypoints(cm, c) for c in corridors])
                                    .reshape(-1, cm.waypoints, 3))),
             ("initial", np.asarray(x0, float))]
    kinds = np.concatenate([[k] * len(c) for k, c in cands])
    xs = np.vstack([c for _, c in cands])
    j = np.where([not feasibility.doubles_back(q, cm.start, cm.target) for q in cm.full_path(xs)], cm(xs), np.inf)
    i = int(np.argmin(j))
    return xs[i], str(kinds[i])


def _phases(ref: trajectory.CentroidRef, c: iwp_mod.Iwp, m: Mission) -> tuple[float, float, float, float]:
    """t1..t4 (s) around IWP ``c``: transition, hold (c.hold_m each side), transition."""
    j = int(np.argmin(np.linalg.norm(ref.path_xyz[:, :2] - np.array(c.xy), axis=1)))
    s_j = float(ref.path_s[j])
    tr = m.reconfiguration.transition_m
    s_end = float(ref.path_s[-1])
    s = np.clip([s_j - c.hold_m - tr, s_j - c.hold_m, s_j + c.hold_m, s_j + c.hold_m + tr], 0.0, s_end)
    t = ref.time_at_s(s)
    return tuple(float(x) for x in t)
