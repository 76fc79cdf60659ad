"""Random-mission campaign: plan and fly generated missions end to end in the loopback.

    .venv/bin/python bench/missions.py [--seeds 1-20] [--uavs 2,3,4] [--speedup 2]
                                       [--out DIR] [--report]

For each seed N: ``skynet mission random --seed N --uavs K`` (K cycles over
``--uavs``: seed N gets the ((N - 1) mod len)-th), the plan made offline
with the mission's own budget (rcu.planning.plan_mission: its independent
feasibility check), then ``skynet loopback MISSION --speedup S --json``.
A flight passes when the loopback exits 0: the mission completed, every
captured photo reached the RCU, and no separation (2 r_Q) or obstacle
clearance limit was broken on the SITLs' ground truth. Prints one row per
mission (seed, K, completed, shape error formation_rms_m, min separation,
min clearance, photos captured/received, recall, wall time), then the pass
rate and the cause of each failure. Flights run one at a time: the machine
has 2 cores, and a flight starved of CPU is not the flight under test.
Run directories stay in ``--out`` (default /tmp/skynet-missions) for the
post-mortem.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rcu.planning.pipeline import plan_mission  # noqa: E402
from skynet.mission import load_mission  # noqa: E402

#: Seconds one loopback flight may take before the campaign gives up on it (the CLI's own
#: --timeout below it, so the run still writes its summary).
FLIGHT_TIMEOUT_S = 600.0


def seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def cause(summary: dict, rc: int, stderr: str) -> str:
    """Why a flight failed, from its summary (and the launcher's last words)."""
    why = []
    if not summary:
        return f"no summary (exit {rc}): {stderr.strip().splitlines()[-1] if stderr.strip() else '-'}"
    if summary.get("error"):
        why.append(str(summary["error"]))
    if not summary.get("completed"):
        why.append("not completed")
    if summary.get("separation_ok") is False:
        why.append(f"separation {summary.get('min_separation_m')} m < 2 r_Q")
    if summary.get("clearance_ok") is False:
        why.append(f"clearance {summary.get('min_obstacle_clearance_m')} m < 0")
    if summary.get("photos_received") != summary.get("photos_captured"):
        why.append(f"photos {summary.get('photos_received')}/{summary.get('photos_captured')} received")
    bad = {k: v for k, v in (summary.get("exit_codes") or {}).items() if v != 0}
    if bad:
        why.append(f"exit codes {bad}")
    tail = [ln for ln in stderr.splitlines() if "timeout" in ln or "exited early" in ln or "refused" in ln]
    if tail:
        why.append(tail[-1].strip())
    return "; ".join(why) or f"exit {rc}"


def fly_one(seed: int, k: int, args: argparse.Namespace, out: pathlib.Path) -> dict:
    mission = out / "missions" / f"random-{seed}-k{k}.toml"
    mission.parent.mkdir(parents=True, exist_ok=True)
    gen = subprocess.run([sys.executable, "-m", "skynet", "mission", "random", "--seed", str(seed), "--uavs",
                          str(k), "--out", str(mission)], capture_output=True, text=True)
    row = {"seed": seed, "uavs": k, "mission": str(mission)}
    if gen.returncode != 0:
        row.update(ok=False, cause=f"generator exit {gen.returncode}: {gen.stderr.strip()}")
        return row
    row["about"] = gen.stdout.strip().partition(": ")[2]
    plan = plan_mission(load_mission(mission))
    row["plan_feasible"] = plan.feasible
    row["iwps"] = [i.shape for i in plan.iwps]
    run_dir = out / "runs" / f"seed{seed}"
    argv = [sys.executable, "-m", "skynet", "loopback", str(mission), "--speedup", str(args.speedup), "--json",
            "--out", str(run_dir), "--timeout", str(FLIGHT_TIMEOUT_S - 60)]
    if not args.report:
        argv.append("--no-report")
    t0 = time.monotonic()
    try:
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=FLIGHT_TIMEOUT_S)
        rc, stdout, stderr = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as exc:
        rc, stdout, stderr = -1, exc.stdout or "", (exc.stderr or "") + "\nbench: flight timed out"
        stdout = stdout.decode() if isinstance(stdout, bytes) else stdout
        stderr = stderr.decode() if isinstance(stderr, bytes) else stderr
    row["wall_s"] = round(time.monotonic() - t0)
    (run_dir / "loopback.stderr").parent.mkdir(parents=True, exist_ok=True)
    (run_dir / "loopback.stderr").write_text(stderr)
    try:
        summary = json.loads(stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        summary = {}
    row["summary"] = summary
    row["ok"] = rc == 0
    if not row["ok"]:
        row["cause"] = cause(summary, rc, stderr)
    return row


def fmt(v, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def print_table(rows: list[dict]) -> None:
    hdr = (f"{'seed':>4s} {'K':>2s} {'completed':>9s} {'shape m':>8s} {'sep m':>6s} {'clear m':>7s} "
           f"{'photos':>7s} {'recall':>6s} {'wall s':>6s}  mission")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        s = r.get("summary", {})
        photos = f"{s.get('photos_received', '-')}/{s.get('photos_captured', '-')}"
        print(f"{r['seed']:4d} {r['uavs']:2d} {str(bool(s.get('completed'))):>9s} "
              f"{fmt(s.get('formation_rms_m')):>8s} {fmt(s.get('min_separation_m')):>6s} "
              f"{fmt(s.get('min_obstacle_clearance_m')):>7s} {photos:>7s} {fmt(s.get('recall')):>6s} "
              f"{r.get('wall_s', '-'):>6}  {r.get('about', '')}")
    n_ok = sum(r["ok"] for r in rows)
    print(f"\npass rate: {n_ok}/{len(rows)} ({100.0 * n_ok / max(len(rows), 1):.0f} %)")
    for r in rows:
        if not r["ok"]:
            print(f"  seed {r['seed']} ({r['mission']}): {r['cause']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=seeds, default=seeds("1-20"), help="e.g. 1-20 or 3,7,9 (1-20)")
    ap.add_argument("--uavs", default="2,3,4", help="formation sizes, cycled over the seeds (2,3,4)")
    ap.add_argument("--speedup", type=float, default=2.0, help="loopback SITL speed-up (2)")
    ap.add_argument("--out", default="/tmp/skynet-missions", help="missions and run directories")
    ap.add_argument("--report", action="store_true", help="also write each run's HTML report")
    args = ap.parse_args()
    sizes = [int(x) for x in args.uavs.split(",")]
    out = pathlib.Path(args.out)
    rows = []
    for seed in args.seeds:
        k = sizes[(seed - 1) % len(sizes)]
        row = fly_one(seed, k, args, out)
        rows.append(row)
        s = row.get("summary", {})
        print(f"seed {seed} K={k}: {'ok' if row['ok'] else 'FAIL: ' + row['cause']} "
              f"(plan feasible {row.get('plan_feasible')}, {row.get('wall_s', '-')} s, "
              f"shape {s.get('formation_rms_m')}, sep {s.get('min_separation_m')}, "
              f"clear {s.get('min_obstacle_clearance_m')})", file=sys.stderr, flush=True)
    (out / "campaign.json").write_text(json.dumps(rows, indent=1, default=str))
    print_table(rows)
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
