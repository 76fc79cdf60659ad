"""The MAVLink mission protocol for the mission, the fence and the rally points, as ArduCopter's
GCS_MAVLink/MissionItemProtocol answers it (https://mavlink.io/en/services/mission.html).

* Upload: MISSION_COUNT -> MISSION_REQUEST_INT for each seq -> MISSION_ITEM_INT (or MISSION_ITEM) ->
  MISSION_ACK. A request unanswered for 1 s is sent again; 8 s without an item cancels the upload
  (MAV_MISSION_OPERATION_CANCELLED). An item out of order gets MAV_MISSION_INVALID_SEQUENCE and the
  upload goes on; an item we cannot store ends it with its error and a STATUSTEXT saying why. A second
  sender's MISSION_COUNT during an upload is DENIED; the first sender may restart.
* Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT -> MISSION_ITEM_INT (MISSION_REQUEST
  -> MISSION_ITEM, degrees as floats). During an upload both are DENIED.
* MISSION_CLEAR_ALL -> MISSION_ACK; MISSION_SET_CURRENT -> MISSION_CURRENT.
* Progress: the vehicle's :class:`sitl.auto.MissionProgress` events become MISSION_CURRENT and
  MISSION_ITEM_REACHED (:func:`progress_message`).

Times are the vehicle's simulated seconds (ArduPilot SITL's millis() run on simulated time too).
"""

from __future__ import annotations

import dataclasses

from pymavlink.dialects.v20 import ardupilotmega as M

from skynet.ardupilot import CopterMode, Severity
from sitl.auto import MissionProgress
from sitl.fence import zones_of
from sitl.mavlink.link import Link
from sitl.mission_store import (DEGE7_PER_DEG, MAX_ITEMS, POSITION_FRAMES, MissionItem, MissionResult, MissionType,
                                check_item)
from sitl.vehicle import StatusText, Vehicle

#: The messages this module answers
MISSION_MESSAGES = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                              "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT",
                              "MISSION_ACK"})
#: MissionItemProtocol::upload_timeout_ms: an upload with no item for this long is cancelled, s
UPLOAD_TIMEOUT_S = 8.0
#: An unanswered item request is sent again after this long (wp_recv_timeout_ms), s
REQUEST_RESEND_S = 1.0
#: MISSION_CURRENT.total without a mission (MAVLink: UINT16_MAX), and its mission_mode values
TOTAL_NO_MISSION = 65535
MISSION_MODE_IN_MISSION, MISSION_MODE_SUSPENDED = 1, 2


@dataclasses.dataclass(slots=True)
class Upload:
    """One upload in progress: who sends it, how many items, what has come."""

    link: Link
    sysid: int
    compid: int
    kind: MissionType
    count: int
    items: list[MissionItem]
    last_rx_s: float
    last_request_s: float

    @property
    def next_seq(self) -> int:
        return len(self.items)


