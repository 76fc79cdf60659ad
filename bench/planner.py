"""Planner benchmark: every algorithm x N seeds x the example missions (cf. Table 5.1).

    python bench/planner.py [--seeds 30] [--algorithms theta-pso,pso,ga,tlbo,de]
                            [--missions deploy/missions/bridge-ch5.toml,...] [--generated 10]
                            [--best-seeds 2] [--plot DIR]

Prints, per mission and algorithm: min / median / worst final cost, median
initial cost, median iterations to converge (first iteration within 0.1 %
of the optimiser's final cost), median wall time of the optimiser plus the
pattern search on its best path (refine.py, the same for every algorithm;
J is the cost after it), evaluations per optimiser run and how
many plans passed the independent feasibility check ("fb": how many fell
back to a path that does not double back, pipeline.non_doubling); plus ratios against
θ-PSO side by side, and against the best-known cost: the least cost any
algorithm finds, at the mission's budget or at 10x it (sqrt(10) x the
particles and the iterations, ``--best-seeds`` seeds each; 0 skips these
runs). ``--generated N`` adds N missions of skynet/missiongen.py (seeds 1..N,
3 UAVs). "med/best" is median/best - 1, "spread" (worst - best)/best. Then
times θ-PSO at 100 particles x 300 iterations x 10 waypoints, corridor
enumeration, initial population and the pattern search included (target:
< 1 s on one core).
Single-threaded BLAS. The machine is shared: wall times are noisy; the
process's CPU time beside them is what one core spends.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from skynet.mission import load_mission, parse_mission  # noqa: E402
from skynet.missiongen import random_mission  # noqa: E402
from rcu.planning.optimisers import optimise  # noqa: E402
from rcu.planning.pipeline import build_cost, initial_population, plan_mission  # noqa: E402
from rcu.planning import corridors, iwp as iwp_mod, refine  # noqa: E402

ALGS = ("theta-pso", "pso", "ga", "tlbo", "de")
MISSIONS = ("deploy/missions/bridge-ch5.toml", "deploy/missions/bridge-ch6.toml", "tests/data/viaduct.toml")
#: the best-known cost's budget: this factor on both the particles and the iterations (10x the evaluations)
BEST_BUDGET_SCALE = np.sqrt(10.0)


def generated(seed: int):
    """Generated mission ``seed`` (skynet mission random --seed N, 3 UAVs)."""
    g = random_mission(np.random.default_rng(seed), 3, name=f"random-{seed}")
    return parse_mission(g.table, default_id=f"random-{seed}")


def run(m, algs, seeds: int):
    rows = {}
    hist = {}
    for alg in algs:
        res = []
        for seed in range(1, seeds + 1):
            plan = plan_mission(m, algorithm=alg, seed=seed)
            res.append((plan.costs["J"], plan.costs["initial"], plan.iterations_to_converge,
                        plan.costs["optimiser_s"] + plan.costs["refine_s"], plan.evaluations, plan.feasible,
                        "doubling_back_fallback" in plan.costs))
            hist.setdefault(alg, []).append(plan.history)
            print(f"  {m.id} {alg:9s} seed {seed:2d}: J = {plan.costs['J']:.3f} feasible={plan.feasible}",
                  file=sys.stderr, flush=True)
        a = np.array(res, float)
        rows[alg] = {"min": a[:, 0].min(), "median": np.median(a[:, 0]), "worst": a[:, 0].max(),
                     "initial": np.median(a[:, 1]), "iters": np.median(a[:, 2]), "time": np.median(a[:, 3]),
                     "evals": int(a[0, 4]), "feasible": int(a[:, 5].sum()), "fallback": int(a[:, 6].sum()),
                     "n": len(a)}
    return m, rows, hist


def best_known(m, algs, seeds: int) -> float:
    """The least cost any of ``algs`` finds at 10x the mission's budget over ``seeds`` seeds (inf for none)."""
    n = int(round(m.planner.particles * BEST_BUDGET_SCALE))
    it = int(round(m.planner.iterations * BEST_BUDGET_SCALE))
    best = np.inf
    for alg in algs:
        for seed in range(1, seeds + 1):
            plan = plan_mission(m, algorithm=alg, seed=seed, particles=n, iterations=it)
            print(f"  {m.id} {alg:9s} 10x seed {seed}: J = {plan.costs['J']:.3f}", file=sys.stderr, flush=True)
            best = min(best, plan.costs["J"])
    return best


