"""The camera trigger of the endpoint: MAV_CMD_IMAGE_START_CAPTURE / IMAGE_STOP_CAPTURE /
DO_DIGICAM_CONTROL schedule captures in simulated time; each capture runs the vehicle's camera in a
worker thread and is reported with CAMERA_IMAGE_CAPTURED to every link.

The camera is a :class:`sitl.camera_api.TriggeredCamera`; without one on the vehicle
(``vehicle.camera is None``) the commands are MAV_RESULT_UNSUPPORTED.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import os
import threading
from collections.abc import Callable

import numpy as np

from skynet.ardupilot import MavResult, Severity
from sitl.camera_api import CaptureResult, TriggeredCamera
from sitl.mavlink.telemetry import Telemetry
from sitl.mavlink.wire import FILE_URL_LEN, STATUSTEXT_LEN, deg_e7, flag, mm
from sitl.vehicle import StatusText, Vehicle

#: CAMERA_IMAGE_CAPTURED.capture_result
CAPTURE_OK, CAPTURE_FAILED = 1, 0
#: CAMERA_IMAGE_CAPTURED.camera_id of our one camera
CAMERA_ID = 1
IDENTITY_QUAT_WXYZ = (1.0, 0.0, 0.0, 0.0)
#: DO_DIGICAM_CONTROL param5 "shoot" (index 4 of param1..7)
DIGICAM_SHOOT_PARAM = 4
NS_PER_S = 1e9
NS_PER_US = 1000
#: Niceness of the threads that render the frames: the agents' own (0). The loopback runs the SITL
#: above the agents' priority so that the simulated world keeps real time; a frame's rendering is
#: the camera's work (another chip on a real drone) and must not take the CPU from the agents first:
#: at the SITL's priority, ten vehicles rendering at once starved every agent of a 2-core machine
#: for up to 0.8 s. Not lower than the agents' either: a frame rendered after its flight ended
#: never reaches the agent.
RENDER_NICE = 0
#: Frames one vehicle renders at once (triggers come seconds apart; a burst waits its turn)
RENDER_THREADS = 2

_render_pool: concurrent.futures.ThreadPoolExecutor | None = None


def _render_thread_priority() -> None:
    # Linux: PRIO_PROCESS with a thread id sets that thread's niceness alone (raising it needs no privilege)
    with contextlib.suppress(OSError, AttributeError):
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), RENDER_NICE)


def render_pool() -> concurrent.futures.ThreadPoolExecutor:
    """The process's camera threads, at RENDER_NICE (created on the first capture)."""
    global _render_pool
    if _render_pool is None:
        _render_pool = concurrent.futures.ThreadPoolExecutor(
            max_workers=RENDER_THREADS, thread_name_prefix="camera", initializer=_render_thread_priority)
    return _render_pool


__all__ = ["CameraTrigger", "CaptureResult", "TriggeredCamera"]


class CameraTrigger:
    """Pending captures (simulated times) of one vehicle; :meth:`poll` starts those that are due."""

    def __init__(self, vehicle: Vehicle, tel: Telemetry, broadcast: Callable[[object], None]):
        self.v = vehicle
        self.tel = tel
        self.broadcast = broadcast
        self.index = 0
        self.pending_s: list[float] = []
        self.interval_s = 0.0

    def start(self, interval_s: float, total: int) -> MavResult:
        """MAV_CMD_IMAGE_START_CAPTURE: ``total`` images (at least 1), ``interval_s`` apart."""
        if self.v.camera is None:
            return MavResult.UNSUPPORTED
        self.interval_s = max(float(interval_s), 0.0)
        self.pending_s = [self.v.t_s + i * self.interval_s for i in range(max(1, int(total)))]
        return MavResult.ACCEPTED

    def stop(self) -> MavResult:
        """MAV_CMD_IMAGE_STOP_CAPTURE."""
        if self.v.camera is None:
            return MavResult.UNSUPPORTED
        self.pending_s = []
        return MavResult.ACCEPTED

    def digicam_control(self, p: list[float]) -> MavResult:
        """MAV_CMD_DO_DIGICAM_CONTROL: one image now if param5 (shoot) is set."""
        if self.v.camera is None:
            return MavResult.UNSUPPORTED
        if flag(p[DIGICAM_SHOOT_PARAM]):
            self.pending_s.append(self.v.t_s)
        return MavResult.ACCEPTED

    def poll(self) -> None:
        """Start the captures due by now (call with the event loop running)."""
        v = self.v
        if not self.pending_s or v.camera is None:
            return
        due = [t for t in self.pending_s if t <= v.t_s]
        if not due:
            return
        self.pending_s = [t for t in self.pending_s if t > v.t_s]
        for _ in due:
            self._start_capture()

    def _start_capture(self) -> None:
        v, sim, tel = self.v, self.v.sim, self.tel
        index = self.index
        self.index += 1
        pos = np.array(sim.nav_pos_enu_m())
        att = np.array(sim.att_rpy_rad)
        lat, lon, alt_amsl_m = tel.geodetic(pos)
        t_ns = int((tel.boot_unix_s + v.t_s) * NS_PER_S)
        tb = v.time_boot_ms
        loop = asyncio.get_running_loop()

        def done(fut: asyncio.Future) -> None:
            try:
                res = fut.result()
                url, q, ok = res.file_path, (res.quat_xyzw[3], *res.quat_xyzw[:3]), CAPTURE_OK
            except Exception as exc:  # a renderer failure is reported, not fatal
                url, q, ok = "", IDENTITY_QUAT_WXYZ, CAPTURE_FAILED
                v.outbox.append(StatusText(Severity.WARNING, f"Camera: capture failed: {exc}"[:STATUSTEXT_LEN]))
            self.broadcast(tel.mav.camera_image_captured_encode(
                tb, t_ns // NS_PER_US, CAMERA_ID, deg_e7(lat), deg_e7(lon), mm(alt_amsl_m), mm(pos[2]),
                [float(x) for x in q], index, ok, url.encode()[:FILE_URL_LEN]))

        fut = loop.run_in_executor(render_pool(), v.camera.capture, index, t_ns, pos, att, lat, lon, alt_amsl_m)
        fut.add_done_callback(done)
