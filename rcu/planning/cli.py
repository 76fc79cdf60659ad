"""``skynet plan MISSION.toml``: plan a mission offline and write plan.json, waypoint files, plots.

Exit codes: 0 feasible, 3 infeasible (the plan is still written and
printed), 2 bad input (the message names the file, the key and the problem).
Parsers only (``skynet --help`` imports nothing heavy); the handler is
rcu.planning.commands.run.
"""

from __future__ import annotations

import argparse
import pathlib

#: the optimisers of rcu.planning.optimisers, by name (kept here: the parser imports no numpy)
ALGORITHMS = ("theta-pso", "pso", "ga", "tlbo", "de")


def register(subparsers: argparse._SubParsersAction) -> None:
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
    p.set_defaults(func="rcu.planning.commands:run")
