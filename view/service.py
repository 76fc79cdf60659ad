"""The view node: a gcs-role session of the mesh that keeps the live
picture (view.picture), feeds the Foxglove live connection
(view.foxglove_live) and the web page (view.web), and sends operator
commands on the UAVs' cmd queryables, logging who commanded what.

Prints ``view ready URL foxglove ws://HOST:PORT`` once both servers listen
(URL carries ``?token=``, as Jupyter's does).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import pathlib
import sys
import time
from collections.abc import AsyncIterator
from typing import Any

from skynet import keys, mcaplogging, messages
from skynet.lifecycle import Lifecycle, install_shutdown
from skynet.mcaplog import LogLevel, McapLog
from skynet.mesh import Mesh, MeshError, QoS
from skynet.messages import CommandAction
from skynet.mission import Mission, load_mission
from skynet.plan import Plan
from skynet.supervision import backoff

from .access import Access, new_token
from .config import ViewConfig
from .foxglove_live import FoxgloveLive
from .picture import Picture
from .scene import site_scene, slot_position
from .web import WebPage

log = logging.getLogger("view")

#: Seconds a UAV has to acknowledge a command: the agent answers once its autopilot took it
#: (a mode change over MAVLink, well under a second; a loaded machine a few).
COMMAND_TIMEOUT_S = 10.0
#: Seconds between two asks for the plan while the RCU has none yet, and the wait of one ask.
PLAN_RETRY_S = 3.0
PLAN_TIMEOUT_S = 10.0
#: The view's liveliness id under alive/gcs/.
LIVELINESS_ID = "view"
COMMAND_TOPIC = "/view/commands"


class ViewNode:
    """One running view (see the module docstring)."""

    def __init__(self, cfg: ViewConfig) -> None:
        self.cfg = cfg
        self.mission: Mission | None = load_mission(cfg.mission) if cfg.mission else None
        self.site = cfg.site or (self.mission.site.name if self.mission else "")
        self.picture = Picture(self.mission.id if self.mission else "", time.monotonic())
        addr = cfg.listen_addr
        self.access = Access(cfg.token or new_token(), view_needs_token=not addr.loopback)
        self.plan: Plan | None = None
        self._scene_version = 0
        self._scene = site_scene(self.mission, None)
        self._seq = itertools.count(1)
        self.mesh: Mesh | None = None
        self.mcap: McapLog | None = None
        self.fox: FoxgloveLive | None = None
        self.web = WebPage(self.access, cfg.rate_hz, self.snapshot, self.scene, self.command)

    # ------------------------------------------------------------------ the page's sources
    def snapshot(self) -> dict[str, Any]:
        snap = self.picture.snapshot(time.monotonic())
        for row in snap["uavs"]:
            row["slot"] = slot_position(self.plan, row["id"], row.get("progress_s") or 0.0)
        snap["site"] = self.site
        return snap

    def scene(self) -> tuple[int, dict[str, Any]]:
        return self._scene_version, self._scene

    async def command(self, uav: int | None, action: CommandAction, client: str) -> list[dict[str, Any]]:
        """Send ``action`` to ``uav`` (None: every UAV seen); one reply dict per UAV, each logged."""
        targets = [uav] if uav is not None else sorted(self.picture.uavs)
        return list(await asyncio.gather(*(self._command_one(u, action, client) for u in targets)))

    async def _command_one(self, uid: int, action: CommandAction, client: str) -> dict[str, Any]:
        cmd = messages.Command(sender="gcs", seq=next(self._seq), t_ns=time.time_ns(), uav_id=uid,
                               action=action, mission_id=self.picture.mission_id)
        entry: dict[str, Any] = {"t_s": round(time.monotonic() - self.picture.t0, 2), "client": client,
                                 "uav": uid, "action": action.value}
        try:
            assert self.mesh is not None
            reply = messages.CommandReply.decode(await self.mesh.request(
                keys.uav_cmd(self.site, uid), cmd.encode(), timeout=COMMAND_TIMEOUT_S))
            entry.update(accepted=reply.accepted, result=reply.result, message=reply.message)
        except (MeshError, messages.WireError) as exc:
            entry.update(accepted=False, result=None, message=f"no reply: {exc}")
        text = (f"view: command from {client}: {action.value} uav{uid} -> "
                f"{'accepted' if entry['accepted'] else 'refused'}: {entry['message']}")
        print(text, file=sys.stderr, flush=True)
        if self.mcap is not None:
            self.mcap.log(LogLevel.INFO if entry["accepted"] else LogLevel.WARNING, "view", text)
            self.mcap.event(COMMAND_TOPIC, entry)
        self.picture.on_command(entry)
        return entry

    # ------------------------------------------------------------------ mesh inputs
    async def _samples(self, keyexpr: str, qos: QoS) -> AsyncIterator[Any]:
        assert self.mesh is not None
        async with self.mesh.subscribe(keyexpr, qos) as sub:
            async for s in sub:
                yield s

    async def _watch(self, keyexpr: str, qos: QoS, cls: type, feed: Any, with_time: bool = False) -> None:
        async for s in self._samples(keyexpr, qos):
            try:
                m = cls.decode(s.payload)
            except messages.WireError as exc:
                log.warning("dropped a bad message on %s: %s", s.key, exc)
                continue
            feed(m, time.monotonic()) if with_time else feed(m)

    async def _watch_alive(self) -> None:
        assert self.mesh is not None
        async with self.mesh.liveliness(keys.alive_all(self.site)) as sub:
            async for ev in sub:
                with contextlib.suppress(keys.KeyExprError):
                    k = keys.parse(ev.key)
                    self.picture.on_alive(k.role or "", k.ident or "", ev.alive)

    async def _fetch_plan(self) -> None:
        """Ask the RCU for the plan until it answers (the gcs role may query plan/**)."""
        assert self.mesh is not None
        while self.plan is None:
            mid = self.picture.mission_id
            if mid:
                try:
                    text = await self.mesh.request(keys.plan(self.site, mid), timeout=PLAN_TIMEOUT_S)
                    self.plan = Plan.from_json(bytes(text).decode())
                    self._scene = site_scene(self.mission, self.plan)
                    self._scene_version += 1
                    print(f"view: plan {mid} received ({len(self.plan.uavs)} UAVs)", file=sys.stderr, flush=True)
                    return
                except (MeshError, ValueError, KeyError) as exc:
                    log.info("no plan yet for %s: %s", mid, exc)
            await asyncio.sleep(PLAN_RETRY_S)

    async def _foxglove_loop(self) -> None:
        period = 1.0 / self.cfg.rate_hz
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            assert self.fox is not None
            self.fox.publish(self.picture.uav_rows(time.monotonic()), time.time_ns())
            next_t += period
            await asyncio.sleep(max(0.0, next_t - loop.time()))

    # ------------------------------------------------------------------ run
    async def run(self) -> int:
        stop = asyncio.Event()
        install_shutdown(stop)  # a signal while the session opens; the Lifecycle takes over after
        cfg, site = self.cfg, self.site
        async with contextlib.AsyncExitStack() as stack:
            if cfg.log_dir:
                pathlib.Path(cfg.log_dir).mkdir(parents=True, exist_ok=True)
                self.mcap = McapLog(pathlib.Path(cfg.log_dir) / "view.mcap", recorder="view")
                stack.callback(self.mcap.close)
                stack.callback(mcaplogging.detach, mcaplogging.attach(self.mcap, "view"))
            self.mesh = await stack.enter_async_context(Mesh.open(cfg.mesh))
            self.mesh.token(keys.alive(site, "gcs", LIVELINESS_ID))
            fox_addr, web_addr = cfg.foxglove_addr, cfg.listen_addr
            self.fox = FoxgloveLive(fox_addr.host, fox_addr.port, self.mission)
            stack.callback(self.fox.close)
            port = await self.web.start(web_addr.host, web_addr.port)
            stack.push_async_callback(self.web.close)
            async with Lifecycle("view", stop=stop) as lc:
                p = self.picture
                lc.critical(self._watch(keys.uav_state_all(site), QoS.STATE, messages.UavState, p.on_state, True),
                            "states")
                lc.critical(self._watch(keys.uav_status_all(site), QoS.CONTROL, messages.UavStatus, p.on_status,
                                        True), "statuses")
                lc.critical(self._watch(keys.detection_all(site), QoS.CONTROL, messages.Detection,
                                        p.on_detection), "detections")
                lc.critical(self._watch(keys.link(site, "report") + "/**", QoS.CONTROL, messages.LinkReport,
                                        p.on_link), "links")
                lc.critical(self._watch_alive(), "liveliness")
                lc.protected(self._fetch_plan, "plan", backoff(first_s=PLAN_RETRY_S, max_s=30.0))
                lc.critical(self._foxglove_loop(), "foxglove")
                host = web_addr.host if web_addr.host not in ("0.0.0.0", "::") else "127.0.0.1"
                url = f"http://{host}:{port}/?token={self.access.token}"
                print(f"view ready {url} foxglove ws://{fox_addr.host}:{self.fox.port}", flush=True)
                print(f"view: site {site}, mission {p.mission_id or '(from the UAVs)'}; page {url}"
                      + ("" if web_addr.loopback else " (off loopback: the page needs this token)"),
                      file=sys.stderr, flush=True)
                if self.mcap is not None:
                    self.mcap.event("/view/start", {"site": site, "listen": str(web_addr),
                                                    "foxglove": f"{fox_addr.host}:{self.fox.port}"})
                lc.ready("view")
                await lc.wait_stop()
        return 0


def run(cfg: ViewConfig) -> int:
    return asyncio.run(ViewNode(cfg).run())


__all__ = ["ViewNode", "run"]
