"""MCAP topic names: one namespace per drone, so that one run's files open together.

Every process records under its own namespace (``recorder``): an agent
under ``uavN``, the SITL of that drone under ``uavN/sitl``, the RCU under
``rcu``, the gateway under ``gateway``, the view under ``view``. A mesh
message is logged on the topic of what it is about, seen from who recorded it:

=====================================  ================  ==================================
mesh key                               recorded by       topic
=====================================  ================  ==================================
skynet/S/uav/N/state (status, cmd)     uavN (its agent)  /uavN/state
skynet/S/uav/M/state                   uavN              /uavN/neighbours/uavM/state
skynet/S/uav/N/photo/SEQ[/reply]       rcu               /rcu/uavN/photo[/reply]
skynet/S/rcu/detection/N/SEQ           rcu               /rcu/detection/uavN
skynet/S/plan/MISSION                  rcu               /rcu/plan/MISSION
skynet/S/link/report/A/B               gateway           /gateway/link/report/A/B
=====================================  ================  ==================================

Per-message keys (a photo's or a detection's sequence number) collapse into
one topic, so that Foxglove steps through them as a series; the sequence
number stays in the message. Foxglove well-known messages of a drone sit
under ``/uavN/`` (:func:`uav_topic`); ``/log`` is shared by every process,
each line naming its process and drone.
"""

from __future__ import annotations

import functools

from skynet import keys

#: The one log topic of every process (foxglove.Log; the name says who).
LOG_TOPIC = "/log"
#: The site's local ENU frame (m) of every 3D message.
SITE_FRAME = "site"
#: Suffixes the services log after a key: a queryable's reply, a query's size.
SUFFIXES = ("/reply", "/query")


def uav_ns(uav_id: int) -> str:
    """The namespace of drone ``uav_id`` (its agent records under it)."""
    return f"uav{int(uav_id)}"


def uav_topic(uav_id: int, *parts: str) -> str:
    """``/uavN/part/...``: a topic of drone ``uav_id``."""
    return "/" + "/".join((uav_ns(uav_id), *parts))


def uav_frame(uav_id: int) -> str:
    """The body frame of drone ``uav_id`` (child of :data:`SITE_FRAME`)."""
    return uav_ns(uav_id)


def camera_frame(uav_id: int) -> str:
    """The camera frame of drone ``uav_id`` (x right, y down, z along the optical axis)."""
    return f"{uav_ns(uav_id)}_camera"


@functools.lru_cache(maxsize=4096)
def mesh_topic(key: str, recorder: str) -> str:
    """The topic of mesh ``key`` as logged by ``recorder`` (see the module docstring); cached: a
    process logs a few keys many times a second (the members' states)."""
    suffix = ""
    for s in SUFFIXES:
        if key.endswith(s):
            key, suffix = key[: -len(s)], s
            break
    rec = recorder.strip("/")
    try:
        k = keys.parse(key)
    except keys.KeyExprError:
        return f"/{rec}/other/{key.strip('/')}{suffix}"
    if k.kind in ("state", "status", "cmd", "photo"):
        who = uav_ns(k.uav_id)
        if rec == who:
            base = f"/{who}/{k.kind}"
        elif rec.startswith("uav") and "/" not in rec:
            base = f"/{rec}/neighbours/{who}/{k.kind}"
        else:
            base = f"/{rec}/{who}/{k.kind}"
    elif k.kind == "detection":
        base = f"/{rec}/detection/{uav_ns(k.uav_id)}"
    elif k.kind == "plan":
        base = f"/{rec}/plan/{k.mission}"
    elif k.kind == "link":
        base = "/".join((f"/{rec}/link", *k.rest))
    elif k.kind == "alive":
        base = f"/{rec}/alive/{k.role}/{k.ident}"
    else:
        base = f"/{rec}/{k.kind}"
    return base + suffix
