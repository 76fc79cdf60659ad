"""TOML configuration -> frozen dataclasses, then CLI overrides.

One typed dataclass per component. :func:`load` reads a TOML file and builds
the dataclass, checking every key's type; :func:`build` does the same from a
mapping (a TOML table). Errors are :class:`ConfigError`, naming the file, the
key (dotted path) and what was expected. Unknown keys are errors too: a typo
in a config file must not be silently ignored.

Supported field types: ``bool``, ``int``, ``float`` (ints accepted), ``str``,
``pathlib.Path``, ``enum.Enum`` subclasses (by value), ``tuple[T, ...]``,
``tuple[T1, T2]``, ``list[T]``, ``X | None``, ``Literal[...]`` and nested
dataclasses (TOML tables or arrays of tables).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import pathlib
import tomllib
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration problem: which file, which key, what was expected."""

    def __init__(self, file: str | None, key: str, problem: str) -> None:
        self.file = file
        self.key = key
        self.problem = problem
        where = f"{file}: " if file else ""
        super().__init__(f"{where}{key or '<top level>'}: {problem}")


def read_toml(path: str | pathlib.Path) -> dict[str, Any]:
    """Read a TOML file; a missing or malformed file is a ConfigError."""
    p = pathlib.Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(str(p), "", "file not found") from None
    except IsADirectoryError:
        raise ConfigError(str(p), "", "is a directory, expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(p), "", f"not valid TOML ({exc})") from None


def load(cls: type[T], path: str | pathlib.Path, section: str | None = None) -> T:
    """Load dataclass ``cls`` from a TOML file (optionally one ``[section]``)."""
    data: Any = read_toml(path)
    if section is not None:
        if section not in data:
            data = {}
        else:
            data = data[section]
    return build(cls, data, file=str(path), key=section or "")


def build(cls: type[T], data: Any, *, file: str | None = None, key: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, checking every field."""
    if not isinstance(data, Mapping):
        raise ConfigError(file, key, f"expected a table, got {_tname(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        allowed = ", ".join(sorted(fields))
        raise ConfigError(file, _join(key, unknown[0]), f"unknown key (allowed: {allowed})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        sub = _join(key, name)
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], file, sub)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(file, sub, f"missing required key ({_describe(hints[name])})")
    try:
        obj = cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:  # __post_init__ validation
        raise ConfigError(file, key, str(exc)) from None
    return obj


def override(obj: T, **changes: Any) -> T:
    """Return ``obj`` with the non-None ``changes`` applied (CLI flags win)."""
    real = {k: v for k, v in changes.items() if v is not None}
    return dataclasses.replace(obj, **real) if real else obj  # type: ignore[type-var]


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def _tname(v: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "an array", dict: "a table"}.get(type(v), type(v).__name__)


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if tp is bool:
        return "a boolean"
    if tp is int:
        return "an integer"
    if tp is float:
        return "a number"
    if tp is str or tp is pathlib.Path:
        return "a string"
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return "one of " + ", ".join(repr(m.value) for m in tp)
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (tuple, list):
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            return f"an array of {len(args)} values"
        return "an array"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(tp) if a is not type(None))
    if dataclasses.is_dataclass(tp):
        return "a table"
    return str(tp)


def _convert(tp: Any, v: Any, file: str | None, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    bad = ConfigError(file, key, f"expected {_describe(tp)}, got {_tname(v)} {v!r}")
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        for a in non_none:
            try:
                return _convert(a, v, file, key)
            except ConfigError:
                continue
        raise bad
    if tp is Any:
        return v
    if tp is bool:
        if isinstance(v, bool):
            return v
        raise bad
    if tp is int:
        if isinstance(v, int) and not isinstance(v, bool):
            return v
        raise bad
    if tp is float:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            fv = float(v)
            if not math.isfinite(fv):
                raise ConfigError(file, key, f"expected a finite number, got {v!r}")
            return fv
        raise bad
    if tp is str:
        if isinstance(v, str):
            return v
        raise bad
    if tp is pathlib.Path:
        if isinstance(v, str):
            return pathlib.Path(v)
        raise bad
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(v)
        except ValueError:
            raise bad from None
    if origin is typing.Literal:
        if v in args:
            return v
        raise bad
    if origin is tuple:
        if not isinstance(v, list):
            raise bad
        if args and args[-1] is Ellipsis:
            return tuple(_convert(args[0], x, file, f"{key}[{i}]") for i, x in enumerate(v))
        if len(v) != len(args):
            raise ConfigError(file, key, f"expected an array of {len(args)} values, got {len(v)}")
        return tuple(_convert(a, x, file, f"{key}[{i}]") for i, (a, x) in enumerate(zip(args, v)))
    if origin is list:
        if not isinstance(v, list):
            raise bad
        return [_convert(args[0], x, file, f"{key}[{i}]") for i, x in enumerate(v)]
    if origin is dict:
        if not isinstance(v, Mapping):
            raise bad
        return {str(k): _convert(args[1], x, file, f"{key}.{k}") for k, x in v.items()}
    if dataclasses.is_dataclass(tp):
        return build(tp, v, file=file, key=key)
    raise ConfigError(file, key, f"unsupported field type {tp!r}")  # programming error
