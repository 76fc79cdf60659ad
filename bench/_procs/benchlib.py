"""Helpers shared by bench/photo_path.py and bench/agent_load.py.

Child processes with line-synchronised start-up, free ports, a realistic
12 MP JPEG (rendered once by sitl.camera and cached), Photo messages built
around it, percentiles and /proc sampling. Not a library: bench glue.
"""

from __future__ import annotations

import io
import json
import math
import os
import pathlib
import queue
import subprocess
import sys
import threading
import time

from skynet.ports import free_ports  # noqa: F401  (B.free_ports in the benchmarks)

ROOT = pathlib.Path(__file__).resolve().parents[2]
MISSION = ROOT / "deploy" / "missions" / "bridge-ch6.toml"
CACHE = pathlib.Path(os.environ.get("SKYNET_BENCH_CACHE", "/tmp/skynet-bench-cache"))


def pct(xs, q: float) -> float:
    if not xs:
        return float("nan")
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))]


def toml_text(d: dict) -> str:
    from loopback.toml_writer import toml_text as t

    return t(d)


class Proc:
    """A child process whose stdout lines are read by a thread (never blocks
    the caller); stderr goes to ``log``."""

    def __init__(self, name: str, argv: list[str], log: pathlib.Path, stdin: bool = False) -> None:
        self.name = name
        self.log = log
        self._err = open(log, "wb")
        self.popen = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self._err, text=True,
                                      stdin=subprocess.PIPE if stdin else subprocess.DEVNULL, cwd=ROOT)
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put("")  # EOF marker

    def wait_line(self, prefix: str, timeout: float) -> str:
        t_end = time.monotonic() + timeout
        while True:
            left = t_end - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"{self.name}: no {prefix!r} within {timeout:g} s; see {self.log}")
            try:
                line = self.lines.get(timeout=min(left, 1.0))
            except queue.Empty:
                continue
            if line == "" and self.popen.poll() is not None:
                self._err.flush()
                tail = "\n  ".join(self.log.read_text(errors="replace").splitlines()[-15:])
                raise RuntimeError(f"{self.name} exited ({self.popen.returncode}); {self.log}:\n  {tail}")
            if line.startswith(prefix):
                return line

    def send(self, line: str) -> None:
        assert self.popen.stdin is not None
        self.popen.stdin.write(line + "\n")
        self.popen.stdin.flush()

    def stop(self, timeout: float = 30.0) -> int | None:
        if self.popen.poll() is None:
            self.popen.terminate()
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(10)
        self._err.close()
        return self.popen.returncode


def skynet(*args: str) -> list[str]:
    return [sys.executable, "-m", "skynet", *args]


# --------------------------------------------------------------------------- the photo


SIZES = {"12mp": (4000, 3000), "demo": None}  # None: sitl.camera's demo resolution


def make_jpeg(size: str, quality: int) -> tuple[bytes, dict]:
    """A JPEG rendered by sitl.camera (the mission's synthetic concrete with
    seeded defects, head-on at the stand-off d_f, eq. 4.2) and its camera
    pose; cached in CACHE. Returns (jpeg, meta)."""
    from sitl.camera import DEMO_RESOLUTION

    w, h = SIZES[size] or DEMO_RESOLUTION
    jpg = CACHE / f"photo-{w}x{h}-q{quality}.jpg"
    meta_p = jpg.with_suffix(".json")
    if jpg.exists() and meta_p.exists():
        return jpg.read_bytes(), json.loads(meta_p.read_text())
    import numpy as np
    from PIL import Image

    from rcu.planning.assessment import camera_geometry
    from skynet.mission import load_mission
    from skynet.site import inspection_surfaces
    from skynet.pinhole import camera_rotation_enu, matrix_to_quat_xyzw
    from sitl.camera import CameraModel, SiteCamera
    from sitl.world import World

    mission = load_mission(MISSION)
    geo = camera_geometry(mission.camera)
    world = World.from_mission(mission, seed=1)
    sf = inspection_surfaces(mission.inspection)[0]
    poly, n = np.array(sf.polygon), np.array(sf.normal)
    c = poly.mean(axis=0)
    pos = np.array([c[0], c[1], poly[:, 2].min() + 0.6]) + geo.d_f_m * n
    rot = camera_rotation_enu(math.atan2(-n[1], -n[0]), 0.0)
    model = CameraModel.from_mission(mission).scaled(w, h)
    img = SiteCamera(world, "/unused", model).render(pos, rot, np.random.default_rng(0))
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, "JPEG", quality=quality)
    meta = {"width": w, "height": h, "cam_pos_enu_m": [float(x) for x in pos],
            "cam_quat_xyzw": [float(x) for x in matrix_to_quat_xyzw(rot)],
            "intrinsics": [float(x) for x in model.intrinsics], "site": mission.site.name,
            "mission": mission.id}
    CACHE.mkdir(parents=True, exist_ok=True)
    jpg.write_bytes(buf.getvalue())
    meta_p.write_text(json.dumps(meta))
    return buf.getvalue(), meta


