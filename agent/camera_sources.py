"""Where a companion camera's frames come from: one small protocol, :class:`FrameSource`, and its three
sources.

* :class:`V4l2Source`: a camera on the board (USB/CSI) through V4L2 (``linuxpy``, the ``[camera]``
  extra), streaming MJPEG; a trigger takes the first frame that arrives after it.
* :class:`DirectorySource`: a camera that writes files (a GoPro over Wi-Fi, a USB mass-storage camera):
  the first complete JPEG that appears in the directory after the trigger is its frame.
* ``agent.camera_simulated.SimulatedSource``: the synthetic site rendered with the SITL camera's
  renderer, in a module of its own so that an agent with a real camera never loads the world, the
  renderer, scipy or Pillow (about 30 MB of a board's memory).

All I/O of the companion camera is here; :mod:`agent.camera_geotag` is the pure math and
:mod:`agent.camera_companion` the wiring. A source is an async context manager (open: the device, the
directory listing, the world's texture) whose :meth:`FrameSource.grab` returns the trigger's
:class:`Frame`, or raises :class:`FrameTimeout` when none came in time.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import os
import pathlib
import threading
import time
from typing import Protocol



from .camera_geotag import CameraPose

try:  # the V4L2 source's library: the optional [camera] extra, absent from most drones' installs
    from linuxpy.video.device import Device, VideoCapture
except ImportError:
    Device = VideoCapture = None

log = logging.getLogger("agent.camera")

#: How often the directory is listed while waiting for a trigger's file (s)
DIRECTORY_POLL_S = 0.1
#: A file modified this long before its trigger is older than the trigger, not its frame (s): clocks of
#: the writer and of this board agree to better than this on one host or over NTP
STALE_SLACK_S = 1.0
JPEG_SUFFIXES = (".jpg", ".jpeg")
JPEG_SOI, JPEG_EOI = b"\xff\xd8", b"\xff\xd9"
#: JPEG markers that start a frame (SOF0..SOF15 without DHT, JPG and DAC) and carry the image size
SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
NS_PER_S = 1_000_000_000


class CameraSourceError(RuntimeError):
    """A frame source that cannot open or deliver (device, directory, library)."""


class FrameTimeout(CameraSourceError):
    """No frame came for a trigger within the source's time limit."""


@dataclasses.dataclass(frozen=True, slots=True)
class FrameRequest:
    """One trigger: its camera ``index``, when it fired (``t_utc_ns``, ``t_mono_ns``) and the pose the
    telemetry gives for that moment."""

    index: int
    t_utc_ns: int
    t_mono_ns: int
    pose: CameraPose


@dataclasses.dataclass(frozen=True, slots=True)
class Frame:
    """A captured image: the JPEG, its size (px) and where it came from (for logs)."""

    jpeg: bytes
    width: int
    height: int
    origin: str


class FrameSource(Protocol):
    """A camera the agent triggers itself (see the module docstring)."""

    async def __aenter__(self) -> FrameSource: ...

    async def __aexit__(self, *exc: object) -> None: ...

    async def grab(self, req: FrameRequest) -> Frame: ...


def jpeg_size(data: bytes) -> tuple[int, int]:
    """(width, height) px from a JPEG's frame header; ValueError for bytes that are not a JPEG."""
    if not data.startswith(JPEG_SOI):
        raise ValueError("not a JPEG (no SOI marker)")
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise ValueError(f"not a JPEG (no marker at byte {i})")
        marker = data[i + 1]
        if marker == 0xFF:           # fill byte
            i += 1
            continue
        length = int.from_bytes(data[i + 2:i + 4], "big")
        if marker in SOF_MARKERS and i + 9 <= len(data):
            return int.from_bytes(data[i + 7:i + 9], "big"), int.from_bytes(data[i + 5:i + 7], "big")
        i += 2 + length
    raise ValueError("not a JPEG (no frame header)")


def missing_extra(source: str, module: str, extra: str) -> str:
    """The message for a source chosen in the config whose library is not installed."""
    return (f"camera.source = {source!r} needs {module!r}, which is not installed: "
            f"pip install 'skynet[{extra}]'")


