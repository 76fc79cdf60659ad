"""Does a Photo claim only what its key proves?

With ``--secure`` the ACL lets uav{n}'s certificate query only
``skynet/{site}/uav/{n}/photo/*``: the key is the one thing about a photo
query the mesh vouches for. Every field that names the photo's origin must
therefore agree with the key, or another drone (or a stolen drone key)
could deliver photos under uav{n}'s name, take its photo ids (uav{n}'s
genuine photo would then be a conflict) and have detections published as
uav{n}'s. :func:`check_identity` refuses a photo unless

* the key parses as ``skynet/{site}/uav/{n}/photo/{seq}``;
* ``sender`` is ``uav{n}`` and ``uav_id`` is ``n``;
* ``photo_seq`` is the key's ``seq``;
* ``photo_id`` is ``{mission}/{n}/{seq}`` or ``{mission}/{n}/{flight}/{seq}``
  (``flight``: a nonce per agent start, so one mission flown twice keeps
  both flights' photos), with ``mission`` the photo's ``mission_id``;
* ``mission_id`` is the mission the RCU serves (when it serves one).

Pure: no I/O; the caller logs, counts and replies.
"""

from __future__ import annotations

from skynet import keys, messages

#: photo_id parts: mission/uav/index, or mission/uav/flight/index
PHOTO_ID_PARTS = (3, 4)
#: a refused key is quoted in the message cut to this many characters (keys can be long)
KEY_QUOTE_MAX_CHARS = 160


class PhotoRefused(ValueError):
    """A photo whose claims do not match its key (the message names the mismatch)."""


def quote_key(key: str) -> str:
    """``key`` for a log line or an ack, cut to KEY_QUOTE_MAX_CHARS."""
    key = str(key)
    return key if len(key) <= KEY_QUOTE_MAX_CHARS else f"{key[:KEY_QUOTE_MAX_CHARS]}... ({len(key)} chars)"


def check_identity(key: str, photo: messages.Photo, mission_id: str | None = None) -> None:
    """Raise PhotoRefused naming the first field that disagrees with ``key`` (or the mission)."""
    try:
        k = keys.parse(key)
    except keys.KeyExprError:
        k = None
    if k is None or k.kind != "photo" or k.uav_id is None or k.seq is None:
        raise PhotoRefused(f"key {quote_key(key)} is not a photo key skynet/{{site}}/uav/{{id}}/photo/{{seq}}")
    uav, seq = k.uav_id, k.seq
    if photo.uav_id != uav:
        raise PhotoRefused(f"uav_id {photo.uav_id} does not match the key's uav {uav}")
    if photo.sender != f"uav{uav}":
        raise PhotoRefused(f"sender {photo.sender!r} does not match the key's uav{uav}")
    if photo.photo_seq != seq:
        raise PhotoRefused(f"photo_seq {photo.photo_seq} does not match the key's seq {seq}")
    parts = photo.photo_id.split("/")
    if len(parts) not in PHOTO_ID_PARTS or not all(parts):
        raise PhotoRefused(f"photo_id {photo.photo_id!r} is not mission/uav/index or mission/uav/flight/index")
    if parts[0] != photo.mission_id:
        raise PhotoRefused(f"photo_id {photo.photo_id!r} does not name the photo's mission {photo.mission_id!r}")
    if parts[1] != str(uav):
        raise PhotoRefused(f"photo_id {photo.photo_id!r} does not name the key's uav {uav}")
    if parts[-1] != str(seq):
        raise PhotoRefused(f"photo_id {photo.photo_id!r} does not end in the key's seq {seq}")
    if mission_id and photo.mission_id != mission_id:
        raise PhotoRefused(f"mission_id {photo.mission_id!r} is not this RCU's mission {mission_id!r}")
