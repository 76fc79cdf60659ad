"""The plan service: the mission the RCU serves, its plan, the plan queryable.

:func:`prepare_mission` loads the mission (its id and the site geometry for
detection) and keeps a copy in the store. :class:`PlanService` makes the
plan once at start: read from a plan file, or reused from ``STORE/plan.json``
when it was planned from the same mission file (its SHA-256 is kept in
``STORE/plan.mission.sha256``, so a restart does not re-plan under flying
agents), or computed by ``plan_mission`` in a daemon thread (CPU-bound). The
queryable ``skynet/{site}/plan/{mission}`` answers ``Plan.to_json()``; a
query that arrives before the plan is ready waits up to ``plan_wait_s``; a
failed planning is an error reply, and the daemon keeps taking photos.
A query's payload (a plan query needs none) is logged cut to
PLAN_QUERY_LOG_BYTES, with its length.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hashlib
import logging
import pathlib
import threading
import time
from collections.abc import Callable
from typing import Any

from skynet import keys
from skynet.fsio import atomic_write
from skynet.mcaplog import LogLevel
from skynet.mission import Mission, load_mission
from skynet.plan import Plan
from skynet.site import Site

from .config import RcuConfig
from .journal import Journal
from .scene_log import log_plan_scene
from .planning.pipeline import plan_mission

log = logging.getLogger("rcu")

#: the store's copy of the mission file, its plan, and the digest of the mission that plan came from
MISSION_NAME = "mission.toml"
PLAN_NAME = "plan.json"
PLAN_MISSION_DIGEST_NAME = "plan.mission.sha256"
#: a plan query's payload (normally none) is logged cut to this many bytes: a peer cannot grow the log
PLAN_QUERY_LOG_BYTES = 256


class RcuError(RuntimeError):
    """The daemon cannot start (no mission and no plan, unreadable plan file...)."""


@dataclasses.dataclass(frozen=True, slots=True)
class MissionSetup:
    """What the daemon serves: the mission (None when only a plan file is
    given), its id, and the site geometry (None without a mission)."""

    mission: Mission | None
    mission_id: str
    site: Site | None


def prepare_mission(cfg: RcuConfig, store_dir: pathlib.Path) -> MissionSetup:
    """Load the mission and copy it to the store; without a mission file use
    the store's copy. Raises RcuError (and MissionError for a bad file)."""
    stored = store_dir / MISSION_NAME
    src = cfg.mission_file
    if src is None and stored.exists():
        src = stored
    mission = None
    site = None
    mission_id = cfg.mission
    if src is not None:
        mission = load_mission(src)
        if pathlib.Path(src).resolve() != stored.resolve():
            atomic_write(stored, pathlib.Path(src).read_bytes())
        if not mission_id:
            mission_id = mission.id
        site = Site.from_mission(mission)
    elif cfg.plan_file is None:
        raise RcuError("neither a mission file nor a plan file: give --mission or --plan "
                       "(or mission_file / plan_file in the config)")
    if cfg.plan_file is not None and not mission_id:
        mission_id = Plan.from_json(pathlib.Path(cfg.plan_file).read_text()).mission_id
    keys.plan(cfg.site, mission_id)  # a mission id that is not a key chunk fails here
    if site is None and cfg.detect.enabled:
        log.warning("no mission file: the site geometry is unknown, detection is off")
    return MissionSetup(mission, mission_id, site)


async def in_daemon_thread(fn: Callable[..., Any], *args: Any) -> Any:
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


class PlanService:
    """Makes the plan (:meth:`make`, a task) and answers plan queries (:meth:`on_query`)."""

    def __init__(self, cfg: RcuConfig, store_dir: pathlib.Path, setup: MissionSetup, journal: Journal) -> None:
        self.cfg = cfg
        self.store_dir = store_dir
        self.mission = setup.mission
        self.mission_id = setup.mission_id
        self.journal = journal
        self.key = keys.plan(cfg.site, setup.mission_id)
        self.plan_json: asyncio.Future[bytes] = asyncio.get_running_loop().create_future()

    async def make(self) -> None:
        """Make the plan and write ``STORE/plan.json``; a failure is kept for the queries."""
        cfg = self.cfg
        out = self.store_dir / PLAN_NAME
        try:
            if cfg.plan_file is not None:
                text = await asyncio.to_thread(pathlib.Path(cfg.plan_file).read_text)
                Plan.from_json(text)  # a broken plan file fails here, not at the agents
                how = f"from {cfg.plan_file}"
            elif out.exists() and self._stored_plan_matches():
                text = await asyncio.to_thread(out.read_text)
                how = f"reused from {out}"
            else:
                self.journal.log(LogLevel.INFO, f"planning {self.mission_id} ...")
                plan = await in_daemon_thread(plan_mission, self.mission)
                text = plan.to_json()
                how = (f"planned in {plan.elapsed_s:.1f} s, feasible={plan.feasible}, "
                       f"{plan.duration_s:.0f} s of flight")
            data = text.encode()
            if not (out.exists() and out.read_bytes() == data):
                await asyncio.to_thread(atomic_write, out, data)
            if self.mission is not None:
                await asyncio.to_thread(atomic_write, self.store_dir / PLAN_MISSION_DIGEST_NAME,
                                        self._mission_digest().encode())
            self.plan_json.set_result(data)
            if self.journal.mcap is not None:
                log_plan_scene(self.journal.mcap, self.mission, Plan.from_json(text))
            self.journal.log(LogLevel.INFO, f"plan {self.mission_id}: {how} ({len(data)} bytes)")
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # served as an error reply; intake keeps running
            self.plan_json.set_exception(RcuError(f"planning failed: {type(exc).__name__}: {exc}"))
            self.plan_json.exception()  # mark retrieved
            self.journal.log(LogLevel.ERROR, f"plan {self.mission_id}: {type(exc).__name__}: {exc}")

    def _mission_digest(self) -> str:
        return hashlib.sha256((self.store_dir / MISSION_NAME).read_bytes()).hexdigest()

    def _stored_plan_matches(self) -> bool:
        """A stored plan is reused only when it was planned from this mission file."""
        tag = self.store_dir / PLAN_MISSION_DIGEST_NAME
        try:
            return self.mission is not None and tag.read_text().strip() == self._mission_digest()
        except OSError:
            return False

    async def on_query(self, key: str, payload: bytes | None) -> bytes:
        """The plan's JSON, once made (a query waits up to ``plan_wait_s``)."""
        self.journal.n.plan_queries += 1
        query = payload or b""
        if query:  # a plan query carries no payload: an empty one is only counted, never logged empty
            self.journal.raw(key, query[:PLAN_QUERY_LOG_BYTES], time.time_ns())
        self.journal.event(f"{key}/query", {"bytes": len(query)})
        if len(query) > PLAN_QUERY_LOG_BYTES:
            self.journal.log(LogLevel.WARNING, f"{key}: a plan query carries no payload, this one "
                                               f"{len(query)} bytes: logged its first {PLAN_QUERY_LOG_BYTES}")
        try:
            data = await asyncio.wait_for(asyncio.shield(self.plan_json), self.cfg.plan_wait_s)
        except TimeoutError:
            raise RcuError(f"plan {self.mission_id} not ready yet; retry") from None
        self.journal.event(f"{key}/reply", {"bytes": len(data)})
        return data
