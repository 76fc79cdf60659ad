"""The mesh messages' fast path through msgspec: the same bytes as skynet.wire's
reference codec, at a fraction of its interpreter work.

An agent encodes and decodes a few hundred small messages a second, each in
a wake-up whose caches are cold; wire's field-by-field Python (a checker
call per field) costs it 100-200 µs per message there. msgspec does the
msgpack work and the type checks in C.

* **Encode**: msgspec writes a message's fields as a map in declaration
  order (enums by value, tuples as arrays, nested dataclasses as maps), which
  is wire's body; the header's ``v`` and ``k`` go in front and the map's count
  is raised by two. The bytes are those of ``msgpack.packb(to_dict())``
  (tests/test_messages.py holds golden bytes and a reference map).
* **Decode**: taken only when the payload starts with this kind's map header
  entries ``v`` and ``k`` (as every SkyNet encoder writes them). msgspec checks
  every field's type, presence and tuple length; one generated expression then
  checks the ranges, lengths and finiteness of wire's constraints. Anything
  that fails either returns None, and the caller runs wire's full decode,
  which names what is wrong: a refusal costs two decodes, an accepted message
  one fast one.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import types
import typing
from collections.abc import Callable
from typing import Any

import msgpack
import msgspec

_ENCODER = msgspec.msgpack.Encoder()
_FIXMAP, _MAP16 = 0x80, 0xDE
_FIXMAP_MAX = 15


def _map_header(n: int) -> bytes:
    return bytes((_FIXMAP | n,)) if n <= _FIXMAP_MAX else bytes((_MAP16,)) + n.to_bytes(2, "big")


def _header_len(first: int) -> int:
    """The length of a msgpack map header from its first byte (0: not a fixmap or map16)."""
    if first & 0xF0 == _FIXMAP:
        return 1
    return 3 if first == _MAP16 else 0


@functools.cache
def _vk(version: int) -> bytes:
    """What every SkyNet encoder writes first: the entry ``v`` = ``version`` and the key ``k``."""
    return msgpack.packb("v") + msgpack.packb(version) + msgpack.packb("k")


def kind_of(data: bytes | bytearray | memoryview, version: int) -> str | None:
    """The ``k`` of a payload that begins with ``v`` = ``version`` and ``k`` as a SkyNet encoder
    writes them, else None."""
    h = _header_len(data[0]) if data else 0
    entries = _vk(version)
    if not h or data[h:h + len(entries)] != entries:
        return None
    at = h + len(entries)
    n = data[at] & 0x1F if len(data) > at and data[at] & 0xE0 == 0xA0 else 0   # a fixstr
    try:
        return bytes(data[at + 1:at + 1 + n]).decode() if n else None
    except UnicodeDecodeError:
        return None


class FastCodec:
    """One message class's fast encode and decode (see the module's doc)."""

    def __init__(self, cls: type, version: int, kind: str) -> None:
        self.cls = cls
        n = len(dataclasses.fields(cls))
        self._entries = _vk(version) + msgpack.packb(kind)
        self._head = _map_header(n + 2) + self._entries
        self._decoder = msgspec.msgpack.Decoder(cls)
        self._valid = _validator(cls)

    def encode(self, msg: Any) -> bytes:
        body = _ENCODER.encode(msg)
        return self._head + body[_header_len(body[0]):]

    def decode(self, data: bytes | bytearray | memoryview) -> Any | None:
        """The message, or None when the full decode must judge ``data``."""
        if not data:
            return None
        h = _header_len(data[0])
        if not h or data[h:h + len(self._entries)] != self._entries:
            return None
        try:
            msg = self._decoder.decode(data)
        except (msgspec.ValidationError, msgspec.DecodeError):
            return None
        return msg if self._valid(msg) else None


# --------------------------------------------------------------------------- the constraint check
# One Python expression per class, over the fields msgspec has already typed:
# a float must lie in [lo, hi] (a NaN fails every comparison) or, without
# bounds, be finite; an int in [lo, hi]; a string, bytes or tuple within its
# maximum length; nested messages by their own check.

def _validator(cls: type) -> Callable[[Any], bool]:
    env: dict[str, Any] = {"isfinite": math.isfinite}
    hints = typing.get_type_hints(cls)
    terms = [_term(f"m.{f.name}", hints[f.name], f.metadata, env) for f in dataclasses.fields(cls)]
    src = "def valid(m):\n    return " + (" and ".join(t for t in terms if t) or "True")
    # the source is built from the class's own type hints and constraints, never from input
    exec(compile(src, f"<fastcodec {cls.__name__}>", "exec"), env)  # noqa: S102
    return env["valid"]


def _term(x: str, tp: Any, md: Any, env: dict[str, Any]) -> str:
    lo, hi, maxlen, n = md.get("lo"), md.get("hi"), md.get("maxlen"), md.get("n")
    origin = typing.get_origin(tp)
    if origin is typing.Union or origin is types.UnionType:
        inner = _term(x, [a for a in typing.get_args(tp) if a is not type(None)][0], md, env)
        return f"({x} is None or {inner})" if inner else ""
    if tp is float or tp is int:
        if lo is None and hi is None:
            return "" if tp is int else f"isfinite({x})"
        bounded = (f"{lo!r} <= " if lo is not None else "") + x + (f" <= {hi!r}" if hi is not None else "")
        if tp is float and (lo is None or hi is None):
            return f"({bounded} and isfinite({x}))"
        return bounded
    if tp in (str, bytes):
        return f"len({x}) <= {maxlen}" if maxlen is not None else ""
    if tp is bool or (isinstance(tp, type) and issubclass(tp, enum.Enum)):
        return ""
    if origin is tuple:
        args = typing.get_args(tp)
        variadic = bool(args) and args[-1] is Ellipsis
        parts = [f"len({x}) <= {maxlen}"] if maxlen is not None else []
        if n is not None:
            parts.append(f"len({x}) == {n}")
        item_md = {"lo": lo, "hi": hi}
        if variadic:
            item = _term("v", args[0], item_md, env)
            if item:
                parts.append(f"all({item} for v in {x})")
        else:   # fixed length (msgspec has checked it): each item in line
            parts += [t for i, a in enumerate(args) if (t := _term(f"{x}[{i}]", a, item_md, env))]
        return "(" + " and ".join(parts) + ")" if parts else ""
    if dataclasses.is_dataclass(tp):
        name = f"_valid_{tp.__name__}"
        env[name] = _validator(tp)
        return f"{name}({x})"
    raise TypeError(f"fastcodec: unsupported wire type {tp!r}")   # programming error, found at first use
