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

The common case runs through skynet.fastcodec (msgspec, in C): the same
bytes out, and a decode that takes a valid message in one pass and leaves
every refusal to the checks here, which stay the reference.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import operator
import types
import typing
from collections.abc import Callable
from typing import Any, ClassVar, Self

import msgpack

from skynet import fastcodec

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
#: What encode writes before the sender tag is at most this long (bytes): the map header 3, the
#: version 2 + 9 and the kind 2 + 1 + 13 (Message.plausible looks that far, plus the tag itself)
_BEFORE_SENDER = 40


def sender_tag(sender: str) -> bytes:
    """The bytes :meth:`Message.encode` writes for ``sender`` (what :meth:`Message.plausible` looks for)."""
    return b"\xa6sender" + msgpack.packb(sender)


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
        out.update(_codec(type(self)).to_wire(self))
        return out

    def encode(self) -> bytes:
        if self.LIMIT <= SMALL_LIMIT:
            data = _fast(type(self)).encode(self)    # the same bytes, from msgspec (skynet.fastcodec)
        else:   # a photo: its JPEG copied once, by msgpack
            data = msgpack.packb(self.to_dict(), use_bin_type=True)
        if len(data) > self.LIMIT:
            raise SizeError(self.KIND, f"encoded size {len(data)} exceeds {self.LIMIT} bytes")
        return data

    @classmethod
    def plausible(cls, data: bytes, sender_tag: bytes | None = None) -> bool:
        """A cheap look (no decoding, about a microsecond): within LIMIT and
        carrying this kind's tag where :meth:`encode` writes it, and with
        ``sender_tag`` (:func:`sender_tag`) the sender it names. For a hot
        path that must not let a flood of garbage, or of messages on a key
        that is not their sender's, displace real messages before
        :meth:`decode` checks them; never a substitute for decode."""
        tag = _KIND_TAGS.get(cls.KIND)
        if tag is None:
            tag = _KIND_TAGS[cls.KIND] = b"\xa1k" + msgpack.packb(cls.KIND)
        return (len(data) <= cls.LIMIT and tag in data[:40]
                and (sender_tag is None or sender_tag in data[:_BEFORE_SENDER + len(sender_tag)]))

    @classmethod
    def decode(cls, data: bytes | bytearray | memoryview) -> Self:
        msg = _fast(cls).decode(data) if len(data) <= cls.LIMIT else None
        return msg if msg is not None else cls.decode_full(data)

    @classmethod
    def decode_full(cls, data: bytes | bytearray | memoryview) -> Self:
        """:meth:`decode` without the fast path: it names what is wrong, or takes a message
        another encoder wrote (other key order, another map header)."""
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
        return _codec(cls).build(obj, "")


_FAST: dict[type, fastcodec.FastCodec] = {}


def _fast(cls: type[Message]) -> fastcodec.FastCodec:
    f = _FAST.get(cls)
    if f is None:
        f = _FAST[cls] = fastcodec.FastCodec(cls, SCHEMA_VERSION, cls.KIND)
    return f


def fast_decode_any(data: bytes | bytearray | memoryview, types_by_kind: dict[str, type[Message]]) -> Message | None:
    """A message of any kind in ``types_by_kind`` by the fast path, or None (see skynet.fastcodec)."""
    cls = types_by_kind.get(fastcodec.kind_of(data, SCHEMA_VERSION))
    if cls is None or len(data) > cls.LIMIT:
        return None
    return _fast(cls).decode(data)


def _to_wire(v: Any) -> Any:
    if isinstance(v, enum.Enum):
        return v.value
    if isinstance(v, tuple):
        return [_to_wire(x) for x in v]
    if dataclasses.is_dataclass(v):
        return {f.name: _to_wire(getattr(v, f.name)) for f in dataclasses.fields(v)}
    return v


# --------------------------------------------------------------------------- the compiled codec
# Each message class is compiled once, on first use, into one checker per
# field (from its type hint and constraints) and the few converters its
# fields need: a decode then runs straight-line checks instead of reading the
# type hints again for every field of every message, and builds a field's
# name only for an error. The checks, their order and their errors are those
# of ARCHITECTURE.md's rules, as before; the bytes encoded are the same.

#: a wire value -> the checked value; raises _Invalid
Check = Callable[[Any], Any]

_SCALARS = (bool, int, float, str, bytes)


class _Invalid(Exception):
    """A checker's refusal: ``problem``, at ``path`` below the field ("", "[1]", ".kind")."""

    def __init__(self, problem: str, path: str = "") -> None:
        self.problem = problem
        self.path = path


@dataclasses.dataclass(frozen=True, slots=True)
class _Codec:
    cls: type
    names: tuple[str, ...]
    values: Callable[[Any], tuple[Any, ...]]        # the fields' values, in declaration order
    converters: tuple[tuple[int, Callable[[Any], Any]], ...]   # (index, to the wire) where one is needed
    checks: tuple[tuple[str, Check, bool], ...]      # (field name, checker, required)

    def to_wire(self, msg: Any) -> dict[str, Any]:
        vals = self.values(msg)
        if len(self.names) == 1:
            vals = (vals,)
        if self.converters:
            vals = list(vals)
            for i, conv in self.converters:
                vals[i] = conv(vals[i])
        return dict(zip(self.names, vals))

    def build(self, obj: dict[str, Any], prefix: str) -> Any:
        kwargs = {}
        for fname, check, required in self.checks:
            if fname not in obj:
                if not required:
                    continue
                raise FieldError(f"{prefix}{fname}", "missing")
            try:
                kwargs[fname] = check(obj[fname])
            except _Invalid as exc:
                raise FieldError(f"{prefix}{fname}{exc.path}", exc.problem) from None
        return self.cls(**kwargs)


