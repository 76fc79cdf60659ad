"""The RCU daemon: plan service, photo intake, defect detection (``skynet rcu``).

Wiring only; the work is in rcu.planning (the plan), rcu.intake (the photo
store) and rcu.detect (defects). One ``asyncio.TaskGroup`` holds the
components (STYLE 6):

* **Mesh**: a client session to the site gateway (as over 4G). A client
  cannot open while the router is unreachable, so opening is retried every
  ``mesh_retry_s`` until it works or the daemon is stopped.
* **Plan service**: queryable ``skynet/{site}/plan/{mission}`` answering
  ``Plan.to_json()``. The plan is computed at start by ``plan_mission`` in a
  worker thread (CPU-bound), or read from a plan file, or reused from
  ``STORE/plan.json`` when the store's ``mission.toml`` is the same mission
  file (a restart does not re-plan under flying agents). A query that
  arrives before the plan is ready waits up to ``plan_wait_s``.
* **Photo intake**: queryable ``skynet/{site}/uav/*/photo/*``. The payload
  is decoded (a bad one gets an error reply naming the field, counted);
  the photo is stored by the PhotoStore on the one intake thread (blocking
  I/O and fsync off the event loop); the PhotoAck is the reply, sent only
  after the store returned, i.e. after fsync.
* **Detection**: one detection thread takes stored photos in arrival order
  from a bounded in-memory queue. When the queue is full a photo is only
  left pending in the store; photos stored but not yet detected (overflow,
  or a previous run stopped before it got to them) are picked up from the
  store when the queue runs dry, and at start. Each result is indexed in
  ``STORE/detections.sqlite``, published as a Detection on
  ``skynet/{site}/rcu/detection/{uav}/{seq}``, and the merged defects
  (rcu.detect.merge across overlapping photos) are written to
  ``STORE/defects.json``.
* **Link monitor**: a skynet.linkmon.LinkMonitor named "rcu" answers the
  gateway's probes and probes every UAV whose liveliness token is up, so
  the gateway's log holds the UAV-RCU delays (Fig. 4.10).
* **Log**: ``rcu.mcap`` (in ``log_dir``, default the store): every request
  received and every photo reply as raw channels on the request's key
  (replies on ``{key}/reply``). A photo request is logged without its JPEG
  unless ``log_photo_jpeg`` (the JPEG is in the store), a malformed one cut
  to 64 KiB; a plan reply is a ``{key}/reply`` event with its size (the
  plan is plan.json). Also Detection messages, the link monitor's reports
  and foxglove.Log lines. A previous run's ``rcu.mcap`` is renamed
  ``rcu-{time}.mcap``, not overwritten.

Readiness: the liveliness token ``skynet/{site}/alive/rcu/0``, "rcu ready"
on stdout once the queryables are declared, and READY/WATCHDOG/STOPPING to
systemd. The declarations reach the gateway a moment later: a query sent
right after "rcu ready" may find no queryable (agents retry); a client that
sees the token through the gateway also finds the queryables, declared
before it on the same link. The detection loop and the link monitor are
supervised: a crash is logged and the component restarted. SIGTERM/SIGINT: stop intake (undeclare the queryables), drain the
detection backlog for at most ``drain_timeout_s`` (what is left stays
pending in the store), write defects.json, flush the MCAP, close the mesh.
A second signal exits at once.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import dataclasses
import hashlib
import json
import logging
import pathlib
import sqlite3
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from skynet import keys, messages
from skynet.fsio import atomic_write
from skynet.lifecycle import install_shutdown
from skynet.mcaplog import LogLevel, McapLog
from skynet.mesh import Mesh, MeshOpenError, QoS
from skynet.sdnotify import Notifier

from .config import RcuConfig

log = logging.getLogger("rcu")

SENDER = "rcu"


class RcuError(RuntimeError):
    """The daemon cannot start (no mission and no plan, unreadable plan file...)."""


async def _in_daemon_thread(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` in a daemon thread: planning is CPU-bound and cannot be
    interrupted, and a stop must not wait for it (a pool thread is joined at exit)."""
    loop = asyncio.get_running_loop()
    fut: asyncio.Future[Any] = loop.create_future()

    def done(ok: bool, value: Any) -> None:
        if not fut.done():
            fut.set_result(value) if ok else fut.set_exception(value)

    def work() -> None:
        try:
            r = fn(*args)
        except BaseException as exc:  # handed to the loop
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(done, False, exc)
        else:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(done, True, r)

    threading.Thread(target=work, name="rcu-plan", daemon=True).start()
    return await fut


