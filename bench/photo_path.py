"""Photo path benchmark: 12 MP JPEGs from 3 agents to the RCU through the gateway.

    .venv/bin/python bench/photo_path.py [--photos 30] [--size 12mp|demo] [--agents 3]
                                         [--rate 4] [--detect-photos 6] [--quality 97]

The photo: one frame rendered by sitl.camera at 4000x3000 (the bridge-ch6
synthetic concrete with its seeded defects, head-on at the stand-off), JPEG
quality 97 (about 4.5 MB, a GoPro Hero 4 12 MP frame is 3-5 MB); rendered
once (~11 s) and cached in /tmp/skynet-bench-cache.

1. Floors, in the same run, with the same bytes (the encoded Photo message):
   a raw TCP connection between two processes on 127.0.0.1, (a) streaming
   every photo back to back, (b) one application-level ack per photo, (c) an
   ack only after the receiver wrote and fsynced the photo (what the RCU
   promises before it acks). Then the Photo through the mesh.
2. The system: `skynet gateway` (router), `skynet rcu` (a Zenoh client of
   the gateway, as over 4G, detection off) and ``--agents`` sender processes
   acting as agents: a Zenoh peer session to the gateway, the agent's real
   PhotoQueue (fsync on enqueue) and Forwarder (one request in flight per
   agent, reply = PhotoAck after the RCU's fsync).
   * burst: every agent enqueues its share at once; "sustained" is the ack
     rate between the first and the last ack over all agents.
   * paced: the agents together capture ``--rate`` photos/s (default 4, the
     thesis's worst-case real-time limit, 7.3.1); capture (enqueue) to stored
     (ack received) latency.
   Per photo we also report the request time (send to ack), the figure the
   thesis's 71 ms average transmission delay compares to.
3. Detection: rcu.detect in this process on the same JPEG (time per image),
   and an RCU with detection on fed ``--detect-photos`` photos: intake next
   to detection, and the daemon's detection rate (spacing of the detection
   index's t_ns while backlogged).

Ratios are against the TCP floor measured in the same run. The machine is
shared (2 cores, other engineers' tests): numbers are noisy.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import pathlib
import shutil
import socket
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve()
sys.path.insert(0, str(HERE.parent / "_procs"))

import benchlib as B  # noqa: E402

# --------------------------------------------------------------------------- TCP floor

HDR = 9  # 8-byte length + 1-byte flag
ACK, FSYNC = 1, 2


def _recv_exact(conn: socket.socket, buf: memoryview) -> None:
    got = 0
    while got < len(buf):
        n = conn.recv_into(buf[got:])
        if n == 0:
            raise EOFError
        got += n


def tcp_sink(port: int, outdir: str) -> None:
    """Child: receive frames; ack those flagged, after write+fsync for FSYNC."""
    srv = socket.create_server(("127.0.0.1", port))
    print("READY", flush=True)
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    hdr = bytearray(HDR)
    data = bytearray(40 * 1024 * 1024)
    k = 0
    try:
        while True:
            _recv_exact(conn, memoryview(hdr))
            n, flag = int.from_bytes(hdr[:8], "little"), hdr[8]
            _recv_exact(conn, memoryview(data)[:n])
            if flag == FSYNC:
                k += 1
                path = os.path.join(outdir, f"{k}.bin")
                with open(path, "wb") as fh:
                    fh.write(memoryview(data)[:n])
                    fh.flush()
                    os.fsync(fh.fileno())
                os.unlink(path)
            if flag:
                conn.sendall(b"A")
    except EOFError:
        pass


def tcp_floor(payload: bytes, count: int, tmp: pathlib.Path) -> dict:
    port = B.free_ports(1)[0]
    sink = subprocess.Popen([sys.executable, str(HERE), "--tcp-sink", str(port), str(tmp)],
                            stdout=subprocess.PIPE, text=True)
    assert sink.stdout is not None
    sink.stdout.readline()
    s = socket.create_connection(("127.0.0.1", port))
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    out: dict = {}

    def frame(flag: int, body: bytes = payload) -> bytes:
        return len(body).to_bytes(8, "little") + bytes([flag])

    for _ in range(3):  # warm-up: the sink's buffer paged in, the connection's window opened
        s.sendall(frame(ACK))
        s.sendall(payload)
        s.recv(1)

    # (a) streaming: everything back to back, one ack at the end
    t0 = time.perf_counter()
    for _ in range(count):
        s.sendall(frame(0))
        s.sendall(payload)
    s.sendall(frame(ACK, b""))
    s.recv(1)
    out["stream"] = {"elapsed_s": time.perf_counter() - t0, "lat_ms": []}
    for name, flag in (("ack", ACK), ("fsync", FSYNC)):
        lat = []
        t0 = time.perf_counter()
        for _ in range(count):
            t1 = time.perf_counter()
            s.sendall(frame(flag))
            s.sendall(payload)
            s.recv(1)
            lat.append((time.perf_counter() - t1) * 1e3)
        out[name] = {"elapsed_s": time.perf_counter() - t0, "lat_ms": lat}
    s.close()
    sink.wait(30)
    return out


# --------------------------------------------------------------------------- sender (an agent)


async def sender(a: argparse.Namespace) -> None:
    from agent.forwarder import Forwarder, PhotoQueue
    from skynet import keys
    from skynet.mesh import Mesh, MeshConfig, Mode

    jpeg = pathlib.Path(a.jpeg).read_bytes()
    meta = json.loads(pathlib.Path(a.meta).read_text())
    site, mission = meta["site"], a.mission
    cfg = MeshConfig(mode=Mode.PEER, listen=(f"tcp/127.0.0.1:{a.port}",), connect=(a.gateway,))
    acks: dict[str, int] = {}
    rtts: dict[str, float] = {}
    want = {"n": 0}
    done = asyncio.Event()

    def on_ack(ack, rtt_s: float) -> None:
        acks[ack.photo_id] = time.time_ns()
        rtts[ack.photo_id] = rtt_s * 1e3
        if len(acks) >= want["n"]:
            done.set()

    async with Mesh.open(cfg) as mesh:
        async with mesh.liveliness(keys.alive(site, "rcu", 0)) as lv:
            while not (await lv.recv(120)).alive:
                pass
        q = PhotoQueue(a.queue, 10**11)
        fwd = Forwarder(q, mesh, site, a.uav, timeout_s=300.0, retry_s=0.5, on_ack=on_ack)
        task = asyncio.create_task(fwd.run())
        seq = 0

        async def capture(n: int, interval_s: float) -> dict[str, int]:
            nonlocal seq
            caps: dict[str, int] = {}
            want["n"] = len(acks) + n
            done.clear()
            t0 = time.monotonic()
            for i in range(n):
                await asyncio.sleep(max(0.0, t0 + i * interval_s - time.monotonic()))
                seq += 1
                p = B.make_photo(jpeg, meta, a.uav, seq, mission)
                caps[p.photo_id] = p.capture_t_ns
                q.put(p.encode())  # the agent's queue: fsync before it counts as captured
            await asyncio.wait_for(done.wait(), 600)
            return caps

        await capture(1, 0.0)  # warm-up: routes resolved, queryable found
        print("READY", flush=True)
        while True:
            line = (await asyncio.to_thread(sys.stdin.readline)).split()
            if not line or line[0] == "QUIT":
                break
            fails0 = fwd.failures
            caps = await capture(int(line[1]), float(line[2]) if len(line) > 2 else 0.0)
            print("RESULT " + json.dumps({
                "capture": caps, "ack": {k: acks[k] for k in caps}, "rtt_ms": {k: rtts[k] for k in caps},
                "failures": fwd.failures - fails0}), flush=True)
        task.cancel()


# --------------------------------------------------------------------------- the system


class System:
    """gateway + rcu + N senders, in ``tmp``."""

    def __init__(self, tmp: pathlib.Path, jpeg_p: pathlib.Path, meta_p: pathlib.Path, meta: dict,
                 agents: int, detect: bool, tag: str) -> None:
        self.tmp = tmp / tag
        self.tmp.mkdir(parents=True)
        self.procs: list[B.Proc] = []
        self.senders: list[B.Proc] = []
        site = meta["site"]
        gw_port, *ports = B.free_ports(1 + agents)
        gw = f"tcp/127.0.0.1:{gw_port}"
        self.store = self.tmp / "rcu"
        (self.tmp / "site.toml").write_text(B.toml_text({
            "site": site, "mesh": {"listen": [gw]}, "log": {"dir": str(self.tmp / "logs")}}))
        (self.tmp / "rcu.toml").write_text(B.toml_text({
            "site": site, "mission": meta["mission"], "mission_file": str(B.MISSION), "store": str(self.store),
            "log_dir": str(self.tmp / "logs"), "mesh": {"mode": "client", "connect": [gw]},
            "detect": {"enabled": detect}}))
        try:
            g = self._start("gateway", B.skynet("gateway", "--config", str(self.tmp / "site.toml")))
            g.wait_line("gateway ready", 60)
            r = self._start("rcu", B.skynet("rcu", "--config", str(self.tmp / "rcu.toml")))
            r.wait_line("rcu ready", 120)
            for i in range(agents):
                p = self._start(f"agent{i + 1}", [
                    sys.executable, str(HERE), "--sender", "--uav", str(i + 1), "--port", str(ports[i]),
                    "--gateway", gw, "--jpeg", str(jpeg_p), "--meta", str(meta_p), "--mission", meta["mission"],
                    "--queue", str(self.tmp / f"queue{i + 1}")], stdin=True)
                self.senders.append(p)
            for p in self.senders:
                p.wait_line("READY", 180)
        except BaseException:
            self.close()
            raise

    def _start(self, name: str, argv: list[str], stdin: bool = False) -> B.Proc:
        p = B.Proc(name, argv, self.tmp / f"{name}.log", stdin=stdin)
        self.procs.append(p)
        return p

    def phase(self, per_agent: int, interval_s: float) -> dict:
        for p in self.senders:
            p.send(f"RUN {per_agent} {interval_s}")
        merged: dict = {"capture": {}, "ack": {}, "rtt_ms": {}, "failures": 0}
        for p in self.senders:
            r = json.loads(p.wait_line("RESULT", 900)[len("RESULT "):])
            for k in ("capture", "ack", "rtt_ms"):
                merged[k].update(r[k])
            merged["failures"] += r["failures"]
        return merged

    def detections(self, n: int, timeout: float) -> list[int]:
        """t_ns of the detection index rows, once ``n`` (or more) are there."""
        db = self.store / "detections.sqlite"
        t_end = time.monotonic() + timeout
        rows: list[int] = []
        while time.monotonic() < t_end:
            if db.exists():
                try:
                    with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as con:
                        rows = sorted(r[0] for r in con.execute("SELECT t_ns FROM detection"))
                except sqlite3.Error:
                    rows = []
                if len(rows) >= n:
                    return rows
            time.sleep(0.5)
        raise RuntimeError(f"only {len(rows)} of {n} detections within {timeout:g} s")

    def close(self) -> None:
        for p in self.senders:
            if p.popen.poll() is None:
                try:
                    p.send("QUIT")
                except OSError:
                    pass
        for p in reversed(self.procs):
            p.stop(60)


def summarise(r: dict) -> dict:
    ids = list(r["capture"])
    lat = [(r["ack"][k] - r["capture"][k]) / 1e6 for k in ids]
    acks = sorted(r["ack"][k] for k in ids)
    first_cap = min(r["capture"][k] for k in ids)
    sustained = (len(acks) - 1) / ((acks[-1] - acks[0]) / 1e9) if len(acks) > 1 else float("nan")
    return {"n": len(ids), "lat": lat, "rtt": list(r["rtt_ms"].values()), "sustained": sustained,
            "wall": len(ids) / ((acks[-1] - first_cap) / 1e9), "failures": r["failures"],
            "first_cap": first_cap, "acks": acks}


# --------------------------------------------------------------------------- detection in process


def detect_in_process(jpeg: bytes, meta: dict, reps: int) -> tuple[float, float, int]:
    """(median detect s, median Pillow decode s, defects found) on ``jpeg``."""
    import io

    import numpy as np
    from PIL import Image

    from rcu import detect as D
    from skynet.mission import load_mission
    from skynet.site import Site

    site = Site.from_mission(load_mission(B.MISSION))
    pose = D.CameraPose(tuple(meta["cam_pos_enu_m"]), tuple(meta["cam_quat_xyzw"]), tuple(meta["intrinsics"]),
                        meta["width"], meta["height"])
    td, tc, n = [], [], 0
    for _ in range(reps):
        t0 = time.perf_counter()
        np.asarray(Image.open(io.BytesIO(jpeg)).convert("L"))
        tc.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        n = len(D.detect(jpeg, pose, site))
        td.append(time.perf_counter() - t0)
    return statistics.median(td), statistics.median(tc), n


# --------------------------------------------------------------------------- main


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--photos", type=int, default=30, help="photos per phase, over all agents")
    ap.add_argument("--size", choices=sorted(B.SIZES), default="12mp")
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--rate", type=float, default=4.0, help="paced phase: photos/s over all agents")
    ap.add_argument("--detect-photos", type=int, default=6, help="photos for the detection-on run (0: skip)")
    ap.add_argument("--quality", type=int, default=97, help="JPEG quality of the rendered photo")
    ap.add_argument("--keep", action="store_true", help="keep the run directory (stores, logs, configs)")
    # internal modes
    ap.add_argument("--tcp-sink", nargs=2, metavar=("PORT", "DIR"), help=argparse.SUPPRESS)
    ap.add_argument("--sender", action="store_true", help=argparse.SUPPRESS)
    for opt in ("--gateway", "--jpeg", "--meta", "--mission", "--queue"):
        ap.add_argument(opt, default="", help=argparse.SUPPRESS)
    ap.add_argument("--uav", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.tcp_sink:
        tcp_sink(int(a.tcp_sink[0]), a.tcp_sink[1])
        return 0
    if a.sender:
        asyncio.run(sender(a))
        return 0
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="photopath-"))
    try:
        return bench(a, tmp)
    finally:
        if a.keep:
            print(f"run directory: {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


def bench(a: argparse.Namespace, tmp: pathlib.Path) -> int:

    t_start = time.monotonic()
    load0 = os.getloadavg()[0]
    jpeg, meta = B.make_jpeg(a.size, a.quality)
    jpeg_p = B.CACHE / f"photo-{meta['width']}x{meta['height']}-q{a.quality}.jpg"
    meta_p = jpeg_p.with_suffix(".json")
    payload = B.make_photo(jpeg, meta, 1, 1, meta["mission"]).encode()
    mb = len(payload) / 1e6
    per_agent = max(1, a.photos // a.agents)
    n = per_agent * a.agents
    print(f"photo: {meta['width']}x{meta['height']} sitl.camera render, JPEG q{a.quality}: "
          f"{len(jpeg) / 1e6:.2f} MB (Photo message {mb:.2f} MB); {n} photos per phase from {a.agents} agents")
    print(f"load average before: {load0:.2f} on {os.cpu_count()} CPUs (shared machine: noisy numbers)")

    t_det, t_dec, n_def = detect_in_process(jpeg, meta, 2)
    floor = tcp_floor(payload, n, tmp)
    rows = []
    for name, key in (("TCP raw, streaming", "stream"), ("TCP raw, ack per photo", "ack"),
                      ("TCP raw, ack after fsync", "fsync")):
        f = floor[key]
        rows.append((name, n, n / f["elapsed_s"], f["lat_ms"], []))
    base_rate = n / floor["ack"]["elapsed_s"]
    base_p50 = B.pct(floor["ack"]["lat_ms"], 50)

    sys_off = System(tmp, jpeg_p, meta_p, meta, a.agents, detect=False, tag="detect-off")
    try:
        burst = summarise(sys_off.phase(per_agent, 0.0))
        paced = summarise(sys_off.phase(per_agent, a.agents / a.rate))
    finally:
        sys_off.close()
    rows.append(("mesh burst, detect off", n, burst["sustained"], burst["lat"], burst["rtt"]))
    rows.append((f"mesh paced {a.rate:g}/s, detect off", n, paced["wall"], paced["lat"], paced["rtt"]))

    det_rows = []
    if a.detect_photos > 0:
        dpa = max(1, a.detect_photos // a.agents)
        sys_on = System(tmp, jpeg_p, meta_p, meta, a.agents, detect=True, tag="detect-on")
        try:
            r = summarise(sys_on.phase(dpa, 0.0))
            # the warm-up photos count too: one per agent
            t_rows = sys_on.detections(dpa * a.agents + a.agents, 60 + 20 * dpa * a.agents)
        finally:
            sys_on.close()
        rows.append(("mesh burst, detect on", r["n"], r["sustained"], r["lat"], r["rtt"]))
        after = [t for t in t_rows if t >= r["first_cap"]]
        gaps = [(b - c) / 1e9 for c, b in zip(after, after[1:])]
        done_s = (max(t_rows) - r["first_cap"]) / 1e9
        det_rows = [("daemon, per image while backlogged", statistics.median(gaps) if gaps else float("nan")),
                    ("daemon, first capture to last detection", done_s)]

    print(f"wall time {time.monotonic() - t_start:.0f} s; load average after: {os.getloadavg()[0]:.2f}")
    print("latency = capture (enqueue, after the agent's fsync) to stored (PhotoAck received, after the RCU's "
          "fsync); TCP rows: send to ack; request = Forwarder send to ack")
    print(f"ratios against 'TCP raw, ack per photo' of this run ({base_rate:.1f} photos/s, p50 {base_p50:.1f} ms)")
    print()
    hdr = (f"{'setup':<28} {'n':>4} {'photos/s':>9} {'MB/s':>7} {'lat p50':>8} {'lat p99':>8} "
           f"{'req p50':>8} {'req p99':>8} {'rate/TCP':>8} {'p50/TCP':>8}")
    print(hdr)
    print("-" * len(hdr))
    for name, cnt, rate, lat, rtt in rows:
        p50 = B.pct(lat, 50)
        print(f"{name:<28} {cnt:>4} {rate:>9.2f} {rate * mb:>7.1f} {p50:>8.1f} {B.pct(lat, 99):>8.1f} "
              f"{B.pct(rtt, 50):>8.1f} {B.pct(rtt, 99):>8.1f} {rate / base_rate:>8.2f} {p50 / base_p50:>8.1f}")
    print("(ms; 'mesh burst' photos/s is sustained: ack rate from the first to the last ack; its latency "
          "includes waiting in the agent's queue)")
    print()
    print(f"detection at {meta['width']}x{meta['height']}: in process {t_det:.2f} s per image "
          f"({t_det / t_dec:.1f}x a Pillow decode of {t_dec:.2f} s; {n_def} defects)")
    for name, v in det_rows:
        print(f"  {name}: {v:.2f} s")
    print()
    req = paced["rtt"]
    print("thesis 7.3.1: average transmission delay 71 ms (sd 45 ms, 4G); worst case 4 frames/s with detection")
    print(f"  ours (loopback, no 4G emulation): request send->stored at {a.rate:g}/s paced: "
          f"mean {statistics.mean(req):.0f} ms, p50 {B.pct(req, 50):.0f} ms; "
          f"intake sustained {burst['sustained']:.1f} photos/s; detection alone "
          f"{1 / t_det:.2f} images/s per core")
    print("note: shared 2-core machine; gateway, RCU and 3 agents compete for the same cores.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