# ------------------------------------------------------------------------------------------- directory
class DirectorySource:
    """Frames written as files into ``directory`` (searched recursively, e.g. a GoPro's DCIM/): each
    trigger takes the oldest complete JPEG that appeared since the source opened and is not older than
    the trigger, waiting up to ``timeout_s``. A JPEG is complete once its size held over one poll and it
    ends with the EOI marker (a camera still writing it is not read half-way)."""

    def __init__(self, directory: str | pathlib.Path, timeout_s: float, poll_s: float = DIRECTORY_POLL_S) -> None:
        self.directory = pathlib.Path(directory)
        self.timeout_s = float(timeout_s)
        self.poll_s = float(poll_s)
        self.seen: set[pathlib.Path] = set()
        self._sizes: dict[pathlib.Path, int] = {}

    async def __aenter__(self) -> DirectorySource:
        if not self.directory.is_dir():
            raise CameraSourceError(f"camera.directory {self.directory}: no such directory")
        self.seen = set(await asyncio.to_thread(self._listing))   # what was there before is no frame of ours
        return self

    async def __aexit__(self, *exc: object) -> None:
        return None

    def _listing(self) -> dict[pathlib.Path, os.stat_result]:
        out = {}
        for root, _dirs, names in os.walk(self.directory):
            for name in names:
                if name.lower().endswith(JPEG_SUFFIXES) and not name.startswith("."):
                    p = pathlib.Path(root, name)
                    try:
                        out[p] = p.stat()
                    except FileNotFoundError:     # renamed or deleted between the listing and the stat
                        pass
        return out

    def _complete(self, path: pathlib.Path, size: int) -> bytes | None:
        """The file's bytes once it is whole, else None (and its size noted for the next poll)."""
        if size == 0 or self._sizes.get(path) != size:
            self._sizes[path] = size
            return None
        data = path.read_bytes()
        return data if data.endswith(JPEG_EOI) else None

    def _poll(self, after_unix_s: float) -> Frame | None:
        fresh = sorted(((st.st_mtime, p, st.st_size) for p, st in self._listing().items() if p not in self.seen),
                       key=lambda e: (e[0], str(e[1])))
        for mtime, path, size in fresh:
            if mtime < after_unix_s - STALE_SLACK_S:
                log.warning("camera: %s was written %.1f s before the trigger: not its frame", path,
                            after_unix_s - mtime)
                self.seen.add(path)
                continue
            data = self._complete(path, size)
            if data is None:
                continue
            self.seen.add(path)
            self._sizes.pop(path, None)
            w, h = jpeg_size(data)
            return Frame(data, w, h, str(path))
        return None

    async def grab(self, req: FrameRequest) -> Frame:
        after_s = req.t_utc_ns / NS_PER_S
        deadline = time.monotonic() + self.timeout_s
        while True:
            frame = await asyncio.to_thread(self._poll, after_s)
            if frame is not None:
                return frame
            if time.monotonic() >= deadline:
                raise FrameTimeout(f"no new JPEG in {self.directory} within {self.timeout_s:g} s of "
                                   f"trigger {req.index}")
            await asyncio.sleep(self.poll_s)


# ------------------------------------------------------------------------------------------- V4L2
class V4l2Source:
    """An MJPEG stream from a V4L2 device (``/dev/videoN``) at ``width`` x ``height``. One owned thread
    reads the stream (a camera's queue must be drained, or its frames grow old); a trigger takes the
    first frame that arrived after it, waiting up to ``timeout_s``."""

    def __init__(self, device: str, width: int, height: int, timeout_s: float) -> None:
        self.device_path = device
        self.size = (int(width), int(height))
        self.timeout_s = float(timeout_s)
        self._cond = threading.Condition()
        self._latest: tuple[int, bytes, int, int] | None = None    # (t_mono_ns, jpeg, width, height)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    async def __aenter__(self) -> V4l2Source:
        if Device is None:
            raise CameraSourceError(missing_extra("v4l2", "linuxpy", "camera"))
        if not os.path.exists(self.device_path):
            raise CameraSourceError(f"camera.device {self.device_path}: no such device")
        self._stop.clear()
        opened = threading.Event()
        self._thread = threading.Thread(target=self._read, args=(opened,), name="v4l2", daemon=True)
        self._thread.start()
        await asyncio.to_thread(opened.wait, self.timeout_s)
        if self._error is not None:
            raise CameraSourceError(f"camera.device {self.device_path}: {self._error}") from self._error
        return self

    async def __aexit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, self.timeout_s)

    def _read(self, opened: threading.Event) -> None:
        try:
            with Device(self.device_path) as cam:
                capture = VideoCapture(cam)
                capture.set_format(self.size[0], self.size[1], "MJPG")
                with capture:
                    opened.set()
                    for frame in capture:
                        if self._stop.is_set():
                            return
                        with self._cond:
                            self._latest = (time.monotonic_ns(), bytes(frame.data), frame.width, frame.height)
                            self._cond.notify_all()
        except Exception as exc:   # the device went away or refused the format: reported to grab()
            self._error = exc
        finally:
            opened.set()
            with self._cond:
                self._cond.notify_all()

    def _wait_after(self, t_mono_ns: int) -> tuple[int, bytes, int, int] | None:
        with self._cond:
            self._cond.wait_for(lambda: self._error is not None or (
                self._latest is not None and self._latest[0] >= t_mono_ns), self.timeout_s)
            latest = self._latest
            return latest if latest is not None and latest[0] >= t_mono_ns else None

    async def grab(self, req: FrameRequest) -> Frame:
        got = await asyncio.to_thread(self._wait_after, req.t_mono_ns)
        if got is None:
            if self._error is not None:
                raise CameraSourceError(f"camera.device {self.device_path}: {self._error}")
            raise FrameTimeout(f"no frame from {self.device_path} within {self.timeout_s:g} s of "
                               f"trigger {req.index}")
        _, jpeg, w, h = got
        return Frame(jpeg, w, h, self.device_path)