_CODECS: dict[type, _Codec] = {}


def _codec(cls: type) -> _Codec:
    c = _CODECS.get(cls)
    if c is None:
        hints = typing.get_type_hints(cls)
        fields = dataclasses.fields(cls)
        names = tuple(f.name for f in fields)
        converters = tuple((i, _converter(hints[f.name])) for i, f in enumerate(fields)
                           if not _is_scalar(hints[f.name]))
        checks = tuple((f.name, _compile(hints[f.name], f.metadata),
                        f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)
                       for f in fields)
        c = _CODECS[cls] = _Codec(cls, names, operator.attrgetter(*names), converters, checks)
    return c


def _is_scalar(tp: Any) -> bool:
    """A type whose values msgpack packs as they are (no enum, tuple or nested message)."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return all(a is type(None) or _is_scalar(a) for a in typing.get_args(tp))
    return tp in _SCALARS


def _converter(tp: Any) -> Callable[[Any], Any]:
    args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple and args and all(a in _SCALARS or a is Ellipsis for a in args):
        return lambda v: list(v) if isinstance(v, tuple) else v   # an array of numbers or strings
    return _to_wire


def _number(v: Any, lo: float | None, hi: float | None, integer: bool) -> Any:
    """One int or float value, checked (see :func:`field`)."""
    if integer:
        if not isinstance(v, int) or isinstance(v, bool):
            raise _Invalid(f"expected an integer, got {type(v).__name__}")
    else:
        if type(v) is not float:
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                raise _Invalid(f"expected a number, got {type(v).__name__}")
            v = float(v)
        if not math.isfinite(v):
            raise _Invalid(f"not finite ({v})")
    if lo is not None and v < lo:
        raise _Invalid(f"{v} is below {lo}")
    if hi is not None and v > hi:
        raise _Invalid(f"{v} is above {hi}")
    return v


def _compile(tp: Any, md: Any) -> Check:
    """The checker of one field of type ``tp`` with constraints ``md`` (see :func:`field`)."""
    origin = typing.get_origin(tp)
    lo, hi, maxlen = md.get("lo"), md.get("hi"), md.get("maxlen")
    if origin is typing.Union or origin is types.UnionType:
        inner = _compile([a for a in typing.get_args(tp) if a is not type(None)][0], md)
        return lambda v: None if v is None else inner(v)
    if tp is bool:
        def check_bool(v: Any) -> Any:
            if not isinstance(v, bool):
                raise _Invalid(f"expected a boolean, got {type(v).__name__}")
            return v
        return check_bool
    if tp is int or tp is float:
        integer = tp is int
        return lambda v: _number(v, lo, hi, integer)
    if tp is str or tp is bytes:
        what, unit = ("a string", "characters") if tp is str else ("bytes", "bytes")

        def check_text(v: Any) -> Any:
            if not isinstance(v, tp):
                raise _Invalid(f"expected {what}, got {type(v).__name__}")
            if maxlen is not None and len(v) > maxlen:
                raise _Invalid(f"longer than {maxlen} {unit}")
            return v
        return check_text
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        allowed = ", ".join(repr(m.value) for m in tp)

        def check_enum(v: Any) -> Any:
            try:
                return tp(v)
            except (ValueError, TypeError):
                raise _Invalid(f"{v!r} is not one of {allowed}") from None
        return check_enum
    if origin is tuple:
        return _compile_tuple(tp, md)
    if dataclasses.is_dataclass(tp):
        def check_nested(v: Any) -> Any:
            if not isinstance(v, dict):
                raise _Invalid("expected a map")
            try:
                return _codec(tp).build(v, "")
            except FieldError as exc:
                raise _Invalid(exc.problem, f".{exc.field}") from None
        return check_nested
    raise TypeError(f"unsupported wire type {tp!r}")  # programming error, found at first use


def _compile_tuple(tp: Any, md: Any) -> Check:
    args = typing.get_args(tp)
    n, maxlen, lo, hi = md.get("n"), md.get("maxlen"), md.get("lo"), md.get("hi")
    variadic = bool(args) and args[-1] is Ellipsis
    if args and not variadic:
        n = len(args)
    item_md = {"lo": lo, "hi": hi}
    items = [_compile(args[0], item_md)] if variadic else [_compile(a, item_md) for a in args]
    numbers = not variadic and bool(args) and all(a is float for a in args)   # a vector: one loop, no calls

    def check_tuple(v: Any) -> Any:
        if not isinstance(v, (list, tuple)):
            raise _Invalid(f"expected an array, got {type(v).__name__}")
        if n is not None and len(v) != n:
            raise _Invalid(f"expected {n} values, got {len(v)}")
        if maxlen is not None and len(v) > maxlen:
            raise _Invalid(f"more than {maxlen} values")
        out = []
        try:
            if numbers:
                for x in v:
                    out.append(_number(x, lo, hi, False))
            elif variadic:
                item = items[0]
                for x in v:
                    out.append(item(x))
            else:
                for item, x in zip(items, v):
                    out.append(item(x))
        except _Invalid as exc:
            raise _Invalid(exc.problem, f"[{len(out)}]{exc.path}") from None
        return tuple(out)
    return check_tuple
