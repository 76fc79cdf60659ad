"""The parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET, answered with
PARAM_VALUE (all parameters are REAL32, indexed in name order)."""

from __future__ import annotations

from collections.abc import Iterable

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.mavlink.link import Link
from sitl.vehicle import Vehicle


def _name(param_id) -> str:
    pid = param_id if isinstance(param_id, str) else param_id.decode(errors="replace")
    return pid.rstrip("\x00")


def param_value(v: Vehicle, link: Link, name: str):
    """PARAM_VALUE of ``name`` encoded for ``link``."""
    names = sorted(v.mav_params)
    return link.enc.param_value_encode(name.encode(), float(v.mav_params[name]), M.MAV_PARAM_TYPE_REAL32,
                                       len(names), names.index(name))


def request_list(v: Vehicle, link: Link) -> None:
    """PARAM_REQUEST_LIST: every parameter, in index order."""
    for name in sorted(v.mav_params):
        link.send(param_value(v, link, name))


def request_read(v: Vehicle, link: Link, msg) -> None:
    """PARAM_REQUEST_READ by name (param_index < 0) or by index; unknown ones get no answer."""
    names = sorted(v.mav_params)
    if msg.param_index < 0:
        name = _name(msg.param_id)
    else:
        name = names[msg.param_index] if msg.param_index < len(names) else ""
    if name in v.mav_params:
        link.send(param_value(v, link, name))


def param_set(v: Vehicle, links: Iterable[Link], msg) -> None:
    """PARAM_SET: the new value goes to every link; an unknown name is ignored, as ArduPilot does."""
    name = _name(msg.param_id)
    if v.set_param(name, float(msg.param_value)):
        for lk in list(links):
            lk.send(param_value(v, lk, name))
