"""Fault-injection report (issue 7): run the fault suite's scenarios, one row each.

    .venv/bin/python bench/faults.py [--only gateway,rcu,...] [--out DIR] [--json]

Each scenario (tests/faults/scenarios.py) is one bridge-ch6 loopback mission
at speed-up 2 with real processes and one fault injected; the columns:

* injected at: seconds after take-off was commanded;
* detected after: from the injection until the system showed it (photos
  queued, the others in HOLD, capture stopped, drops counted);
* recovered after: from the end of the fault (restart, heal, flood stopped)
  until the system was whole again (queues drained, formation re-formed);
* min separation of any two UAVs (m; must be >= 2 r_Q = 1.0 m);
* mesh p99 ms: the 99th percentile of a UavState's sender-to-receiver latency
  over the run (the report's mesh_latency_ms). It is the machine's figure (a
  2-core machine shared with other runs): reported here, bounded by no test.
  Under the flood, issue 7 asks < 20 ms; the wall-clock row's figure is the
  injected step itself (uav2's sender times are 5 s off);
* photos lost and duplicates (both must be 0); completed.

A baseline row (no fault) is flown first, so the separation and run time of
each fault row can be compared with it. The machine is shared (2 cores,
other test runs): the times are noisy and the missions run at speed-up 2.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import pathlib
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from faults.scenarios import SCENARIOS, FaultResult, Unavailable, fly  # noqa: E402

COLS = ["fault", "injected at s", "detected after s", "recovered after s", "min sep m", "mesh p99 ms",
        "photos lost", "duplicates", "completed"]


async def baseline(out: pathlib.Path) -> FaultResult:
    async def inject(run, res, t_to):
        return None

    return await fly("(baseline: no fault)", out, inject)


def table(rows: list[list[str]]) -> str:
    w = [max(len(r[i]) for r in [COLS, *rows]) for i in range(len(COLS))]
    line = lambda r: "  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r))  # noqa: E731
    return "\n".join([line(COLS), "  ".join("-" * x for x in w), *map(line, rows)])


async def main_async(args) -> int:
    names = [n for n in (args.only.split(",") if args.only else SCENARIOS)]
    out = pathlib.Path(args.out or tempfile.mkdtemp(prefix="skynet-faults-"))
    rows, results, t0 = [], [], time.monotonic()
    todo = ([("baseline", baseline)] if not args.no_baseline else []) + [(n, SCENARIOS[n]) for n in names]
    for name, fn in todo:
        print(f"--- {name} ...", file=sys.stderr, flush=True)
        try:
            res = await fn(out / name)
        except Unavailable as exc:
            rows.append([name, "-", "-", "-", "-", "-", "-", "-", f"skipped: {exc}"])
            continue
        except Exception as exc:  # noqa: BLE001 - a failed scenario is a row, not the end of the report
            rows.append([name, "-", "-", "-", "-", "-", "-", "-", f"FAILED: {type(exc).__name__}: {exc}"[:120]])
            continue
        rows.append(res.row())
        results.append(res)
        print(f"    {res.duration_s:.0f} s; facts {json.dumps(res.facts, default=str)[:400]}", file=sys.stderr)
    print(table(rows))
    print(f"\n{len(results)} missions in {time.monotonic() - t0:.0f} s; run dirs under {out}")
    if args.json:
        print(json.dumps([{"name": r.name, "row": r.row(), "facts": r.facts} for r in results], default=str))
    bad = [r for r in results if r.lost or r.duplicates or not r.completed]
    return 1 if bad else 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", default="", help=f"comma-separated subset of {','.join(SCENARIOS)}")
    p.add_argument("--out", default=None, help="parent directory of the runs (default: a temporary one)")
    p.add_argument("--no-baseline", action="store_true", help="skip the no-fault baseline mission")
    p.add_argument("--json", action="store_true", help="also print the results as JSON")
    return asyncio.run(main_async(p.parse_args()))


if __name__ == "__main__":
    sys.exit(main())
