"""The built-in web page: ``/`` (view/page.html), ``/events`` (server-sent
events: one ``scene`` event when the site's drawing changes, a ``frame``
event ``rate_hz`` times a second), ``/api/snapshot`` and ``/api/scene``
(the same JSON, for tools) and ``POST /api/cmd`` (an operator command).

Viewing needs ``?token=`` off loopback (view.access); a command always
needs the token in the ``X-SkyNet-Token`` header, which the served page
carries.
"""

from __future__ import annotations

import asyncio
import json
import pathlib
from collections.abc import Awaitable, Callable
from typing import Any

from aiohttp import web

from skynet.messages import CommandAction

from .access import TOKEN_HEADER, TOKEN_QUERY, Access

PAGE = pathlib.Path(__file__).with_name("page.html")
#: Actions the page offers (take-off and start stay with the mission's launcher).
PAGE_ACTIONS = (CommandAction.HOLD, CommandAction.RESUME, CommandAction.LAND, CommandAction.ABORT)
#: Largest command request body (bytes): {"uav": ..., "action": ...} is tens of bytes.
MAX_CMD_BYTES = 1024

CommandFn = Callable[[int | None, CommandAction, str], Awaitable[list[dict[str, Any]]]]


class WebPage:
    """The page's HTTP server. ``snapshot()`` is the frame JSON, ``scene()``
    (version, JSON) the site drawing, ``command(uav or None for all, action,
    client)`` the replies."""

    def __init__(self, access: Access, rate_hz: float, snapshot: Callable[[], dict[str, Any]],
                 scene: Callable[[], tuple[int, dict[str, Any]]], command: CommandFn) -> None:
        self.access, self.period_s = access, 1.0 / rate_hz
        self.snapshot, self.scene, self.command = snapshot, scene, command
        self.page = PAGE.read_text()
        self.runner: web.AppRunner | None = None
        self.port = 0
        self.streams = 0
        app = web.Application(client_max_size=MAX_CMD_BYTES)
        app.add_routes([web.get("/", self._index), web.get("/events", self._events),
                        web.get("/api/snapshot", self._snapshot), web.get("/api/scene", self._scene),
                        web.post("/api/cmd", self._cmd)])
        self.app = app

    async def start(self, host: str, port: int) -> int:
        """Listen on ``host:port``; the port bound."""
        self.runner = web.AppRunner(self.app, access_log=None, handle_signals=False)
        await self.runner.setup()
        site = web.TCPSite(self.runner, host, port)
        await site.start()
        self.port = self.runner.addresses[0][1]
        return self.port

    async def close(self) -> None:
        if self.runner is not None:
            await self.runner.cleanup()

    def _check_view(self, req: web.Request) -> None:
        if not self.access.may_view(req.query.get(TOKEN_QUERY)):
            raise web.HTTPForbidden(text="this view needs its token: open the URL it printed at start "
                                         "(…/?token=...)\n")

    async def _index(self, req: web.Request) -> web.Response:
        self._check_view(req)
        html = self.page.replace("__SKYNET_TOKEN__", json.dumps(self.access.token))
        return web.Response(text=html, content_type="text/html",
                            headers={"Cache-Control": "no-store", "Referrer-Policy": "no-referrer"})

    async def _snapshot(self, req: web.Request) -> web.Response:
        self._check_view(req)
        return web.json_response(self.snapshot())

    async def _scene(self, req: web.Request) -> web.Response:
        self._check_view(req)
        return web.json_response(self.scene()[1])

    async def _events(self, req: web.Request) -> web.StreamResponse:
        self._check_view(req)
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-store"})
        await resp.prepare(req)
        self.streams += 1
        sent_version = -1
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        try:
            while True:
                version, scene = self.scene()
                if version != sent_version:
                    await resp.write(f"event: scene\ndata: {json.dumps(scene)}\n\n".encode())
                    sent_version = version
                await resp.write(f"event: frame\ndata: {json.dumps(self.snapshot())}\n\n".encode())
                next_t += self.period_s
                await asyncio.sleep(max(0.0, next_t - loop.time()))
        except ConnectionResetError:
            pass  # the page went away
        finally:
            self.streams -= 1
        return resp

    async def _cmd(self, req: web.Request) -> web.Response:
        client = req.remote or "?"
        if not self.access.may_command(req.headers.get(TOKEN_HEADER)):
            return web.json_response({"error": "a command needs the view's token"}, status=403)
        try:
            body = await req.json()
            action = CommandAction(body["action"])
            if action not in PAGE_ACTIONS:
                raise ValueError(f"action {action.value!r} is not one of "
                                 + ", ".join(a.value for a in PAGE_ACTIONS))
            uav = body["uav"]
            if uav != "all" and (not isinstance(uav, int) or isinstance(uav, bool) or not 1 <= uav <= 255):
                raise ValueError(f"uav {uav!r} is not an id in 1..255 or \"all\"")
        except (ValueError, KeyError, TypeError) as exc:
            return web.json_response({"error": f"bad command: {exc}"}, status=400)
        replies = await self.command(None if uav == "all" else uav, action, client)
        return web.json_response({"replies": replies})
