"""Mesh messages in MCAP as JSON with a JSON schema, so Foxglove plots their fields.

The mesh carries msgpack (skynet.wire); the log carries the same fields as
JSON (message encoding ``json``, schema encoding ``jsonschema``, schema
named after the message: ``skynet.UavState``, ...), generated from the
message dataclasses' fields, units and ranges. JSON has no 64-bit integers
(JavaScript reads numbers as doubles, exact up to 2^53), so:

* a time in ns (a field named ``*_ns``) is written ``{"sec", "nsec"}``;
* any other integer above 2^53 is written as a decimal string;
* bytes (a Photo's JPEG, once the RCU has dropped it; a probe's padding) are base64.

:func:`mesh_json` does this on the writer thread from the msgpack payload;
:func:`decode_logged` reads a logged record back into its message, from
this JSON or from the msgpack of older logs. A payload that is not a
message is logged whole as ``skynet.Undecodable`` (its bytes in base64):
bad input is kept, never dropped.

The JSON is orjson's where orjson writes what ``json.dumps`` would (the
same values: only the spelling of floats and non-ASCII text may differ),
and ``json.dumps``'s otherwise: see :func:`dumps` and :func:`mesh_json`.
"""

from __future__ import annotations

import base64
import dataclasses
import enum
import json
import typing
from typing import Any

import msgpack
import orjson

from skynet import messages, wire

#: Integers above this lose precision in JavaScript (2^53).
JS_SAFE_INT = 2**53
NS_PER_S = 1_000_000_000
UNDECODABLE = "skynet.Undecodable"

_BY_KIND: dict[str, type[wire.Message]] = dict(messages.MESSAGE_TYPES)
_SCHEMAS: dict[str, dict[str, Any]] = {}


def schema_name(cls: type) -> str:
    return f"skynet.{cls.__name__}"


def _is_time(name: Any) -> bool:
    return isinstance(name, str) and name.endswith("_ns")


_TIME_SCHEMA = {"type": "object", "title": "time",
                "properties": {"sec": {"type": "integer", "minimum": 0},
                               "nsec": {"type": "integer", "minimum": 0, "maximum": NS_PER_S - 1}},
                "required": ["sec", "nsec"]}


def _type_schema(tp: Any, md: Any, name: str) -> dict[str, Any]:
    origin = typing.get_origin(tp)
    lo, hi = md.get("lo"), md.get("hi")
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        if _is_time(name):
            return dict(_TIME_SCHEMA)
        if hi is not None and hi > JS_SAFE_INT:
            return {"type": ["integer", "string"], "description": "a string above 2^53"}
        return {"type": "integer", **({"minimum": lo} if lo is not None else {}),
                **({"maximum": hi} if hi is not None else {})}
    if tp is float:
        return {"type": "number", **({"minimum": lo} if lo is not None else {}),
                **({"maximum": hi} if hi is not None else {})}
    if tp is str:
        return {"type": "string"}
    if tp is bytes:
        return {"type": "string", "contentEncoding": "base64"}
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return {"type": "string", "enum": [m.value for m in tp]}
    if origin is tuple:
        args = typing.get_args(tp)
        if args and args[-1] is Ellipsis:
            return {"type": "array", "items": _type_schema(args[0], {"lo": lo, "hi": hi}, "")}
        return {"type": "array", "items": _type_schema(args[0], {"lo": lo, "hi": hi}, ""),
                "minItems": len(args), "maxItems": len(args)}
    if dataclasses.is_dataclass(tp):
        return _object_schema(tp)
    return {}


