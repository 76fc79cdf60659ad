"""The parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET, answered with PARAM_VALUE
(indexed in name order).

ArduPilot (GCS_Param.cpp): each PARAM_VALUE carries the parameter's storage type
(:func:`sitl.copter_params.param_type`) and its value as a float; a list request first sends the
firmware banner; a read by name and the echo of a PARAM_SET carry param_index -1 (65535 on the wire);
PARAM_SET stores the value in its type (:func:`sitl.copter_params.stored_value`) and the echo goes to every
link; an unknown name gets no answer at all. PX4's parameters stay REAL32 with their index, as before.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.copter_params import param_type, stored_value
from sitl.mavlink.link import Link
from sitl.mavlink.telemetry import banner
from sitl.mavlink.wire import STATUSTEXT_LEN, text
from sitl.vehicle import Vehicle
from sitl.vehicle_config import Dialect

#: param_index of a PARAM_VALUE that answers by name (ArduPilot sends -1 in the uint16 field)
NO_INDEX = 65535


def _name(param_id) -> str:
    pid = param_id if isinstance(param_id, str) else param_id.decode(errors="replace")
    return pid.rstrip("\x00")


def param_value(v: Vehicle, link: Link, name: str, by_name: bool = False):
    """PARAM_VALUE of ``name`` encoded for ``link`` (``by_name``: ArduPilot's index -1)."""
    names = sorted(v.mav_params)
    ardupilot = v.dialect is Dialect.ARDUPILOT
    kind = int(param_type(name)) if ardupilot else M.MAV_PARAM_TYPE_REAL32
    index = NO_INDEX if by_name and ardupilot else names.index(name)
    return link.enc.param_value_encode(name.encode(), float(v.mav_params[name]), kind, len(names), index)


def request_list(v: Vehicle, link: Link) -> None:
    """PARAM_REQUEST_LIST: (ArduPilot: the banner, then) every parameter at once, in index order."""
    if v.dialect is Dialect.ARDUPILOT:
        for line in banner():
            link.send(link.enc.statustext_encode(M.MAV_SEVERITY_INFO, text(line, STATUSTEXT_LEN)))
    for name in sorted(v.mav_params):
        link.send(param_value(v, link, name))


def request_read(v: Vehicle, link: Link, msg) -> None:
    """PARAM_REQUEST_READ by name (param_index < 0) or by index; unknown ones get no answer."""
    names = sorted(v.mav_params)
    by_name = msg.param_index < 0
    if by_name:
        name = _name(msg.param_id)
    else:
        name = names[msg.param_index] if msg.param_index < len(names) else ""
    if name in v.mav_params:
        link.send(param_value(v, link, name, by_name))


def param_set(v: Vehicle, links: Iterable[Link], msg) -> None:
    """PARAM_SET: the stored value goes to every link; an unknown name is ignored, as ArduPilot does."""
    name = _name(msg.param_id)
    value = float(msg.param_value)
    if v.dialect is Dialect.ARDUPILOT and name in v.mav_params and math.isfinite(value):
        value = stored_value(name, value)
    if v.set_param(name, value):
        for lk in list(links):
            lk.send(param_value(v, lk, name, by_name=True))
