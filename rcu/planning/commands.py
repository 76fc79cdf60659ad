"""The handler of ``skynet plan`` (its parser is rcu.planning.cli): plan a
mission offline and write plan.json, the waypoint files and the plots."""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
from typing import Any

from skynet.mission import MissionError, load_mission
from skynet.plan import Plan

from .optimisers import Progress
from .pipeline import plan_mission
from .plots import write_all
from .waypoints import qgc_wpl

try:  # the progress bar is optional: without tqdm the plan is made without one
    from tqdm import tqdm
except ImportError:  # pragma: no cover - tqdm comes with the rcu extra
    tqdm = None

#: exit codes of ``skynet plan``
EXIT_FEASIBLE = 0
EXIT_BAD_INPUT = 2
EXIT_INFEASIBLE = 3
#: the progress bar is redrawn every this many iterations
PROGRESS_REFRESH_EVERY = 10


def _finite(v: Any) -> Any:
    """JSON-safe: non-finite floats become null (stdout must be strict JSON)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def summary(plan: Plan) -> dict[str, Any]:
    """The ``--json`` object (its fields are a public interface: keep them)."""
    return _finite({
        "algorithm": plan.algorithm, "seed": plan.seed, "cost": plan.costs["J"],
        "initial_cost": plan.costs["initial"], "iterations_to_converge": plan.iterations_to_converge,
        "evaluations": plan.evaluations, "elapsed_s": plan.elapsed_s, "length_m": plan.costs["J1"],
        "violation": plan.costs["J2"], "altitude_cost": plan.costs["J3"], "feasible": plan.feasible,
        "worst_violation": plan.feasibility.get("worst_violation"),
        "centroid_path": plan.waypoints.tolist(),
        "uav_paths": {str(u.uav_id): u.samples[:, :4].tolist() for u in plan.uavs},
        "iwps": [{"position": list(r.position), "shape": r.shape} for r in plan.iwps],
    })


def run(args: argparse.Namespace) -> int:
    try:
        m = load_mission(args.mission)
        m = m.replace_planner(algorithm=args.algorithm, seed=args.seed, particles=args.particles,
                              iterations=args.iterations, waypoints=args.waypoints)
    except MissionError as exc:
        print(f"skynet plan: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    bar = None
    progress: Progress | None = None
    if not args.json and tqdm is not None:
        bar = tqdm(total=m.planner.iterations, desc=f"{m.planner.algorithm}", unit="it", file=sys.stderr,
                   leave=False)
        progress = _bar_progress(bar)
    try:
        plan = plan_mission(m, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    out = args.out or pathlib.Path(f"plan-{m.id}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "plan.json").write_text(plan.to_json())
        for u in plan.uavs:
            (out / f"uav{u.uav_id}.waypoints").write_text(qgc_wpl(plan, u.uav_id))
        if not args.no_plots:
            write_all(m, plan, out)
    except OSError as exc:
        print(f"skynet plan: {out}: cannot write output ({exc})", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.json:
        print(json.dumps(summary(plan)))
    else:
        _print_human(plan, out)
    return EXIT_FEASIBLE if plan.feasible else EXIT_INFEASIBLE


def _bar_progress(bar: Any) -> Progress:
    """The optimiser's progress callback drawing ``bar`` (a tqdm bar)."""
    def progress(k: int, n: int, best: float) -> None:
        bar.n = k
        bar.set_postfix_str(f"J={best:.3f}", refresh=False)
        if k == n or k % PROGRESS_REFRESH_EVERY == 0:
            bar.refresh()

    return progress


def _print_human(plan: Plan, out: pathlib.Path) -> None:
    c = plan.costs
    print(f"{plan.mission_id}: {plan.algorithm} seed {plan.seed}: J = {c['J']:.3f} (initial {c['initial']:.3f}), "
          f"length {c['J1']:.1f} m, violation {c['J2']:.3g}, altitude {c['J3']:.3f}, "
          f"{plan.evaluations} evaluations, converged at iteration {plan.iterations_to_converge}, "
          f"{plan.elapsed_s:.2f} s")
    for r in plan.iwps:
        print(f"  IWP {r.shape} between {r.obstacles[0]!r} and {r.obstacles[1]!r} (gap {r.gap_m:.2f} m) at "
              f"({r.position[0]:.1f}, {r.position[1]:.1f}, {r.position[2]:.1f}); "
              f"t1..t4 = {', '.join(f'{t:.1f}' for t in r.t)} s")
    init = plan.initialisation
    print(f"  slots: {init['assignment']} (naive crossings {init['naive_crossings']}, "
          f"after assignment {init['crossings']}); flight {plan.duration_s:.1f} s; "
          f"{sum(len(u.triggers) for u in plan.uavs)} camera triggers")
    f = plan.feasibility
    if f["feasible"]:
        print("  feasible; margins (m): " + ", ".join(f"{k} {v:.2f}" for k, v in f["margins"].items()))
    else:
        w = f["worst_violation"]
        print(f"  INFEASIBLE: {w['check']} by {-w['amount_m']:.3f} m, UAV(s) {w['uavs']} at t = {w['t_s']:.1f} s "
              f"({w['detail']})")
    print(f"  written to {out}/")