def _object_schema(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    props: dict[str, Any] = {}
    required = []
    for f in dataclasses.fields(cls):
        props[f.name] = _type_schema(hints[f.name], f.metadata, f.name)
        if f.default is dataclasses.MISSING:
            required.append(f.name)
    return {"title": schema_name(cls), "type": "object", "properties": props, "required": required}


def message_schema(cls: type[wire.Message]) -> dict[str, Any]:
    """The JSON schema of mesh message ``cls`` as :func:`mesh_json` writes it."""
    name = schema_name(cls)
    s = _SCHEMAS.get(name)
    if s is None:
        s = _object_schema(cls)
        s["description"] = (cls.__doc__ or "").strip().split("\n\n")[0]
        s["properties"] = {"v": {"type": "integer", "const": wire.SCHEMA_VERSION},
                           "k": {"type": "string", "const": cls.KIND}, **s["properties"]}
        _SCHEMAS[name] = s
    return s


UNDECODABLE_SCHEMA = {"title": UNDECODABLE, "type": "object",
                      "description": "a payload on a mesh key that is not a SkyNet message",
                      "properties": {"bytes": {"type": "integer", "minimum": 0},
                                     "data": {"type": "string", "contentEncoding": "base64"},
                                     "expected": {"type": "string"}},
                      "required": ["bytes", "data"]}


def _to_json(v: Any, name: str = "") -> Any:
    if isinstance(v, dict):
        return {k: _to_json(x, k) for k, x in v.items()}
    if isinstance(v, list):
        return [_to_json(x) for x in v]
    if isinstance(v, bool):
        return v
    if isinstance(v, int):
        if _is_time(name) and v >= 0:
            return {"sec": v // NS_PER_S, "nsec": v % NS_PER_S}
        return str(v) if abs(v) > JS_SAFE_INT else v
    if isinstance(v, (bytes, bytearray)):
        return base64.b64encode(v).decode("ascii")
    return v


#: orjson options that make it refuse (TypeError) what it would write differently from json.dumps:
#: subclasses of str, int, dict and list, datetimes and dataclasses (json.dumps refuses the last two)
_AS_JSON_DUMPS = (orjson.OPT_PASSTHROUGH_SUBCLASS | orjson.OPT_PASSTHROUGH_DATETIME
                  | orjson.OPT_PASSTHROUGH_DATACLASS)


def dumps(obj: Any) -> bytes:
    """``json.dumps(obj, separators=(",", ":"), allow_nan=False)`` as UTF-8, the same JSON
    values (raises ValueError on NaN or infinity, TypeError on what JSON lacks), about 10x
    faster: orjson's when it wrote no ``null`` (orjson writes NaN as null, so a null anywhere,
    even in a string, takes json.dumps's path) and did not refuse the value."""
    try:
        data = orjson.dumps(obj, option=_AS_JSON_DUMPS)
    except TypeError:  # orjson.JSONEncodeError is one
        data = b"null"
    if b"null" in data:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
    return data


#: mesh_json's orjson: also refuses integers beyond 2^53, which _to_json would write as strings
_MESH_OPTS = _AS_JSON_DUMPS | orjson.OPT_STRICT_INTEGER
#: a JSON object's key ending in ``_ns`` (inside a string a quote is escaped: only keys match)
_TIME_KEY = b'_ns":'


@dataclasses.dataclass(frozen=True, slots=True)
class _Kind:
    """What mesh_json needs of one message kind: its schema, and the top-level fields
    that _to_json may change in a valid message of it: ``times`` (``*_ns``) and ``wide``
    (integers that may pass 2^53, bytes)."""

    name: str
    schema: dict[str, Any]
    times: tuple[str, ...]
    wide: tuple[str, ...]


_KINDS: dict[str, _Kind] = {}


def _may_pass_2_53(md: Any) -> bool:
    lo, hi = md.get("lo"), md.get("hi")
    return lo is None or hi is None or lo < -JS_SAFE_INT or hi > JS_SAFE_INT


def _kind(cls: type[wire.Message]) -> _Kind:
    """The _Kind of message ``cls``, made on first use."""
    k = _KINDS.get(cls.KIND)
    if k is None:
        hints = typing.get_type_hints(cls)
        fields = dataclasses.fields(cls)
        times = tuple(f.name for f in fields if _is_time(f.name))
        wide = tuple(f.name for f in fields if not _is_time(f.name)
                     and (hints[f.name] is bytes or hints[f.name] is int and _may_pass_2_53(f.metadata)))
        k = _KINDS[cls.KIND] = _Kind(schema_name(cls), message_schema(cls), times, wide)
    return k


def _fast_json(obj: dict[str, Any], kind: _Kind) -> bytes | None:
    """``obj`` (a decoded mesh message, converted in place) as JSON of the same
    values as ``json.dumps(_to_json(obj))``'s, or None where this cannot tell: a
    value _to_json would change outside ``kind``'s times and wide fields (a big
    integer or bytes elsewhere, a ``*_ns`` key elsewhere), a null (a NaN, or
    None), a type orjson refuses."""
    n_times = 0
    for name in kind.times:
        v = obj.get(name)
        if v is not None:
            n_times += 1
            obj[name] = ({"sec": v // NS_PER_S, "nsec": v % NS_PER_S} if type(v) is int and v >= 0
                         else _to_json(v, name))
    for name in kind.wide:
        v = obj.get(name)
        if v is not None and not (type(v) is int and -JS_SAFE_INT <= v <= JS_SAFE_INT):
            obj[name] = _to_json(v, name)
    try:
        data = orjson.dumps(obj, option=_MESH_OPTS)
    except TypeError:  # orjson.JSONEncodeError is one
        return None
    if b"null" in data or data.count(_TIME_KEY) != n_times:
        return None
    return data


def _undecodable(payload: bytes, expected: str) -> bytes:
    return json.dumps({"bytes": len(payload), "data": base64.b64encode(payload).decode("ascii"),
                       "expected": expected}, separators=(",", ":")).encode()


def mesh_json(payload: bytes, expected: str = "") -> tuple[str, dict[str, Any], bytes]:
    """(schema name, JSON schema, JSON bytes) of a msgpack mesh ``payload``;
    ``expected`` names the schema the key implies, for an undecodable payload.

    Any map with a known kind ``k`` is written as that kind, whatever its other
    fields: _to_json's conversion of every value, encoded by ``json.dumps``
    (so a NaN raises ValueError). :func:`_fast_json` writes the same JSON
    values for a message of the usual shape; anything else takes that path."""
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=False)
        kind = _KINDS.get(obj["k"])
        cls = _BY_KIND[obj["k"]] if kind is None else None
    except Exception:  # not msgpack, not a map, unknown kind: kept whole
        return UNDECODABLE, UNDECODABLE_SCHEMA, _undecodable(payload, expected)
    if kind is None:
        kind = _kind(cls)
    data = _fast_json(obj, kind)
    if data is None:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=False)
        data = json.dumps(_to_json(obj), separators=(",", ":"), allow_nan=False).encode()
    return kind.name, kind.schema, data


def _from_json(tp: Any, v: Any, name: str) -> Any:
    origin = typing.get_origin(tp)
    if origin is typing.Union or origin is getattr(__import__("types"), "UnionType"):
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
        origin = typing.get_origin(tp)
    if tp is int:
        if isinstance(v, dict) and set(v) == {"sec", "nsec"}:
            return int(v["sec"]) * NS_PER_S + int(v["nsec"])
        return int(v) if isinstance(v, str) else v
    if tp is bytes and isinstance(v, str):
        return base64.b64decode(v)
    if origin is tuple and isinstance(v, list):
        args = typing.get_args(tp)
        if args and args[-1] is Ellipsis:
            return [_from_json(args[0], x, "") for x in v]
        return [_from_json(a, x, "") for a, x in zip(args, v)]
    if dataclasses.is_dataclass(tp) and isinstance(v, dict):
        return _fields_from_json(tp, v)
    return v


def _fields_from_json(cls: type, obj: dict[str, Any]) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {k: (_from_json(hints[k], v, k) if k in hints else v) for k, v in obj.items()}


M = typing.TypeVar("M", bound=wire.Message)


def decode_logged(cls: type[M], data: bytes) -> M:
    """The message ``cls`` of a logged record: this module's JSON, or the
    msgpack of older logs. Raises skynet.wire.WireError when it is neither."""
    if data[:1] == b"{":
        try:
            obj = json.loads(data)
        except ValueError:
            raise wire.FormatError(cls.KIND, "not a JSON message") from None
        if not isinstance(obj, dict):
            raise wire.FormatError(cls.KIND, "payload is not a map")
        try:
            fields = _fields_from_json(cls, obj)
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise wire.FormatError(cls.KIND, f"not a logged {cls.KIND} ({exc})") from None
        return cls.from_dict(fields)
    return cls.decode(data)
