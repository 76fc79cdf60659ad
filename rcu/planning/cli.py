"""``skynet plan MISSION.toml``: plan a mission offline and write plan.json, waypoint files, plots.

Exit codes: 0 feasible, 3 infeasible (the plan is still written and
printed), 2 bad input (the message names the file, the key and the problem).
Heavy imports happen inside the handler so ``skynet --help`` stays fast.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
from typing import Any

ALGORITHMS = ("theta-pso", "pso", "ga", "tlbo", "de")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "plan", help="plan a formation mission (θ-PSO, IWPs, per-UAV trajectories)",
        description="Task assessment, formation path optimisation, reconfiguration at intermediate "
                    "waypoints and per-UAV trajectories for a mission file (docs/mission-file.md). "
                    "Writes plan.json, uavN.waypoints (QGC WPL 110) and PNG plots to --out. "
                    "Exit 0 feasible, 3 infeasible, 2 bad input.")
    p.add_argument("mission", type=pathlib.Path, help="mission TOML file")
    p.add_argument("--algorithm", choices=ALGORITHMS, help="optimiser (default: the file's [planner])")
    p.add_argument("--seed", type=int, help="random seed")
    p.add_argument("--particles", type=int, help="swarm / population size")
    p.add_argument("--iterations", type=int, help="optimiser iterations")
    p.add_argument("--waypoints", type=int, help="free waypoints between start and target")
    p.add_argument("--out", type=pathlib.Path, help="output directory (default: ./plan-<mission id>)")
    p.add_argument("--json", action="store_true", help="print one JSON summary object on stdout, no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=run)


def _finite(v: Any) -> Any:
    """JSON-safe: non-finite floats become null (stdout must be strict JSON)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def summary(plan) -> dict[str, Any]:
    """The ``--json`` object (fields fixed by issue 4)."""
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
    import json

    from skynet.mission import MissionError, load_mission
    from .pipeline import plan_mission

    try:
        m = load_mission(args.mission)
        m = m.replace_planner(algorithm=args.algorithm, seed=args.seed, particles=args.particles,
                              iterations=args.iterations, waypoints=args.waypoints)
    except MissionError as exc:
        print(f"skynet plan: {exc}", file=sys.stderr)
        return 2
    bar = None
    progress = None
    if not args.json:
        from tqdm import tqdm
        bar = tqdm(total=m.planner.iterations, desc=f"{m.planner.algorithm}", unit="it", file=sys.stderr,
                   leave=False)

        def progress(k: int, n: int, best: float) -> None:
            bar.n = k
            bar.set_postfix_str(f"J={best:.3f}", refresh=False)
            bar.refresh() if k == n or k % 10 == 0 else None
    try:
        plan = plan_mission(m, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    out = args.out or pathlib.Path(f"plan-{m.id}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "plan.json").write_text(plan.to_json())
        from .waypoints import qgc_wpl
        for u in plan.uavs:
            (out / f"uav{u.uav_id}.waypoints").write_text(qgc_wpl(plan, u.uav_id))
        if not args.no_plots:
            from .plots import write_all
            write_all(m, plan, out)
    except OSError as exc:
        print(f"skynet plan: {out}: cannot write output ({exc})", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary(plan)))
    else:
        _print_human(plan, out)
    return 0 if plan.feasible else 3


def _print_human(plan, out: pathlib.Path) -> None:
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