def item_of(msg) -> MissionItem:
    """A MISSION_ITEM_INT or MISSION_ITEM as stored (a MISSION_ITEM's degrees of a positioned frame to degE7)."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        scale = DEGE7_PER_DEG if msg.frame in POSITION_FRAMES else 1.0
        x, y = int(round(x * scale)), int(round(y * scale))
    return MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                       msg.param3, msg.param4, int(x), int(y), float(msg.z), getattr(msg, "mission_type", 0))


def mission_status(v: Vehicle) -> tuple[int, int, int]:
    """(current seq, the mission's size without home, MISSION_STATE) for MISSION_CURRENT."""
    items = v.missions.items(MissionType.MISSION)
    return (v.auto.seq if items else 0, len(items) if items else TOTAL_NO_MISSION, int(v.auto.mission_state(v)))


def mission_current(mav: M.MAVLink, v: Vehicle):
    """MISSION_CURRENT now: the current item, the mission's size without home, its state and mode."""
    mode = MISSION_MODE_IN_MISSION if v.mode == CopterMode.AUTO else MISSION_MODE_SUSPENDED
    return mav.mission_current_encode(*mission_status(v), mode)


def progress_message(mav: M.MAVLink, v: Vehicle, event: MissionProgress):
    """The message of one progress event: MISSION_ITEM_REACHED, or MISSION_CURRENT."""
    if event.reached:
        return mav.mission_item_reached_encode(event.seq)
    return mission_current(mav, v)


class MissionProtocol:
    """The mission protocol of one vehicle, over all its links."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.uploads: dict[MissionType, Upload] = {}

    def _ack(self, link: Link, to_sys: int, to_comp: int, kind: int, result: MissionResult) -> None:
        link.send(link.enc.mission_ack_encode(to_sys, to_comp, int(result), int(kind)))

    def _say(self, text: str) -> None:
        self.v.outbox.append(StatusText(Severity.WARNING, text))

    def _request(self, up: Upload) -> None:
        up.last_request_s = self.v.t_s
        up.link.send(up.link.enc.mission_request_int_encode(up.sysid, up.compid, up.next_seq, int(up.kind)))

    def handle(self, link: Link, msg) -> None:
        """One mission message from ``link``: answered on that link."""
        t = msg.get_type()
        if t in ("MISSION_ACK", "MISSION_SET_CURRENT"):
            if t == "MISSION_SET_CURRENT":
                self.v.auto.set_current(self.v, msg.seq)
            return                       # a GCS's ACK closes its download: nothing to answer
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        raw_kind = getattr(msg, "mission_type", MissionType.MISSION)
        try:
            kind = MissionType(raw_kind)
        except ValueError:
            self._ack(link, src, comp, raw_kind, MissionResult.UNSUPPORTED)
            return
        if kind is MissionType.ALL and t != "MISSION_CLEAR_ALL":
            self._ack(link, src, comp, raw_kind, MissionResult.UNSUPPORTED)
            return
        if t == "MISSION_COUNT":
            self._count(link, msg, kind)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(link, msg, kind)
        elif kind in self.uploads:
            # reading or clearing a plan while it is being uploaded
            self._ack(link, src, comp, kind,
                      MissionResult.ERROR if t == "MISSION_CLEAR_ALL" else MissionResult.DENIED)
        elif t == "MISSION_REQUEST_LIST":
            link.send(link.enc.mission_count_encode(src, comp, self.v.missions.count(kind), int(kind)))
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._send_item(link, msg, kind)
        elif t == "MISSION_CLEAR_ALL":
            if kind is MissionType.ALL and self.uploads:
                self._ack(link, src, comp, kind, MissionResult.ERROR)
                return
            self.v.missions.clear(kind)
            self._ack(link, src, comp, kind, MissionResult.ACCEPTED)

    def _count(self, link: Link, msg, kind: MissionType) -> None:
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        up = self.uploads.get(kind)
        if up is not None and (up.sysid, up.compid) != (src, comp):
            self._ack(link, src, comp, kind, MissionResult.DENIED)
            return
        self.uploads.pop(kind, None)
        if msg.count > MAX_ITEMS[kind]:
            self._say(f"Only {MAX_ITEMS[kind]} items are supported")
            self._ack(link, src, comp, kind, MissionResult.NO_SPACE)
            return
        if msg.count == 0:
            self.v.missions.replace(kind, [])
            self._ack(link, src, comp, kind, MissionResult.ACCEPTED)
            return
        up = Upload(link, src, comp, kind, msg.count, [], self.v.t_s, self.v.t_s)
        self.uploads[kind] = up
        self._request(up)

    def _item(self, link: Link, msg, kind: MissionType) -> None:
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        up = self.uploads.get(kind)
        if up is None:
            self._ack(link, src, comp, kind, MissionResult.ERROR)     # no upload of this plan in progress
            return
        if (src, comp) != (up.sysid, up.compid):
            self._ack(link, src, comp, kind, MissionResult.DENIED)
            return
        if msg.seq != up.next_seq:
            self._ack(link, src, comp, kind, MissionResult.INVALID_SEQUENCE)
            return
        item = item_of(msg)
        result, why = check_item(kind, item)
        if result is MissionResult.ACCEPTED:
            up.items.append(item)
            up.last_rx_s = self.v.t_s
            if up.next_seq < up.count:
                self._request(up)
                return
            if kind is MissionType.FENCE:
                _, why = zones_of(tuple(up.items), self.v.home)
                result = MissionResult.ERROR if why else result
            if result is MissionResult.ACCEPTED:
                self.v.missions.replace(kind, up.items)
        if why:
            self._say(why)
        del self.uploads[kind]
        self._ack(link, src, comp, kind, result)

    def _send_item(self, link: Link, msg, kind: MissionType) -> None:
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        it = self.v.missions.item(kind, msg.seq, self.v.home)
        if it is None:
            self._ack(link, src, comp, kind, MissionResult.INVALID_SEQUENCE)
            return
        if msg.get_type() == "MISSION_REQUEST_INT":
            link.send(link.enc.mission_item_int_encode(src, comp, it.seq, it.frame, it.command, it.current,
                                                       it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                                       it.x, it.y, it.z, int(kind)))
            return
        scale = DEGE7_PER_DEG if it.frame in POSITION_FRAMES else 1.0
        link.send(link.enc.mission_item_encode(src, comp, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                               it.param1, it.param2, it.param3, it.param4, it.x / scale,
                                               it.y / scale, it.z, int(kind)))

    def poll(self) -> None:
        """Resend unanswered requests; cancel uploads that stopped (call often, e.g. every slice)."""
        now = self.v.t_s
        for kind, up in list(self.uploads.items()):
            if now - up.last_rx_s > UPLOAD_TIMEOUT_S:
                del self.uploads[kind]
                self._ack(up.link, up.sysid, up.compid, kind, MissionResult.OPERATION_CANCELLED)
            elif now - up.last_request_s > REQUEST_RESEND_S:
                self._request(up)
