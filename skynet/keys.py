"""Key expressions of the SkyNet mesh (ARCHITECTURE.md, "Key expressions").

Builders return concrete keys; ``*_all`` helpers return wildcard
expressions for subscribers; :func:`parse` turns a concrete key back into
a :class:`Key`. Site and role names are single chunks: no ``/``, ``*``,
``$``, ``?``, ``#`` and not empty.
"""

from __future__ import annotations

import dataclasses
import re

ROOT = "skynet"
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


class KeyExprError(ValueError):
    """A key expression that SkyNet does not define."""


def _chunk(name: str, what: str) -> str:
    s = str(name)
    if not _CHUNK.match(s):
        raise KeyExprError(f"{what} {s!r} is not a valid key chunk (letters, digits, _ . -)")
    return s


def _uid(uav_id: int) -> str:
    if not isinstance(uav_id, int) or isinstance(uav_id, bool) or not 1 <= uav_id <= 255:
        raise KeyExprError(f"uav id {uav_id!r} is not an integer in 1..255")
    return str(uav_id)


def uav_state(site: str, uav_id: int) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/uav/{_uid(uav_id)}/state"


def uav_status(site: str, uav_id: int) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/uav/{_uid(uav_id)}/status"


def uav_cmd(site: str, uav_id: int) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/uav/{_uid(uav_id)}/cmd"


def uav_photo(site: str, uav_id: int, seq: int) -> str:
    if not isinstance(seq, int) or seq < 0:
        raise KeyExprError(f"photo seq {seq!r} is not a non-negative integer")
    return f"{ROOT}/{_chunk(site, 'site')}/uav/{_uid(uav_id)}/photo/{seq}"


def detection(site: str, uav_id: int, seq: int) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/rcu/detection/{_uid(uav_id)}/{int(seq)}"


def plan(site: str, mission: str) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/plan/{_chunk(mission, 'mission')}"


def link(site: str, *parts: str) -> str:
    tail = "/".join(_chunk(p, "link part") for p in parts)
    return f"{ROOT}/{_chunk(site, 'site')}/link/{tail}" if tail else f"{ROOT}/{site}/link"


def alive(site: str, role: str, ident: str | int) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/alive/{_chunk(role, 'role')}/{_chunk(str(ident), 'id')}"


# wildcard expressions for subscribers / queryables
def uav_state_all(site: str) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/uav/*/state"


def uav_status_all(site: str) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/uav/*/status"


def uav_photo_all(site: str, uav_id: int | None = None) -> str:
    who = "*" if uav_id is None else _uid(uav_id)
    return f"{ROOT}/{_chunk(site, 'site')}/uav/{who}/photo/*"


def detection_all(site: str) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/rcu/detection/**"


def plan_all(site: str) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/plan/*"


def link_all(site: str) -> str:
    return f"{ROOT}/{_chunk(site, 'site')}/link/**"


def alive_all(site: str, role: str | None = None) -> str:
    r = "*" if role is None else _chunk(role, "role")
    return f"{ROOT}/{_chunk(site, 'site')}/alive/{r}/*"


@dataclasses.dataclass(frozen=True, slots=True)
class Key:
    """A parsed SkyNet key. ``kind`` is one of: state, status, cmd, photo,
    detection, plan, link, alive. Fields that the kind has not are None."""

    site: str
    kind: str
    uav_id: int | None = None
    seq: int | None = None
    mission: str | None = None
    role: str | None = None
    ident: str | None = None
    rest: tuple[str, ...] = ()


def parse(key: str) -> Key:
    """Parse a concrete key; raise KeyExprError for anything SkyNet does not define."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise KeyExprError(f"{key!r} is not a SkyNet key")
    site, kind, rest = parts[1], parts[2], parts[3:]
    try:
        if kind == "uav" and len(rest) >= 2:
            uid = int(rest[0])
            if not 1 <= uid <= 255:
                raise ValueError
            if rest[1] in ("state", "status", "cmd") and len(rest) == 2:
                return Key(site, rest[1], uav_id=uid)
            if rest[1] == "photo" and len(rest) == 3:
                return Key(site, "photo", uav_id=uid, seq=int(rest[2]))
        elif kind == "rcu" and len(rest) == 3 and rest[0] == "detection":
            return Key(site, "detection", uav_id=int(rest[1]), seq=int(rest[2]))
        elif kind == "plan" and len(rest) == 1:
            return Key(site, "plan", mission=rest[0])
        elif kind == "link":
            return Key(site, "link", rest=tuple(rest))
        elif kind == "alive" and len(rest) == 2:
            return Key(site, "alive", role=rest[0], ident=rest[1])
    except ValueError:
        pass
    raise KeyExprError(f"{key!r} is not a SkyNet key")
