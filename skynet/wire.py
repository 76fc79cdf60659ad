"""The wire codec of SkyNet's mesh messages: the common header, field
constraints and validated msgpack decoding (ARCHITECTURE.md, "Wire messages").

Every message is a frozen, slotted dataclass encoded as a msgpack map with
the common header ``v`` (schema version), ``k`` (message kind), ``sender``,
``seq`` (per-sender sequence number) and ``t_ns`` (UTC timestamp, ns).

``decode()`` checks the size first, then types, finite numbers, ranges and
lengths field by field, and raises one :class:`WireError` subclass naming
the field. Unknown fields are ignored (forward compatible); a wrong ``v`` or
``k`` is rejected. Field constraints live in the dataclass field metadata
(see :func:`field`), so adding a message is declaring it; the messages
themselves are in skynet.messages.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import typing
from typing import Any, ClassVar, Self

import msgpack

#: 2: altitudes named by datum (alt_amsl_m, alt_rel_m); a version-1 peer is refused by name.
SCHEMA_VERSION = 2
SMALL_LIMIT = 64 * 1024  # bytes: every message but Photo
PHOTO_LIMIT = 32 * 1024 * 1024 + 64 * 1024  # 32 MiB of JPEG plus metadata


class WireError(ValueError):
    """A payload that is not a valid message. ``field`` names what is wrong."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


class SizeError(WireError):
    """The payload is larger than the message type allows."""


class FormatError(WireError):
    """Not msgpack, not a map, or a wrong schema version or kind."""


class FieldError(WireError):
    """A field has the wrong type, is missing, non-finite or out of range."""


def field(*, lo: float | None = None, hi: float | None = None, n: int | None = None,
       maxlen: int | None = None, default: Any = dataclasses.MISSING) -> Any:
    """A field with wire constraints: numeric range [lo, hi], exact length n
    (tuples), maximum length maxlen (str, bytes, tuples)."""
    md = {"lo": lo, "hi": hi, "n": n, "maxlen": maxlen}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=md)
    if isinstance(default, (list, dict, set)):
        raise TypeError("mutable default")
    return dataclasses.field(default=default, metadata=md)


Vec3 = tuple[float, float, float]
MAX_ID = 255


_KIND_TAGS: dict[str, bytes] = {}  # Message.plausible's per-kind tag


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class Message:
    """Common header. Subclasses set KIND and may set LIMIT."""

    KIND: ClassVar[str] = ""
    LIMIT: ClassVar[int] = SMALL_LIMIT

    sender: str = field(maxlen=64)
    seq: int = field(lo=0, hi=2**63 - 1)
    t_ns: int = field(lo=0, hi=2**63 - 1)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"v": SCHEMA_VERSION, "k": self.KIND}
        for f in dataclasses.fields(self):
            out[f.name] = _to_wire(getattr(self, f.name))
        return out

    def encode(self) -> bytes:
        data = msgpack.packb(self.to_dict(), use_bin_type=True)
        if len(data) > self.LIMIT:
            raise SizeError(self.KIND, f"encoded size {len(data)} exceeds {self.LIMIT} bytes")
        return data

    @classmethod
    def plausible(cls, data: bytes) -> bool:
        """A cheap look (no decoding, about a microsecond): within LIMIT and
        carrying this kind's tag where :meth:`encode` writes it. For a hot
        path that must not let a flood of garbage displace real messages
        before :meth:`decode` checks them; never a substitute for decode."""
        tag = _KIND_TAGS.get(cls.KIND)
        if tag is None:
            tag = _KIND_TAGS[cls.KIND] = b"\xa1k" + msgpack.packb(cls.KIND)
        return len(data) <= cls.LIMIT and tag in data[:40]

    @classmethod
    def decode(cls, data: bytes | bytearray | memoryview) -> Self:
        if len(data) > cls.LIMIT:
            raise SizeError(cls.KIND, f"payload of {len(data)} bytes exceeds {cls.LIMIT}")
        try:
            obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True,
                                  max_bin_len=cls.LIMIT, max_str_len=cls.LIMIT,
                                  max_array_len=65536, max_map_len=4096)
        except Exception as exc:  # msgpack raises many types (ExtraData, ValueError, ...)
            raise FormatError(cls.KIND, f"not a msgpack message ({type(exc).__name__})") from None
        return cls.from_dict(obj)

    @classmethod
    def from_dict(cls, obj: Any) -> Self:
        if not isinstance(obj, dict):
            raise FormatError(cls.KIND, "payload is not a map")
        if obj.get("v") != SCHEMA_VERSION:
            raise FormatError("v", f"schema version {obj.get('v')!r} is not {SCHEMA_VERSION}")
        if obj.get("k") != cls.KIND:
            raise FormatError("k", f"message kind {obj.get('k')!r} is not {cls.KIND!r}")
        return _build(cls, obj, "")


