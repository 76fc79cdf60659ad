"""The endpoint: one vehicle served on a TCP server (several clients at once) and optional UDP outputs,
on one asyncio loop with the simulation pacer. Inbound messages are checked (signing, target system)
and dispatched; outbound events (STATUSTEXT, home set) go to every link."""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet import eventloop
from skynet.lifecycle import install_shutdown
from sitl.mavlink import ftp, logs, params
from sitl.mavlink.camera_trigger import CameraTrigger
from sitl.mavlink.commands import CommandHandler
from sitl.mavlink.link import Link
from sitl.mavlink.mission_protocol import MISSION_MESSAGES, MissionProtocol, mission_status, progress_message
from sitl.mavlink.px4_dialect import PX4_DEFAULT_RATES_HZ
from sitl.mavlink.signing import Signing
from sitl.mavlink.streams import request_data_stream, send_due
from sitl.mavlink.targets import target_global_int, target_local_ned
from sitl.mavlink.telemetry import Telemetry
from sitl.mavlink.wire import STATUSTEXT_LEN, text
from sitl.pacer import Pacer
from sitl.auto import MissionProgress
from sitl.truth import TruthLog
from sitl.vehicle import Event, StatusText, Vehicle
from sitl.vehicle_config import Dialect

#: A client that does not read loses telemetry, not the vehicle: writes stop above this backlog, bytes
WRITE_BUFFER_LIMIT = 1 << 20
#: TCP read size, bytes
READ_CHUNK = 4096
#: ArduPilot: link_id = channel number, 1..255; 0 is its (exempt) USB channel
FIRST_LINK_ID, LAST_LINK_ID = 1, 255
#: How long closing the TCP server may take, s
CLOSE_TIMEOUT_S = 1.0
NS_PER_S = 1e9
#: Exit code after SIGINT/SIGTERM twice (forced)
FORCED_EXIT_CODE = 130


class EndpointError(Exception):
    """The endpoint could not start (e.g. the port is taken)."""


