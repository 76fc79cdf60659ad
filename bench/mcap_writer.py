"""McapLog's writer thread: CPU time per record, this tree against another revision.

    .venv/bin/python bench/mcap_writer.py [--before 8c179ed] [--members 6] [--seconds 20] [--repeat 5]

One flying agent's second of log, ``--seconds`` times over: its own
UavState and each other member's (``--members`` in all, 25 Hz each) through
``McapLog.raw`` as the mesh delivers them, every member's UavStatus at 2 Hz,
and its DroneLog's Foxglove messages at every own state (``/uavN/fix``
foxglove.LocationFix and ``/uavN/tf`` foxglove.FrameTransform; trail and
scene at their own rates), a Log line and an event every second. The
records are queued first, then written by McapLog's own thread (which
waits for them all, so that it does not share the GIL with the feed) to a
zstd file in a temporary folder; the writer's CPU is its thread's
``time.thread_time`` from then to the finished file, best of ``--repeat``.

The ``before`` side is revision ``--before`` (``git archive`` into a
temporary folder), run in a subprocess of this same invocation with the
same records; ``after`` is this tree. Both files are read back: the bench
fails unless every message (topic, schema, log time and the parsed JSON)
is the same in both. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import threading
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]

T0_NS = 1_800_000_000_000_000_000
STATE_HZ = 25
STATUS_HZ = 2
SITE = "bench"


#: the revision the bench compares against by default: the writer before its fast path
BEFORE_REV = "8c179ed"

def feed(log, members: int, seconds: int) -> int:
    """Queue the record mix on McapLog ``log``; the number of records queued."""
    from agent.drone_log import DroneLog
    from skynet import keys, messages

    own = 1
    drone = DroneLog(log, own)
    n0 = log.enqueued
    seqs = dict.fromkeys(range(1, members + 1), 0)
    steps = seconds * STATE_HZ
    for i in range(steps):
        t_ns = T0_NS + i * (1_000_000_000 // STATE_HZ)
        for uid in range(1, members + 1):
            seqs[uid] += 1
            a = 0.01 * i + uid
            pos = (10.0 * math.cos(a), 10.0 * math.sin(a), 20.0 + 0.1 * uid)
            att = (0.01 * math.sin(a), -0.02 * math.cos(a), a % math.pi)
            lat, lon, alt = -33.9 + pos[1] * 9e-6, 151.2 + pos[0] * 1.1e-5, 40.0 + pos[2]
            msg = messages.UavState(
                sender=f"uav{uid}", seq=seqs[uid], t_ns=t_ns + 1_000 * uid, uav_id=uid, pos_enu_m=pos,
                lat_deg=lat, lon_deg=lon, alt_amsl_m=alt, vel_enu_mps=(-0.1 * pos[1], 0.1 * pos[0], 0.0),
                att_rpy_rad=att, mode="GUIDED", armed=True, battery_pct=80.0 - 0.001 * i, battery_v=15.1,
                progress_s=i / STATE_HZ, mono_ns=5_000_000_000 + i * 40_000_000)
            log.raw(keys.uav_state(SITE, uid), msg.encode(), msg.t_ns)
            if uid == own:
                drone.state(msg.t_ns, pos, att, lat, lon, alt, True)
            if i % (STATE_HZ // STATUS_HZ) == uid % (STATE_HZ // STATUS_HZ):
                st = messages.UavStatus(
                    sender=f"uav{uid}", seq=seqs[uid], t_ns=t_ns, uav_id=uid, phase=messages.Phase.FORMATION,
                    formation_err_m=0.25, c_i=1, health="ok", photo_queue=i % 4, photo_queue_bytes=i * 1000,
                    drops=0, mission_id="bench-mission", at_slot=True, progress_s=i / STATE_HZ)
                log.raw(keys.uav_status(SITE, uid), st.encode(), st.t_ns)
        if i % STATE_HZ == 0:
            log.log(2, "agent/uav1", f"formation error {0.25 + i * 1e-4:.3f} m", t_ns)
            log.event("/uav1/agent/tick", {"tick": i, "late_ms": 0.4, "phase": "formation"}, t_ns)
    return log.enqueued - n0


def worker(members: int, seconds: int, repeat: int, out_dir: pathlib.Path) -> dict:
    """Best writer CPU of ``repeat`` logs of the record mix, with the skynet on sys.path."""
    from skynet.mcaplog import McapLog

    class Timed(McapLog):
        """Its thread waits for ``go``: it writes every record queued, without sharing the GIL with the feed."""

        def __init__(self, *args, **kwargs) -> None:
            self.go = threading.Event()
            super().__init__(*args, **kwargs)

        def _run(self) -> None:
            self.go.wait()
            t0 = time.thread_time()
            try:
                super()._run()
            finally:
                self.cpu_s = time.thread_time() - t0

    best = math.inf
    n = 0
    path = out_dir / "log.mcap"
    for _ in range(repeat):
        log = Timed(path, recorder="uav1", queue_max=10**7, queue_max_bytes=1 << 34)
        n = feed(log, members, seconds)
        log.go.set()
        log.close()
        assert log.written == n and log.bad == 0 and log.dropped == 0, (log.written, n, log.bad)
        best = min(best, log.cpu_s)
    return {"records": n, "cpu_s": best, "path": str(path), "file_bytes": path.stat().st_size}


def messages_of(path: str) -> list[tuple[str, str, int, object]]:
    from skynet.mcaplog import read_messages
    return [(topic, schema, t, json.loads(data)) for topic, schema, t, data in read_messages(path)]


def run_side(tree: pathlib.Path, a: argparse.Namespace, out_dir: pathlib.Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, str(ROOT / "bench" / "mcap_writer.py"), "--worker", str(out_dir),
           "--members", str(a.members), "--seconds", str(a.seconds), "--repeat", str(a.repeat)]
    res = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, check=False)
    if res.returncode:
        raise SystemExit(f"{tree}: worker failed:\n{res.stderr}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    # the last revision before the writer's fast path (orjson, packed records, skynet/mcapwriter.py)
    ap.add_argument("--before", default=BEFORE_REV, help=f"git revision to compare against (default {BEFORE_REV})")
    ap.add_argument("--members", type=int, default=6, help="members whose UavState the agent logs (with its own)")
    ap.add_argument("--seconds", type=int, default=20, help="seconds of flight logged per repeat")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--worker", type=pathlib.Path, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker is not None:
        print(json.dumps(worker(a.members, a.seconds, a.repeat, a.worker)))
        return 0
    if subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{a.before}^{{commit}}"],
                      capture_output=True).returncode:
        raise SystemExit(f"mcap_writer: no git revision {a.before!r} to compare against (--before REV)")
    with tempfile.TemporaryDirectory(prefix="mcap-writer-bench-") as tmp:
        tmp_p = pathlib.Path(tmp)
        before_tree = tmp_p / "before"
        before_tree.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", a.before, "skynet", "agent"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(before_tree)], input=archive, check=True)
        sides = {}
        for name, tree in (("before", before_tree), ("after", ROOT)):
            (tmp_p / name / "out").mkdir(parents=True, exist_ok=True)
            sides[name] = run_side(tree, a, tmp_p / name / "out")
        sys.path.insert(0, str(ROOT))
        old, new = messages_of(sides["before"]["path"]), messages_of(sides["after"]["path"])
        same = old == new
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", a.before],
                         capture_output=True, text=True).stdout.strip()
    n = sides["after"]["records"]
    print(f"McapLog writer thread, {a.members} members x {STATE_HZ} Hz UavState + statuses + "
          f"DroneLog fix/tf/trail/scene, {a.seconds} s: {n} records; best of {a.repeat}; "
          f"{os.cpu_count()} CPUs\n")
    print("| side | records | writer CPU (s) | µs / record | file (bytes) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for name, label in (("before", f"before ({a.before} {rev})"), ("after", "after (this tree)")):
        s = sides[name]
        print(f"| {label} | {s['records']} | {s['cpu_s']:.3f} | {s['cpu_s'] / s['records'] * 1e6:.2f} | "
              f"{s['file_bytes']} |")
    ratio = sides["before"]["cpu_s"] / sides["after"]["cpu_s"]
    print(f"\nspeed-up: {ratio:.2f}x; messages read back identical (topic, schema, log time, JSON): "
          f"{'yes' if same else 'NO'} ({len(new)} messages)")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