def _to_wire(v: Any) -> Any:
    if isinstance(v, enum.Enum):
        return v.value
    if isinstance(v, tuple):
        return [_to_wire(x) for x in v]
    if dataclasses.is_dataclass(v):
        return {f.name: _to_wire(getattr(v, f.name)) for f in dataclasses.fields(v)}
    return v


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    h = _HINTS.get(cls)
    if h is None:
        h = _HINTS[cls] = typing.get_type_hints(cls)
    return h


def _build(cls: type, obj: dict[str, Any], prefix: str) -> Any:
    hints = _hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        name = f"{prefix}{f.name}"
        if f.name not in obj:
            if f.default is not dataclasses.MISSING:
                continue
            raise FieldError(name, "missing")
        kwargs[f.name] = _check(hints[f.name], obj[f.name], f.metadata, name)
    return cls(**kwargs)


def _check(tp: Any, v: Any, md: Any, name: str) -> Any:
    origin = typing.get_origin(tp)
    lo, hi = md.get("lo"), md.get("hi")
    if origin is typing.Union or origin is getattr(__import__("types"), "UnionType"):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if v is None:
            return None
        return _check(args[0], v, md, name)
    if tp is bool:
        if not isinstance(v, bool):
            raise FieldError(name, f"expected a boolean, got {type(v).__name__}")
        return v
    if tp is int:
        if not isinstance(v, int) or isinstance(v, bool):
            raise FieldError(name, f"expected an integer, got {type(v).__name__}")
    elif tp is float:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise FieldError(name, f"expected a number, got {type(v).__name__}")
        v = float(v)
        if not math.isfinite(v):
            raise FieldError(name, f"not finite ({v})")
    if tp in (int, float):
        if lo is not None and v < lo:
            raise FieldError(name, f"{v} is below {lo}")
        if hi is not None and v > hi:
            raise FieldError(name, f"{v} is above {hi}")
        return v
    maxlen = md.get("maxlen")
    if tp is str:
        if not isinstance(v, str):
            raise FieldError(name, f"expected a string, got {type(v).__name__}")
        if maxlen is not None and len(v) > maxlen:
            raise FieldError(name, f"longer than {maxlen} characters")
        return v
    if tp is bytes:
        if not isinstance(v, bytes):
            raise FieldError(name, f"expected bytes, got {type(v).__name__}")
        if maxlen is not None and len(v) > maxlen:
            raise FieldError(name, f"longer than {maxlen} bytes")
        return v
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(v)
        except (ValueError, TypeError):
            allowed = ", ".join(repr(m.value) for m in tp)
            raise FieldError(name, f"{v!r} is not one of {allowed}") from None
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            raise FieldError(name, f"expected an array, got {type(v).__name__}")
        args = typing.get_args(tp)
        n = md.get("n")
        if args and args[-1] is not Ellipsis:
            n = len(args)
        if n is not None and len(v) != n:
            raise FieldError(name, f"expected {n} values, got {len(v)}")
        if maxlen is not None and len(v) > maxlen:
            raise FieldError(name, f"more than {maxlen} values")
        item_md = {"lo": lo, "hi": hi}
        if args and args[-1] is Ellipsis:
            return tuple(_check(args[0], x, item_md, f"{name}[{i}]") for i, x in enumerate(v))
        return tuple(_check(a, x, item_md, f"{name}[{i}]") for i, (a, x) in enumerate(zip(args, v)))
    if dataclasses.is_dataclass(tp):
        if not isinstance(v, dict):
            raise FieldError(name, "expected a map")
        return _build(tp, v, f"{name}.")
    raise FieldError(name, f"unsupported type {tp!r}")  # programming error