class Endpoint:
    """Serves one vehicle; :meth:`run` until :meth:`stop`. ``truth``: a ground-truth log sampled as the
    simulation runs (closed by the caller)."""

    def __init__(self, vehicle: Vehicle, port: int | None, instance: int = 0, speedup: float = 1.0,
                 outs: list[str] | None = None, host: str = "127.0.0.1", signing_key: bytes | None = None,
                 truth: TruthLog | None = None, udp_local_port: int = 0):
        self.v = vehicle
        self.truth = truth
        self.signing = Signing(signing_key)
        self._next_link_id = FIRST_LINK_ID
        self.port = port
        self.host = host
        self.instance = instance
        self.speedup = float(speedup)
        self.outs = list(outs or [])
        #: the local port of the UDP outputs (0: any), as PX4 SITL sends from 14580+I
        self.udp_local_port = udp_local_port
        self.rates = PX4_DEFAULT_RATES_HZ if vehicle.dialect is Dialect.PX4 else None
        self.links: list[Link] = []
        self.tel = Telemetry(vehicle, time.time())
        self.stop_event = asyncio.Event()
        self.trigger = CameraTrigger(vehicle, self.tel, self.broadcast)
        self.commands = CommandHandler(vehicle, self.tel, self.trigger, flush=self._drain_outbox)
        self.missions = MissionProtocol(vehicle)
        # what SYS_STATUS's geofence health and a streamed MISSION_CURRENT report (telemetry's hooks)
        self.tel.fence_breached = lambda: bool(vehicle.fence.breached)
        self.tel.mission_status = lambda: mission_status(vehicle)
        self.pacer = Pacer(vehicle, self.speedup, self._on_slice)
        if vehicle.dialect is Dialect.PX4:
            vehicle.arrival_clock = self.pacer.sim_now_s

    @property
    def steps_run(self) -> int:
        """Physics steps the pacer has run."""
        return self.pacer.steps_run

    def stop(self) -> None:
        self.stop_event.set()

    # -- links ---------------------------------------------------------------------------------------
    async def _tcp_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        def send(b: bytes) -> None:
            if writer.transport.get_write_buffer_size() < WRITE_BUFFER_LIMIT:
                writer.write(b)

        link = Link(f"tcp:{writer.get_extra_info('peername')}", send, self.v.cfg.sysid, self.v.t_s,
                    self.signing, self._new_link_id(), self.rates, stream=True)
        self.links.append(link)
        try:
            while not self.stop_event.is_set():
                data = await reader.read(READ_CHUNK)
                if not data:
                    break
                for msg in link.feed(data):
                    self.handle(link, msg)
        except (ConnectionError, OSError):
            pass
        finally:
            link.closed = True
            self.links.remove(link)
            writer.close()

    async def _udp_out(self, url: str) -> None:
        kind, _, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        if kind != "udp" or not host or not port.isdigit():
            raise EndpointError(f"--out {url!r} is not udp:HOST:PORT")
        loop = asyncio.get_running_loop()
        endpoint = self

        class Proto(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                for msg in link.feed(data):
                    endpoint.handle(link, msg)

        local = (host, self.udp_local_port) if self.udp_local_port else None
        try:
            transport, _ = await loop.create_datagram_endpoint(Proto, remote_addr=(host, int(port)), local_addr=local)
        except OSError as exc:
            raise EndpointError(f"cannot open udp {local} -> {host}:{port}: {exc.strerror or exc}") from exc
        link = Link(f"udp:{host}:{port}", transport.sendto, self.v.cfg.sysid, self.v.t_s, self.signing,
                    self._new_link_id(), self.rates)
        self.links.append(link)

    def _new_link_id(self) -> int:
        lid = self._next_link_id
        self._next_link_id = self._next_link_id % LAST_LINK_ID + FIRST_LINK_ID
        return lid

    def broadcast(self, msg) -> None:
        for link in list(self.links):
            link.send(msg)

    # -- inbound -------------------------------------------------------------------------------------
    def handle(self, link: Link, msg) -> None:
        """Dispatch one message from ``link`` (dropped unless its signature passes, when signing)."""
        v = self.v
        if not self.signing.accept(msg, link.enc):
            return
        t = msg.get_type()
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, v.cfg.sysid):
            return
        if t == "SETUP_SIGNING":
            self._setup_signing(msg)
        elif t == "HEARTBEAT":
            if msg.get_srcSystem() != v.cfg.sysid:  # not our own echo (a UDP loop)
                v.gcs_heartbeat()
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            self.commands.handle_command(link, msg)
        elif t in MISSION_MESSAGES and v.dialect is Dialect.ARDUPILOT:
            self.missions.handle(link, msg)
        elif t == "SET_MODE":
            self.commands.handle_set_mode(link, msg)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            target_local_ned(v, msg)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            target_global_int(v, msg)
        elif t == "REQUEST_DATA_STREAM" and v.dialect is Dialect.ARDUPILOT:  # PX4 ignores it
            request_data_stream(link, msg, v.t_s)
        elif t == "PARAM_REQUEST_LIST":
            params.request_list(v, link)
        elif t == "PARAM_REQUEST_READ":
            params.request_read(v, link, msg)
        elif t == "PARAM_SET":
            params.param_set(v, self.links, msg)
        elif t == "FILE_TRANSFER_PROTOCOL" and v.dialect is Dialect.ARDUPILOT:
            ftp.handle(link, msg)
        elif t == "LOG_REQUEST_LIST" and v.dialect is Dialect.ARDUPILOT:
            logs.request_list(link, msg)
        elif t == "TIMESYNC" and msg.tc1 == 0:
            link.send(link.enc.timesync_encode(int(v.t_s * NS_PER_S), msg.ts1))

    def _setup_signing(self, msg) -> None:
        """SETUP_SIGNING: install the key on all links at once (no reply, as in ArduPilot)."""
        try:
            self.signing.install(bytes(msg.secret_key), int(msg.initial_timestamp))
        except ValueError:
            return
        for lk in list(self.links):
            self.signing.configure(lk.enc, lk.link_id)

    # -- outbound ------------------------------------------------------------------------------------
    def _drain_outbox(self) -> None:
        v = self.v
        while v.outbox:
            item = v.outbox.popleft()
            if isinstance(item, StatusText):
                self.broadcast(self.tel.mav.statustext_encode(int(item.severity), text(item.text, STATUSTEXT_LEN)))
            elif isinstance(item, MissionProgress):
                self.broadcast(progress_message(self.tel.mav, v, item))
            elif item is Event.HOME_SET:
                self.broadcast(self.tel.build(M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN))
                self.broadcast(self.tel.build(M.MAVLINK_MSG_ID_HOME_POSITION))

    def _on_slice(self) -> float | None:
        """After each slice of physics steps: events, camera captures, streams, the truth log; returns
        the simulated time of the next of them due (the pacer wakes then if it is before the next slice)."""
        self._drain_outbox()
        self.missions.poll()
        self.trigger.poll()
        send_due(self.links, self.tel, self.v.t_s)
        due = [d for link in self.links for d in link.due_s.values()]
        due.extend(self.trigger.pending_s)
        if self.truth is not None:
            self.truth.sample(self.v, self.pacer.wall_time_ns(self.v.t_s))
            due.append(self.truth.next_s)
        return min(due, default=None)

    # -- main loop -----------------------------------------------------------------------------------
    async def run(self, ready: Callable[["Endpoint"], None] | None = None) -> None:
        server = None
        if self.port is not None:
            try:
                server = await asyncio.start_server(self._tcp_client, self.host, self.port, reuse_address=True)
            except OSError as exc:
                raise EndpointError(f"cannot listen on tcp:{self.host}:{self.port}: {exc.strerror or exc}") from exc
            self.port = server.sockets[0].getsockname()[1]
        for url in self.outs:
            await self._udp_out(url)
        if ready is not None:
            ready(self)
        pacer = asyncio.create_task(self.pacer.run(self.stop_event))
        try:
            await self.stop_event.wait()
        finally:
            pacer.cancel()
            for link in list(self.links):
                link.closed = True
            if server is not None:
                server.close()
                try:
                    await asyncio.wait_for(server.wait_closed(), CLOSE_TIMEOUT_S)
                except (asyncio.TimeoutError, Exception):
                    pass


def serve(vehicle: Vehicle, port: int | None, instance: int = 0, speedup: float = 1.0, outs: list[str] | None = None,
          signing_key: bytes | None = None, truth: TruthLog | None = None, udp_local_port: int = 0) -> int:
    """Run the endpoint until SIGTERM/SIGINT, on uvloop when it is installed (else asyncio's own loop);
    prints the ready line (the TCP port, or without one the UDP outputs). Returns the exit code.
    ``truth`` is sampled as the simulation runs and closed at the end."""

    async def main() -> None:
        ep = Endpoint(vehicle, port, instance, speedup, outs, signing_key=signing_key, truth=truth,
                      udp_local_port=udp_local_port)
        install_shutdown(on_first=ep.stop, forced_exit_code=FORCED_EXIT_CODE)

        def ready(e: Endpoint) -> None:
            where = f"tcp:{e.host}:{e.port}" if e.port is not None else " ".join(e.outs)
            print(f"sitl {instance} ready {where}", flush=True)

        await ep.run(ready)

    try:
        eventloop.run(main())
    finally:
        if truth is not None:
            truth.close()
    sys.stdout.flush()
    return 0
