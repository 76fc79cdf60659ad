"""What one Zenoh ``put`` of a UavState-sized payload costs, in real processes on loopback TCP.

    PYTHONPATH=. .venv/bin/python bench/zenoh_put.py [--rows all|NAME,...] [--puts 600] [--hz 200] [--repeat 3]

For each row: one publisher process (the session config of skynet.mesh.MeshConfig.to_zenoh
for a peer, plus the row's overrides), N subscriber processes (peers dialling the publisher
directly, or clients of a router process in between) and, for the router rows, that router.
The publisher warms up until every subscriber heard it, then runs two windows of the same
paced loop (``--hz``): an idle one without puts and one with ``--puts`` puts of a 330-byte
payload. Reported per put (CPU µs, from getrusage / CLOCK_THREAD_CPUTIME_ID):

* caller: the CPU of the calling thread inside ``put`` (the part the agent's event loop pays);
* process: the publisher process's CPU in the put window minus the idle window, per put
  (caller plus Zenoh's runtime threads: tx, and anything the put wakes);
* wall: median wall time inside ``put``;
* sub: a subscriber's CPU per received sample (window minus its idle rate), median of the subs;
* latency: one-way, ``time.time_ns()`` in the subscriber callback minus the stamp in the
  payload, p50/p99 over all subscribers' samples; lost: samples not received.

Each row is run ``--repeat`` times; the table shows the minimum of caller and process and the
median of the rest. Ratios are against the baseline row (today's STATE class, 3 direct peers).
The machine is shared: CPU time, not wall time, is the measure; latency is indicative.

Found on the 2-vCPU development VM (run to run the baseline's process cost spans 156-265 µs):
a put back to back costs ~1 µs, but paced like the agent's it costs 40-100 µs in the caller
(cold caches after every sleep; zenoh-python keeps the GIL throughout, and half the native
samples are the eventfd write that wakes Zenoh's runtime) and 150-250 µs in the process with
1-3 peers (the first subscriber ~110 µs, each further one ~15-30 µs). No Zenoh setting beat
that beyond the noise; ``transport/unicast/lowlatency`` only moves the tx work onto the caller
(caller x2.5). A subscriber pays ~220 µs per sample bare, ~450 µs through skynet.mesh (the
wake-up of the asyncio consumer is the difference).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve()
ROOT = HERE.parents[1]
PAYLOAD_BYTES = 330          # an encoded UavState
HEADER = struct.Struct("<IBq")  # seq, phase, t_ns (time.time_ns at put)
WARM, MEASURE, END = 0, 1, 2
WARM_HZ = 50.0
TAG = b"\xa1k\xa8UavState"   # where Message.encode puts the kind


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


# --------------------------------------------------------------------------- rows


@dataclasses.dataclass(frozen=True)
class Row:
    name: str
    subs: int = 3
    express: bool = True
    priority: str = "REAL_TIME"          # or "DEFAULT" (DATA)
    congestion: str = "DROP"
    reliability: str = "BEST_EFFORT"
    api: str = "publisher"               # or "session"
    topology: str = "p2p"                # p2p | router | agent (2 peers + a router with subs-2 clients)
    conf: tuple[tuple[str, str], ...] = ()   # (key, json5) overrides on the publisher
    conf_all: bool = False               # apply conf to the subscribers and router too
    destination: str = "ANY"             # publisher allowed_destination
    local_sub: bool = False              # a remote_only subscriber on the publisher's own session
    mesh_subs: bool = False              # subscribers through skynet.mesh (Subscription, asyncio) instead of bare


BASE = Row("baseline: STATE, 3 peers")
ROWS = [
    *(dataclasses.replace(BASE, name=f"subs={n}", subs=n) for n in (0, 1, 2, 5, 9)),
    BASE,
    dataclasses.replace(BASE, name="subscribers via skynet.mesh", mesh_subs=True),
    dataclasses.replace(BASE, name="express=False", express=False),
    dataclasses.replace(BASE, name="priority DATA (default)", priority="DEFAULT"),
    dataclasses.replace(BASE, name="congestion BLOCK", congestion="BLOCK"),
    dataclasses.replace(BASE, name="RELIABLE", reliability="RELIABLE"),
    dataclasses.replace(BASE, name="session.put", api="session"),
    dataclasses.replace(BASE, name="router in path (3 clients)", topology="router"),
    dataclasses.replace(BASE, name="agent-like: 2 peers + router w/ 1 client", topology="agent"),
    dataclasses.replace(BASE, name="qos disabled (all nodes)", conf=(("transport/unicast/qos/enabled", "false"),),
                        conf_all=True),
    dataclasses.replace(BASE, name="lowlatency (all nodes)", conf=(("transport/unicast/qos/enabled", "false"),
                                                                 ("transport/unicast/lowlatency", "true")),
                        conf_all=True),
    dataclasses.replace(BASE, name="batching off", conf=(("transport/link/tx/queue/batching/enabled", "false"),)),
    dataclasses.replace(BASE, name="express=False, batching off", express=False,
                        conf=(("transport/link/tx/queue/batching/enabled", "false"),)),
    dataclasses.replace(BASE, name="tx threads 2", conf=(("transport/link/tx/threads", "2"),)),
    dataclasses.replace(BASE, name="queue size 1", conf=(("transport/link/tx/queue/size/real_time", "1"),)),
    dataclasses.replace(BASE, name="timestamping on", conf=(("timestamping/enabled", "true"),)),
    dataclasses.replace(BASE, name="adminspace on", conf=(("adminspace/enabled", "true"),)),
    dataclasses.replace(BASE, name="routing/peer/mode linkstate (all)", conf=(("routing/peer", '{"mode": "linkstate"}'),),
                        conf_all=True),
    dataclasses.replace(BASE, name="shared memory on", conf=(("transport/shared_memory/enabled", "true"),),
                        conf_all=True),
    dataclasses.replace(BASE, name="allowed_destination REMOTE", destination="REMOTE"),
    dataclasses.replace(BASE, name="+ local remote_only sub", local_sub=True),
    dataclasses.replace(BASE, name="+ local sub, dest REMOTE", local_sub=True, destination="REMOTE"),
]


# --------------------------------------------------------------------------- children


def _conf(mode: str, listen: list[str], connect: list[str], overrides, gossip: bool = True):
    from skynet.mesh.config import MeshConfig, Mode

    conf = MeshConfig(mode=Mode(mode), listen=tuple(listen), connect=tuple(connect),
                      gossip_scouting=gossip).to_zenoh()
    for k, v in overrides:
        conf.insert_json5(k, v)
    return conf


def _stdin_lines() -> "threading.Event":
    go = threading.Event()

    def read() -> None:
        for line in sys.stdin:
            if line.strip() == "go":
                go.set()
        go.set()
    threading.Thread(target=read, daemon=True).start()
    return go


def child_router(spec: dict) -> None:
    import zenoh

    s = zenoh.open(_conf("router", spec["listen"], [], spec["conf"]))
    print("ready", flush=True)
    sys.stdin.read()
    s.close()


def child_sub(spec: dict) -> None:
    import zenoh

    s = zenoh.open(_conf(spec["mode"], spec["listen"], spec["connect"], spec["conf"], gossip=False))
    lat: list[int] = []
    mark = {"warm_t": 0.0, "warm_cpu": 0.0, "first_t": 0.0, "first_cpu": 0.0, "last_t": 0.0, "last_cpu": 0.0,
            "n": 0, "warm": False}
    done = threading.Event()

    def on_sample(zs) -> None:
        now = time.time_ns()
        seq, phase, t_ns = HEADER.unpack_from(zs.payload.to_bytes())
        if phase == MEASURE:
            lat.append(now - t_ns)
            if mark["n"] == 0:
                mark["first_t"], mark["first_cpu"] = time.monotonic(), cpu_s()
            mark["n"] += 1
            mark["last_t"], mark["last_cpu"] = time.monotonic(), cpu_s()
        elif phase == WARM:
            mark["warm_t"], mark["warm_cpu"] = time.monotonic(), cpu_s()
            if not mark["warm"]:
                mark["warm"] = True
                print("warm", flush=True)
        else:
            done.set()

    sub = s.declare_subscriber(spec["key"], on_sample)
    print("ready", flush=True)
    done.wait(spec["timeout_s"])
    n = mark["n"]
    idle_rate = (mark["first_cpu"] - mark["warm_cpu"]) / max(mark["first_t"] - mark["warm_t"], 1e-9)
    per = ((mark["last_cpu"] - mark["first_cpu"]) - idle_rate * (mark["last_t"] - mark["first_t"])) / max(n - 1, 1)
    print("result " + json.dumps({"n": n, "cpu_us": per * 1e6, "lat_ns": lat}), flush=True)
    sub.undeclare()
    s.close()


def child_meshsub(spec: dict) -> None:
    """A subscriber through skynet.mesh (the agent's path: Mesh.subscribe with the STATE class, a
    prefilter, remote_only, and an asyncio consumer on skynet.eventloop's loop)."""

    from skynet.eventloop import run
    from skynet.mesh import Mesh, MeshConfig, QoS

    async def main() -> None:
        cfg = MeshConfig(listen=tuple(spec["listen"]), connect=tuple(spec["connect"]), gossip_scouting=False)
        lat: list[int] = []
        mark = dict.fromkeys(("warm_t", "warm_cpu", "first_t", "first_cpu", "last_t", "last_cpu"), 0.0)
        n = 0
        async with Mesh.open(cfg) as mesh:
            sub = mesh.subscribe(spec["key"], QoS.STATE, remote_only=True, prefilter=_tagged)
            print("ready", flush=True)
            warm = False
            async for s in sub:
                now = time.time_ns()
                seq, phase, t_ns = HEADER.unpack_from(s.payload)
                if phase == MEASURE:
                    lat.append(now - t_ns)
                    if n == 0:
                        mark["first_t"], mark["first_cpu"] = time.monotonic(), cpu_s()
                    n += 1
                    mark["last_t"], mark["last_cpu"] = time.monotonic(), cpu_s()
                elif phase == WARM:
                    mark["warm_t"], mark["warm_cpu"] = time.monotonic(), cpu_s()
                    if not warm:
                        warm = True
                        print("warm", flush=True)
                else:
                    break
            sub.close()
        idle = (mark["first_cpu"] - mark["warm_cpu"]) / max(mark["first_t"] - mark["warm_t"], 1e-9)
        per = ((mark["last_cpu"] - mark["first_cpu"]) - idle * (mark["last_t"] - mark["first_t"])) / max(n - 1, 1)
        print("result " + json.dumps({"n": n, "cpu_us": per * 1e6, "lat_ns": lat}), flush=True)

    run(main())


def _tagged(_key: str, data: bytes) -> bool:
    """The cost of Message.plausible (a length and a tag in the first 40 bytes)."""
    return len(data) <= 4096 and TAG in data[:40]


def child_pub(spec: dict) -> None:
    import zenoh

    go = _stdin_lines()
    s = zenoh.open(_conf("peer", spec["listen"], spec["connect"], spec["conf"]))
    kw = dict(congestion_control=getattr(zenoh.CongestionControl, spec["congestion"]),
              priority=getattr(zenoh.Priority, spec["priority"]), express=spec["express"])
    key = spec["key"]
    if spec["api"] == "publisher":
        pub = s.declare_publisher(key, reliability=getattr(zenoh.Reliability, spec["reliability"]),
                                  allowed_destination=getattr(zenoh.Locality, spec["destination"]), **kw)
        put = pub.put
    else:
        def put(payload, _put=s.put) -> None:
            _put(key, payload, **kw)
    local = None
    if spec["local_sub"]:
        local = s.declare_subscriber(key, lambda zs: None, allowed_origin=zenoh.Locality.REMOTE)
    pad = TAG + bytes(PAYLOAD_BYTES - HEADER.size - len(TAG))
    print("ready", flush=True)
    seq = 0
    while not go.is_set():                                   # warm-up until every subscriber heard us
        put(HEADER.pack(seq, WARM, time.time_ns()) + pad)
        seq += 1
        time.sleep(1 / WARM_HZ)
    n, period = spec["puts"], 1 / spec["hz"]
    tt, pc = time.thread_time_ns, time.perf_counter_ns

    def window(do_put: bool) -> tuple[float, list[int], list[int]]:
        caller, wall = [], []
        c0 = cpu_s()
        t_next = time.monotonic()
        for i in range(n):
            payload = HEADER.pack(i, MEASURE, time.time_ns()) + pad
            a, w = tt(), pc()
            if do_put:
                put(payload)
            w, b = pc() - w, tt()
            caller.append(b - a)
            wall.append(w)
            t_next += period
            d = t_next - time.monotonic()
            if d > 0:
                time.sleep(d)
        return cpu_s() - c0, caller, wall

    time.sleep(0.3)
    idle_cpu, idle_caller, _ = window(False)
    put_cpu, caller, wall = window(True)
    for _ in range(5):
        put(HEADER.pack(0, END, 0) + pad)
        time.sleep(0.02)
    print("result " + json.dumps({
        "caller_us": (statistics.mean(caller) - statistics.mean(idle_caller)) / 1e3,
        "caller_p50_us": statistics.median(caller) / 1e3,
        "process_us": (put_cpu - idle_cpu) / n * 1e6,
        "wall_us": statistics.median(wall) / 1e3,
    }), flush=True)
    if local is not None:
        local.undeclare()
    s.close()


# --------------------------------------------------------------------------- orchestration


class Child:
    def __init__(self, role: str, spec: dict, log: Path) -> None:
        self.err = open(log, "ab")
        self.p = subprocess.Popen([sys.executable, str(HERE), "--child", role, json.dumps(spec)],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.err, text=True,
                                  cwd=ROOT, env={**os.environ, "PYTHONPATH": os.pathsep.join(
                                      filter(None, (os.environ.get("PYTHONPATH"), str(ROOT))))})

    def expect(self, word: str) -> str:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            if line.startswith(word):
                return line[len(word):].strip()
        raise RuntimeError(f"child exited before {word!r} (rc {self.p.wait()}); see {self.err.name}")

    def send(self, line: str) -> None:
        assert self.p.stdin is not None
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()

    def stop(self) -> None:
        if self.p.stdin and not self.p.stdin.closed:
            self.p.stdin.close()
        try:
            self.p.wait(10)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
        self.err.close()


def run_row(row: Row, puts: int, hz: float, log: Path) -> dict:
    from skynet.ports import free_ports

    ep = lambda p: f"tcp/127.0.0.1:{p}"  # noqa: E731
    key = "skynet/bench/uav/1/state"
    pub_port, router_port, *sub_ports = free_ports(2 + max(row.subs, 1))
    conf = [list(kv) for kv in row.conf]
    others = conf if row.conf_all else []
    children: list[Child] = []
    router = None
    pub_connect: list[str] = []
    sub_specs = []
    if row.topology in ("router", "agent"):
        router = Child("router", {"listen": [ep(router_port)], "conf": others}, log)
        router.expect("ready")
        pub_connect = [ep(router_port)]
    for i in range(row.subs):
        direct = row.topology == "p2p" or (row.topology == "agent" and i < 2)
        sub_specs.append({"mode": "peer" if direct else "client", "key": key, "conf": others,
                          "listen": [ep(sub_ports[i])] if direct else [],
                          "connect": [ep(pub_port)] if direct else [ep(router_port)],
                          "timeout_s": puts / hz * 2 + 20})
    try:
        subs = [Child("meshsub" if row.mesh_subs else "sub", s, log) for s in sub_specs]
        children += subs
        for c in subs:
            c.expect("ready")
        pub = Child("pub", {"listen": [ep(pub_port)], "connect": pub_connect, "conf": conf, "key": key,
                            "puts": puts, "hz": hz, **{f: getattr(row, f) for f in (
                                "express", "priority", "congestion", "reliability", "api", "destination",
                                "local_sub")}}, log)
        children.append(pub)
        pub.expect("ready")
        for c in subs:
            c.expect("warm")
        time.sleep(0.5)   # declarations settled, links idle
        pub.send("go")
        res = json.loads(pub.expect("result"))
        sub_res = [json.loads(c.expect("result")) for c in subs]
    finally:
        for c in children:
            c.stop()
        if router is not None:
            router.stop()
    lat = sorted(x for r in sub_res for x in r["lat_ns"])
    res["sub_us"] = statistics.median(r["cpu_us"] for r in sub_res) if sub_res else float("nan")
    res["lat_p50_us"] = lat[len(lat) // 2] / 1e3 if lat else float("nan")
    res["lat_p99_us"] = lat[min(len(lat) - 1, int(len(lat) * 0.99))] / 1e3 if lat else float("nan")
    res["lost"] = puts * row.subs - len(lat)
    return res


def summarise(runs: list[dict]) -> dict:
    out = {k: min(r[k] for r in runs) for k in ("caller_us", "process_us")}
    for k in ("caller_p50_us", "wall_us", "sub_us", "lat_p50_us", "lat_p99_us", "lost"):
        out[k] = statistics.median(r[k] for r in runs)
    return out


def table(results: dict[str, dict]) -> str:
    base = results.get(BASE.name)
    head = ("| row | caller µs | × | process µs | × | wall µs | sub µs/sample | lat p50 µs | lat p99 µs | lost |\n"
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    lines = [head]
    for name, r in results.items():
        rc = f"{r['caller_us'] / base['caller_us']:.2f}" if base else ""
        rp = f"{r['process_us'] / base['process_us']:.2f}" if base else ""
        lines.append(f"| {name} | {r['caller_us']:.1f} | {rc} | {r['process_us']:.1f} | {rp} | {r['wall_us']:.1f} "
                     f"| {r['sub_us']:.1f} | {r['lat_p50_us']:.0f} | {r['lat_p99_us']:.0f} | {r['lost']:.0f} |")
    return "\n".join(lines)


def main() -> int:
    if len(sys.argv) >= 4 and sys.argv[1] == "--child":
        {"pub": child_pub, "sub": child_sub, "meshsub": child_meshsub, "router": child_router}[sys.argv[2]](json.loads(sys.argv[3]))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", default="all", help="comma-separated row names (substring match), or all")
    ap.add_argument("--puts", type=int, default=600)
    ap.add_argument("--hz", type=float, default=200.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    rows = ROWS if a.rows == "all" else [r for r in ROWS if any(w in r.name for w in a.rows.split(","))]
    if BASE not in rows:
        rows = [BASE, *rows]
    log = Path(tempfile.mkdtemp(prefix="zenoh-put-")) / "children.log"
    print(f"{a.puts} puts at {a.hz:g} Hz, {PAYLOAD_BYTES} B, x{a.repeat}; children's stderr: {log}", file=sys.stderr)
    results: dict[str, dict] = {}
    for rep in range(a.repeat):
        for row in rows:
            r = run_row(row, a.puts, a.hz, log)
            results.setdefault(row.name, {"runs": []})["runs"].append(r)
            print(f"  [{rep + 1}/{a.repeat}] {row.name}: caller {r['caller_us']:.1f} µs, process "
                  f"{r['process_us']:.1f} µs, sub {r['sub_us']:.1f} µs, p50 {r['lat_p50_us']:.0f} µs",
                  file=sys.stderr, flush=True)
    print(table({name: summarise(v["runs"]) for name, v in results.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