def unique_jpeg(jpeg: bytes, tag: str) -> bytes:
    """``jpeg`` with a COM segment holding ``tag`` after SOI: the same image,
    different bytes. The RCU's store is content-addressed and skips writing
    (and fsyncing) content it already holds, so every photo must differ."""
    body = tag.encode()[:60000]
    return jpeg[:2] + b"\xff\xfe" + (len(body) + 2).to_bytes(2, "big") + body + jpeg[2:]


def make_photo(jpeg: bytes, meta: dict, uav_id: int, seq: int, mission: str):
    """A Photo message carrying ``jpeg`` made unique (unique_jpeg); capture
    time is now (UTC ns)."""
    from skynet.messages import Photo

    t = time.time_ns()
    jpeg = unique_jpeg(jpeg, f"{mission}/{uav_id}/{seq}/{t}")
    pos = tuple(meta["cam_pos_enu_m"])
    return Photo(sender=f"uav{uav_id}", seq=seq, t_ns=t, uav_id=uav_id, photo_seq=seq,
                 photo_id=f"{mission}/{uav_id}/{seq}", mission_id=mission, capture_t_ns=t,
                 lat_deg=45.0, lon_deg=7.6, alt_amsl_m=300.0, pos_enu_m=pos, att_rpy_rad=(0.0, 0.0, 0.0),
                 cam_pos_enu_m=pos, cam_quat_xyzw=tuple(meta["cam_quat_xyzw"]),
                 intrinsics=tuple(meta["intrinsics"]), width=meta["width"], height=meta["height"],
                 jpeg=jpeg)


# --------------------------------------------------------------------------- /proc


def _stat_cpu_s(stat: str) -> float:
    """utime + stime (s) of a /proc/.../stat line."""
    fields = stat[stat.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def proc_cpu_s(pid: int) -> float:
    """utime + stime of ``pid`` (s)."""
    return _stat_cpu_s(pathlib.Path(f"/proc/{pid}/stat").read_text())


def proc_threads(pid: int) -> dict[int, tuple[str, float, int]]:
    """Per thread of ``pid``: (name, utime + stime s, context switches voluntary and not). The name is
    the kernel's (Zenoh's runtime threads name themselves, e.g. ``rx-0``; Python's threads show as
    ``python``), ``main`` for the process's first thread. A thread that ended while read is left out."""
    out = {}
    for task in pathlib.Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
            status = (task / "status").read_text()
        except OSError:
            continue
        switches = sum(int(line.split()[1]) for line in status.splitlines() if "ctxt_switches:" in line)
        tid = int(task.name)
        name = "main" if tid == pid else stat[stat.index("(") + 1:stat.rindex(")")]
        out[tid] = (name, _stat_cpu_s(stat), switches)
    return out


def proc_mem_mb(pid: int, *fields: str) -> tuple[float, ...]:
    """Memory figures of /proc/PID/status in MB, one read for all (e.g. VmRSS, and RssAnon: its
    anonymous, private part); nan for a field the kernel does not report."""
    found = {}
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        name, _, rest = line.partition(":")
        if name in fields:
            found[name] = int(rest.split()[0]) / 1024
    return tuple(found.get(f, float("nan")) for f in fields)


class Sampler:
    """CPU (by thread too) and RSS of processes ({key: pid}) over a window: created at its start,
    :meth:`sample` for the memory meanwhile, :meth:`finish` at its end."""

    def __init__(self, pids: dict[int, int]) -> None:
        self.pids = pids
        self.t0 = time.monotonic()
        self.cpu0 = {u: proc_cpu_s(p) for u, p in pids.items()}
        self.threads0 = {u: proc_threads(p) for u, p in pids.items()}
        self.rss: dict[int, list[float]] = {u: [] for u in pids}
        self.anon: dict[int, list[float]] = {u: [] for u in pids}

    def sample(self) -> None:
        for u, p in self.pids.items():
            rss, anon = proc_mem_mb(p, "VmRSS", "RssAnon")
            self.rss[u].append(rss)
            self.anon[u].append(anon)

    def finish(self) -> dict[int, dict]:
        dt = time.monotonic() - self.t0
        self.sample()
        return {u: {"cpu_pct": (proc_cpu_s(p) - self.cpu0[u]) / dt * 100,
                    "rss_mean": sum(self.rss[u]) / len(self.rss[u]), "rss_max": max(self.rss[u]),
                    "anon_mean": sum(self.anon[u]) / len(self.anon[u]),
                    "threads": self._threads(u, dt), "t0": self.t0, "t1": self.t0 + dt} for u, p in self.pids.items()}

    def _threads(self, u: int, dt: float) -> dict[str, tuple[float, float]]:
        """CPU % and context switches/s over the window by thread name (threads alive at both ends),
        busiest first."""
        before, after = self.threads0[u], proc_threads(self.pids[u])
        by: dict[str, list[float]] = {}
        for tid, (name, cpu_s, switches) in after.items():
            if tid in before:
                acc = by.setdefault(name, [0.0, 0.0])
                acc[0] += (cpu_s - before[tid][1]) / dt * 100
                acc[1] += (switches - before[tid][2]) / dt
        return {n: (c, w) for n, (c, w) in sorted(by.items(), key=lambda kv: -kv[1][0])}