# --------------------------------------------------------------------------- detection index


class DetectionIndex:
    """``detections.sqlite`` in the store: one row per detected photo with
    its defects (JSON list of {kind, bbox_px, pos_enu_m, size_m, score,
    partial, view_cos}; rows written before view_cos was kept read as 1.0,
    a head-on view). Used from the detection thread only (and at start)."""

    def __init__(self, path: pathlib.Path) -> None:
        self.path = path
        self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(
            "CREATE TABLE IF NOT EXISTS detection (photo_id TEXT PRIMARY KEY, uav_id INTEGER, "
            "photo_seq INTEGER, t_ns INTEGER, n INTEGER, defects TEXT, error TEXT)")
        self._lock = threading.Lock()

    def done(self) -> set[str]:
        with self._lock:
            return {r[0] for r in self._db.execute("SELECT photo_id FROM detection")}

    def add(self, photo_id: str, uav_id: int, photo_seq: int, found: list[Any], error: str = "") -> None:
        rows = [{"kind": f.defect.kind, "bbox_px": list(f.defect.bbox_px),
                 "pos_enu_m": list(f.defect.pos_enu_m), "size_m": f.defect.size_m,
                 "score": f.defect.score, "partial": f.partial, "view_cos": f.view_cos} for f in found]
        with self._lock:
            self._db.execute("INSERT OR REPLACE INTO detection VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (photo_id, uav_id, photo_seq, time.time_ns(), len(rows), json.dumps(rows), error))

    def found(self) -> list[Any]:
        """Every indexed detection as rcu.detect.Found, in insertion order."""
        from rcu.detect import Found

        out = []
        with self._lock:
            rows = list(self._db.execute("SELECT photo_id, defects FROM detection ORDER BY rowid"))
        for pid, text in rows:
            for d in json.loads(text):
                out.append(Found(pid, messages.Defect(
                    kind=d["kind"], bbox_px=tuple(d["bbox_px"]), pos_enu_m=tuple(d["pos_enu_m"]),
                    size_m=float(d["size_m"]), score=float(d["score"])), bool(d["partial"]),
                    float(d.get("view_cos", 1.0))))
        return out

    def close(self) -> None:
        with self._lock:
            self._db.close()


def read_detections(store_dir: pathlib.Path) -> list[Any]:
    """The indexed detections of a store (rcu.detect.Found), [] without an index."""
    path = pathlib.Path(store_dir) / "detections.sqlite"
    if not path.exists():
        return []
    idx = DetectionIndex(path)
    try:
        return idx.found()
    finally:
        idx.close()


# --------------------------------------------------------------------------- the store


class Intake:
    """The RCU's use of rcu.intake.PhotoStore (blocking; called from the
    intake thread, and from the detection thread for ``record_detections``,
    which the store allows)."""

    def __init__(self, store_dir: pathlib.Path) -> None:
        from rcu.intake import PhotoStore

        self.store = PhotoStore(store_dir)

    def put(self, photo: messages.Photo) -> Any:
        """rcu.intake.StoreResult once the photo is durable (fsync, index committed)."""
        return self.store.put(photo)

    def ids(self) -> list[str]:
        return list(self.store.photo_ids())

    def load(self, photo_id: str) -> messages.Photo:
        return self.store.get(photo_id)

    def record_detections(self, photo_id: str, defects: list[messages.Defect]) -> None:
        self.store.record_detections(photo_id, defects)

    def count(self) -> int:
        return int(self.store.count())

    def close(self) -> None:
        self.store.close()


# --------------------------------------------------------------------------- the daemon


@dataclasses.dataclass(slots=True)
class Counters:
    plan_queries: int = 0
    photo_queries: int = 0
    stored: int = 0
    duplicates: int = 0
    conflicts: int = 0
    bad_photos: int = 0
    store_errors: int = 0
    detected: int = 0
    detect_errors: int = 0
    defects: int = 0
    overflowed: int = 0


class Rcu:
    """The daemon. ``run()`` returns the exit code."""

    def __init__(self, cfg: RcuConfig) -> None:
        self.cfg = cfg
        self.site = cfg.site
        self.store_dir = pathlib.Path(cfg.store)
        self.stop = asyncio.Event()
        self.n = Counters()
        self.notifier = Notifier()
        self.mcap: McapLog | None = None
        self.mesh: Mesh | None = None
        self.mission: Any = None
        self.mission_id = cfg.mission
        self.plan_json: asyncio.Future[bytes] | None = None
        self.site_geom: Any = None
        self.intake: Intake | None = None
        self.index: DetectionIndex | None = None
        self._io = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="rcu-intake")
        self._det = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="rcu-detect")
        self._queue: asyncio.Queue[messages.Photo] | None = None
        self._queued: set[str] = set()
        self._rescan = True   # look for stored-but-undetected photos when the queue runs dry
        self._seq = 0

    # ------------------------------------------------------------------ helpers
    def _hdr(self) -> dict[str, Any]:
        self._seq += 1
        return dict(sender=SENDER, seq=self._seq, t_ns=time.time_ns())

    def _log(self, level: LogLevel, text: str) -> None:
        getattr(log, {LogLevel.ERROR: "error", LogLevel.WARNING: "warning"}.get(level, "info"))("%s", text)
        if self.mcap is not None:
            self.mcap.log(level, "rcu", text)

    async def _io_call(self, fn: Callable[..., Any], *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self._io, fn, *args)

    # ------------------------------------------------------------------ lifecycle
    async def run(self) -> int:
        install_shutdown(self.stop)
        cfg = self.cfg
        self.store_dir.mkdir(parents=True, exist_ok=True)
        if cfg.mcap:
            self.mcap = McapLog(self._mcap_path())
        try:
            self._prepare_mission()
            self.intake = await self._io_call(Intake, self.store_dir)
            self.index = DetectionIndex(self.store_dir / "detections.sqlite")
            self._queue = asyncio.Queue(cfg.detect.queue_max)
            self.plan_json = asyncio.get_running_loop().create_future()
            mesh = await self._open_mesh()
            if mesh is None:
                return 0  # stopped before the gateway was reachable
            self.mesh = mesh
            try:
                await self._serve(mesh)
            finally:
                await mesh.close()
        finally:
            await self._shutdown()
        return 0

    def _mcap_path(self) -> pathlib.Path:
        d = pathlib.Path(self.cfg.log_dir) if self.cfg.log_dir else self.store_dir
        d.mkdir(parents=True, exist_ok=True)
        p = d / "rcu.mcap"
        if p.exists():  # keep the previous run's log
            stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(p.stat().st_mtime))
            p.rename(d / f"rcu-{stamp}.mcap")
        return p

    def _prepare_mission(self) -> None:
        """Load the mission (for its id and the site geometry) and copy it to
        the store; without a mission file use the store's copy."""
        from skynet.mission import load_mission

        cfg = self.cfg
        stored = self.store_dir / "mission.toml"
        src = cfg.mission_file
        if src is None and stored.exists():
            src = stored
        if src is not None:
            self.mission = load_mission(src)
            if pathlib.Path(src).resolve() != stored.resolve():
                atomic_write(stored, pathlib.Path(src).read_bytes())
            if not self.mission_id:
                self.mission_id = self.mission.id
            from skynet.site import Site

            self.site_geom = Site.from_mission(self.mission)
        elif cfg.plan_file is None:
            raise RcuError("neither a mission file nor a plan file: give --mission or --plan "
                           "(or mission_file / plan_file in the config)")
        if cfg.plan_file is not None and not self.mission_id:
            from skynet.plan import Plan

            self.mission_id = Plan.from_json(pathlib.Path(cfg.plan_file).read_text()).mission_id
        keys.plan(self.site, self.mission_id)  # a mission id that is not a key chunk fails here
        if self.site_geom is None and cfg.detect.enabled:
            log.warning("no mission file: the site geometry is unknown, detection is off")

    async def _open_mesh(self) -> Mesh | None:
        while not self.stop.is_set():
            try:
                return await Mesh.connect(self.cfg.mesh)
            except MeshOpenError as exc:
                self._log(LogLevel.WARNING, f"gateway not reachable ({exc}); retrying in "
                                            f"{self.cfg.mesh_retry_s:g} s")
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self.stop.wait(), self.cfg.mesh_retry_s)
        return None

    async def _serve(self, mesh: Mesh) -> None:
        cfg = self.cfg
        plan_key = keys.plan(self.site, self.mission_id)
        async with asyncio.TaskGroup() as tg:
            planner = tg.create_task(self._make_plan(), name="plan")
            detector = tg.create_task(self._supervise("detection", self._detect_loop), name="detect")
            watchdog = tg.create_task(self._watchdog_loop(), name="watchdog")
            linkmon = self._start_linkmon(tg, mesh)
            q_plan = mesh.queryable(plan_key, self._on_plan)
            q_photo = mesh.queryable(keys.uav_photo_all(self.site), self._on_photo, max_pending=64)
            token = mesh.token(keys.alive(self.site, "rcu", 0))
            self._log(LogLevel.INFO, f"serving {plan_key} and {keys.uav_photo_all(self.site)}; "
                                     f"store {self.store_dir}")
            self.notifier.ready(f"rcu {self.site}/{self.mission_id}")
            print("rcu ready", flush=True)
            await self.stop.wait()
            self.notifier.stopping()
            self._log(LogLevel.INFO, "stopping: intake closed, draining detections")
            q_photo.close()
            q_plan.close()
            token.close()
            planner.cancel()
            watchdog.cancel()
            for t in linkmon:
                t.cancel()
            await self._drain(detector, cfg.drain_timeout_s)

    def _start_linkmon(self, tg: asyncio.TaskGroup, mesh: Mesh) -> list[asyncio.Task[Any]]:
        """skynet.linkmon.LinkMonitor as node "rcu": answers the gateway's probes
        and probes every UAV whose liveliness token is up (UAV-RCU links)."""
        lm = self.cfg.linkmon
        if not lm.enabled:
            return []
        from skynet.linkmon import LinkMonitor

        uavs: dict[str, int] = {}

        async def follow() -> None:
            async with mesh.liveliness(keys.alive_all(self.site, "uav")) as sub:
                async for ev in sub:
                    name = f"uav{ev.key.rsplit('/', 1)[-1]}"
                    uavs[name] = max(0, uavs.get(name, 0) + (1 if ev.alive else -1))

        mon = LinkMonitor(mesh, self.site, "rcu", lambda: sorted(n for n, c in uavs.items() if c > 0),
                          rate_hz=lm.rate_hz, timeout_s=lm.timeout_s, report_s=lm.report_s,
                          window_s=lm.window_s, mcap=self.mcap)
        return [tg.create_task(self._supervise("liveliness of the uavs", follow), name="linkmon-alive"),
                tg.create_task(self._supervise("link monitor", mon.run), name="linkmon")]

    async def _supervise(self, name: str, factory: Callable[[], Any], retry_s: float = 2.0) -> None:
        """Run ``await factory()``; a crash is logged and the component restarted
        after ``retry_s`` (STYLE 6: the daemon keeps serving photos and plans)."""
        while True:
            try:
                await factory()
                return
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # logged, then restarted by policy
                self._log(LogLevel.ERROR, f"{name} crashed ({type(exc).__name__}: {exc}); "
                                          f"restarting in {retry_s:g} s")
                self._rescan = True
                await asyncio.sleep(retry_s)

    async def _watchdog_loop(self) -> None:
        interval = Notifier.watchdog_interval_s() or 5.0
        while True:
            self.notifier.watchdog()
            self.notifier.status(f"photos {self.n.stored} stored, {self.n.duplicates} dup, "
                                 f"{self.n.bad_photos} bad; {self.n.detected} detected, "
                                 f"{self.n.defects} defects")
            await asyncio.sleep(interval)

    async def _shutdown(self) -> None:
        with contextlib.suppress(Exception):
            await self._write_defects()
        self._det.shutdown(wait=True, cancel_futures=True)
        if self.intake is not None:
            with contextlib.suppress(Exception):
                await self._io_call(self.intake.close)
        self._io.shutdown(wait=True)
        if self.index is not None:
            self.index.close()
        n = self.n
        text = (f"rcu stopped: plan queries {n.plan_queries}, photo queries {n.photo_queries}, "
                f"stored {n.stored}, duplicates {n.duplicates}, bad {n.bad_photos}, "
                f"store errors {n.store_errors}, detected {n.detected}, defects {n.defects}")
        self._log(LogLevel.INFO, text)
        if self.mcap is not None:
            self.mcap.event("/rcu/counters", dataclasses.asdict(n))
            self.mcap.close()
            self.mcap = None

    # ------------------------------------------------------------------ plan
    async def _make_plan(self) -> None:
        from skynet.plan import Plan

        cfg = self.cfg
        out = self.store_dir / "plan.json"
        fut = self.plan_json
        try:
            if cfg.plan_file is not None:
                text = await asyncio.to_thread(pathlib.Path(cfg.plan_file).read_text)
                Plan.from_json(text)  # a broken plan file fails here, not at the agents
                how = f"from {cfg.plan_file}"
            elif out.exists() and self._stored_plan_matches(out):
                text = await asyncio.to_thread(out.read_text)
                how = f"reused from {out}"
            else:
                from rcu.planning.pipeline import plan_mission

                self._log(LogLevel.INFO, f"planning {self.mission_id} ...")
                plan = await _in_daemon_thread(plan_mission, self.mission)
                text = plan.to_json()
                how = (f"planned in {plan.elapsed_s:.1f} s, feasible={plan.feasible}, "
                       f"{plan.duration_s:.0f} s of flight")
            data = text.encode()
            if not (out.exists() and out.read_bytes() == data):
                await asyncio.to_thread(atomic_write, out, data)
            if self.mission is not None:
                await asyncio.to_thread(atomic_write, self.store_dir / "plan.mission.sha256",
                                        self._mission_digest().encode())
            fut.set_result(data)
            self._log(LogLevel.INFO, f"plan {self.mission_id}: {how} ({len(data)} bytes)")
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # served as an error reply; intake keeps running
            fut.set_exception(RcuError(f"planning failed: {type(exc).__name__}: {exc}"))
            fut.exception()  # mark retrieved
            self._log(LogLevel.ERROR, f"plan {self.mission_id}: {type(exc).__name__}: {exc}")

    def _mission_digest(self) -> str:
        return hashlib.sha256((self.store_dir / "mission.toml").read_bytes()).hexdigest()

    def _stored_plan_matches(self, plan_path: pathlib.Path) -> bool:
        """A stored plan is reused only when it was planned from this mission file."""
        tag = self.store_dir / "plan.mission.sha256"
        try:
            return self.mission is not None and tag.read_text().strip() == self._mission_digest()
        except OSError:
            return False

    async def _on_plan(self, key: str, payload: bytes | None) -> bytes:
        self.n.plan_queries += 1
        t_ns = time.time_ns()
        if self.mcap is not None:
            self.mcap.raw(key, payload or b"", t_ns)
        try:
            data = await asyncio.wait_for(asyncio.shield(self.plan_json), self.cfg.plan_wait_s)
        except TimeoutError:
            raise RcuError(f"plan {self.mission_id} not ready yet; retry") from None
        if self.mcap is not None:
            self.mcap.event(f"{key}/reply", {"bytes": len(data)})
        return data

    # ------------------------------------------------------------------ photos
    async def _on_photo(self, key: str, payload: bytes | None) -> bytes:
        self.n.photo_queries += 1
        t_ns = time.time_ns()
        try:
            photo = self._decode_photo(key, payload)
        except ValueError as exc:
            self.n.bad_photos += 1
            self._log(LogLevel.WARNING, f"{key}: {exc}")
            if self.mcap is not None and payload:
                self.mcap.raw(key, payload[:65536], t_ns, schema="skynet.Photo")
            raise
        if self.mcap is not None:
            # the JPEG is in the store (and in the agent's log as an image): the request is
            # logged without it unless asked, so the log's queue never holds MBs per record
            logged = payload if self.cfg.log_photo_jpeg else dataclasses.replace(photo, jpeg=b"").encode()
            self.mcap.raw(key, logged, t_ns, schema="skynet.Photo")
        try:
            res = await self._io_call(self.intake.put, photo)
        except Exception as exc:
            self.n.store_errors += 1
            self._log(LogLevel.ERROR, f"{photo.photo_id}: not stored: {type(exc).__name__}: {exc}")
            ack = messages.PhotoAck(**self._hdr(), photo_id=photo.photo_id, stored=False,
                                    message=f"not stored: {type(exc).__name__}: {exc}"[:512])
        else:
            if res.conflict:
                self.n.conflicts += 1
                self._log(LogLevel.WARNING, f"{photo.photo_id}: {res.message}")
            if res.duplicate:
                self.n.duplicates += 1
            else:
                self.n.stored += 1
            ack = messages.PhotoAck(**self._hdr(), photo_id=photo.photo_id, stored=res.stored,
                                    duplicate=res.duplicate, sha256=res.sha256, message=res.message[:512])
            if not res.duplicate:  # a duplicate was queued when it first came (or is found pending at start)
                self._enqueue(photo)
        data = ack.encode()
        if self.mcap is not None:
            self.mcap.raw(f"{key}/reply", data, time.time_ns(), schema="skynet.PhotoAck")
        return data

    @staticmethod
    def _decode_photo(key: str, payload: bytes | None) -> messages.Photo:
        if not payload:
            raise ValueError("bad photo: the query carries no payload")
        try:
            photo = messages.Photo.decode(payload)
        except messages.WireError as exc:
            raise ValueError(f"bad photo: {exc}") from None
        try:
            k = keys.parse(key)
        except keys.KeyExprError:
            return photo
        if k.uav_id is not None and k.uav_id != photo.uav_id:
            raise ValueError(f"bad photo: uav_id {photo.uav_id} does not match the key's uav {k.uav_id}")
        return photo

    def _enqueue(self, photo: messages.Photo) -> None:
        if not self.cfg.detect.enabled or self.site_geom is None or photo.photo_id in self._queued:
            return
        try:
            self._queue.put_nowait(photo)
            self._queued.add(photo.photo_id)
        except asyncio.QueueFull:  # it is in the store: picked up when the queue runs dry
            self.n.overflowed += 1
            self._rescan = True

    # ------------------------------------------------------------------ detection
    async def _detect_loop(self) -> None:
        if not self.cfg.detect.enabled or self.site_geom is None:
            return
        while True:
            if self._queue.empty() and self._rescan:
                self._rescan = False
                await self._refill()
            photo = await self._queue.get()
            try:
                await self._detect_one(photo)
            finally:
                self._queued.discard(photo.photo_id)
                self._queue.task_done()

    async def _refill(self) -> None:
        """Queue stored photos that have no detection yet, in arrival order."""
        loop = asyncio.get_running_loop()
        ids = await self._io_call(self.intake.ids)
        done = await loop.run_in_executor(self._det, self.index.done)
        todo = [i for i in ids if i not in done and i not in self._queued]
        if todo:
            self._log(LogLevel.INFO, f"{len(todo)} stored photos without detection: queued")
        for pid in todo:
            if self._queue.full():
                self._rescan = True
                return
            try:
                photo = await self._io_call(self.intake.load, pid)
            except Exception as exc:
                self._log(LogLevel.ERROR, f"{pid}: cannot read back from the store: {exc}")
                continue
            self._queued.add(pid)
            self._queue.put_nowait(photo)

    async def _detect_one(self, photo: messages.Photo) -> None:
        loop = asyncio.get_running_loop()
        try:
            found = await loop.run_in_executor(self._det, self._detect_and_index, photo)
        except Exception as exc:  # a bad photo for detection must not stop the others
            self.n.detect_errors += 1
            self._log(LogLevel.WARNING, f"{photo.photo_id}: detection failed: {type(exc).__name__}: {exc}")
            with contextlib.suppress(Exception):
                await loop.run_in_executor(self._det, self.index.add, photo.photo_id, photo.uav_id,
                                           photo.photo_seq, [], f"{type(exc).__name__}: {exc}")
            return
        self.n.detected += 1
        self.n.defects += len(found)
        det = messages.Detection(**self._hdr(), photo_id=photo.photo_id, uav_id=photo.uav_id,
                                 photo_seq=photo.photo_seq, defects=tuple(f.defect for f in found[:1024]))
        data = det.encode()
        key = keys.detection(self.site, photo.uav_id, photo.photo_seq)
        if self.mcap is not None:
            self.mcap.raw(key, data, det.t_ns)
        try:
            self.mesh.put(key, data, QoS.CONTROL)
        except Exception as exc:  # the mesh is closing: the result is indexed anyway
            log.warning("detection of %s not published: %s", photo.photo_id, exc)
        if found:
            self._log(LogLevel.INFO, f"{photo.photo_id}: {len(found)} defects "
                                     + ", ".join(f.defect.kind for f in found))
            await self._write_defects()

    def _detect_and_index(self, photo: messages.Photo) -> list[Any]:
        from rcu.detect import detect_photo

        found = detect_photo(photo, self.site_geom)
        self.intake.record_detections(photo.photo_id, [f.defect for f in found])  # the store's index
        self.index.add(photo.photo_id, photo.uav_id, photo.photo_seq, found)     # ours: done, partial
        return found

    async def _write_defects(self) -> None:
        """STORE/defects.json: the merged defects so far (rcu.detect.merge)."""
        if self.index is None:
            return
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(self._det, self._write_defects_sync)

    def _write_defects_sync(self) -> None:
        from rcu.detect import merge

        found = self.index.found()
        merged = merge(found, link_m=self.cfg.detect.merge_link_m)
        doc = {"version": 1, "frame": "site ENU, m", "mission_id": self.mission_id,
               "detections": len(found),
               "defects": [{"kind": m.kind, "pos_enu_m": list(m.pos_enu_m), "size_m": m.size_m,
                            "score": m.score, "photo_ids": list(m.photo_ids)} for m in merged]}
        atomic_write(self.store_dir / "defects.json", json.dumps(doc, indent=1).encode())

    async def _drain(self, detector: asyncio.Task[Any], timeout_s: float) -> None:
        """Let the detection loop finish what is queued, at most ``timeout_s``;
        photos left over stay pending in the store for the next start."""
        if detector.done():
            return
        try:
            await asyncio.wait_for(self._queue.join(), timeout_s)
        except TimeoutError:
            self._log(LogLevel.WARNING, f"{self._queue.qsize()} photos still waiting for detection: "
                                        "left pending in the store")
        detector.cancel()


def main(cfg: RcuConfig) -> int:
    logging.basicConfig(level=getattr(logging, cfg.log_level.upper(), logging.INFO), stream=sys.stderr,
                        format="%(asctime)s rcu %(name)s %(levelname)s %(message)s")
    return asyncio.run(Rcu(cfg).run())