def print_table(m, rows, best=np.inf, base="theta-pso"):
    best = min(best, min(r["min"] for r in rows.values()))
    print(f"\n{m.id}: {m.planner.particles} particles, {m.planner.waypoints} waypoints, "
          f"{m.planner.iterations} iterations, {next(iter(rows.values()))['n']} seeds; best-known J = {best:.2f}")
    hdr = (f"{'algorithm':10s} {'min J':>9s} {'median J':>9s} {'worst J':>9s} {'initial':>9s} "
           f"{'iters':>6s} {'time s':>7s} {'evals':>7s} {'feasible':>8s} {'fb':>3s} | {'med J/θ':>8s} "
           f"{'iters/θ':>8s} "
           f"{'time/θ':>7s} | {'best':>8s} {'med/best':>8s} {'spread':>7s}")
    print(hdr)
    print("-" * len(hdr))
    b = rows.get(base)
    for alg, r in rows.items():
        rat = (f"{r['median'] / b['median']:8.3f} {r['iters'] / max(b['iters'], 1):8.2f} "
               f"{r['time'] / b['time']:7.2f}") if b else ""
        print(f"{alg:10s} {r['min']:9.2f} {r['median']:9.2f} {r['worst']:9.2f} {r['initial']:9.2f} "
              f"{r['iters']:6.0f} {r['time']:7.2f} {r['evals']:7d} {r['feasible']:4d}/{r['n']:<3d} "
              f"{r['fallback']:3d} | {rat} | "
              f"{best:8.2f} {100 * (r['median'] / best - 1):7.2f}% {100 * (r['worst'] / best - 1):6.2f}%")


def time_theta_pso(repeats: int = 7):
    m = load_mission(ROOT / "deploy" / "missions" / "bridge-ch5.toml")
    m = m.replace_planner(particles=100, iterations=300, waypoints=10)
    cm = build_cost(m, iwp_mod.find_iwps(m))
    ts, tc, tr, cpu = [], [], [], []
    for seed in range(repeats):
        rng = np.random.default_rng(seed)
        t0, c0 = time.perf_counter(), time.process_time()
        cs = corridors.for_cost(cm)
        tc.append(time.perf_counter() - t0)
        x0 = initial_population(m, cm, 100, rng, corridors=cs)
        res = optimise("theta-pso", cm, cm.lo_vec, cm.hi_vec, x0, 300, rng)
        t1 = time.perf_counter()
        refine.refine(cm, res.x)
        tr.append(time.perf_counter() - t1)
        ts.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    t_eval = []
    X = initial_population(m, cm, 100, np.random.default_rng(0))
    for _ in range(200):
        t0 = time.perf_counter()
        cm(X)
        t_eval.append(time.perf_counter() - t0)
    print(f"\nθ-PSO 100 particles x 300 iterations x 10 waypoints (bridge-ch5, {cm.segments_per_leg} segments/leg, "
          f"{len(m.obstacles)} obstacles): min {min(ts):.3f} s, median {np.median(ts):.3f} s over {repeats} runs "
          f"(target < 1 s; CPU time, single-threaded: min {min(cpu):.3f} s, median {np.median(cpu):.3f} s), "
          f"of which corridor enumeration median {1e3 * np.median(tc):.0f} ms, pattern search median "
          f"{1e3 * np.median(tr):.0f} ms; "
          f"one swarm cost call: median {1e3 * np.median(t_eval):.2f} ms")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--algorithms", default=",".join(ALGS))
    ap.add_argument("--missions", default=",".join(str(ROOT / f) for f in MISSIONS))
    ap.add_argument("--generated", type=int, default=0, help="also N generated missions (seeds 1..N)")
    ap.add_argument("--best-seeds", type=int, default=2, help="seeds per algorithm at 10x the budget (0: none)")
    ap.add_argument("--plot", type=pathlib.Path, help="write convergence_<mission>.png (median history) here")
    args = ap.parse_args()
    algs = args.algorithms.split(",")
    print("Planner benchmark (shared 2-core machine: wall times are noisy; BLAS single-threaded)")
    missions = [load_mission(mp) for mp in args.missions.split(",") if mp]
    missions += [generated(k) for k in range(1, args.generated + 1)]
    for mission in missions:
        m, rows, hist = run(mission, algs, args.seeds)
        print_table(m, rows, best_known(m, algs, args.best_seeds))
        if args.plot:
            from rcu.planning.plots import convergence
            args.plot.mkdir(parents=True, exist_ok=True)
            convergence({a: np.median(np.array(h), axis=0) for a, h in hist.items()},
                        args.plot / f"convergence_{m.id}.png", f"{m.id}: median best cost over {args.seeds} seeds")
        sys.stdout.flush()
    time_theta_pso()
    return 0


if __name__ == "__main__":
    sys.exit(main())
