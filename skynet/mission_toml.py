"""TOML text of a mission table (docs/mission-file.md): what ``skynet mission random`` writes.

A mission has what loopback/toml_writer.py does not handle: arrays of
tables (``[[obstacle]]``), a table inside a table (``[inspection]`` with
``[[inspection.surface]]``) and lists of lists (polygons, offsets). This
emitter covers exactly TOML's tables, arrays of tables, strings, booleans,
integers, finite or non-finite floats and (nested) arrays of those; the
tests read its output back with ``tomllib`` and compare. Our own rather than
``tomli-w``: a mission is written by a generator and the tests, never on a
drone, and forty lines do not justify one more base dependency on every
vehicle's install.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

#: A key TOML accepts without quotes.
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
#: Characters a TOML basic string must escape, and how.
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _string(s: str) -> str:
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(k: str) -> str:
    return k if _BARE_KEY.fullmatch(k) else _string(k)


def value(v: Any) -> str:
    """One TOML value (an inline array for a list)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, Sequence):
        return "[" + ", ".join(value(x) for x in v) + "]"
    raise TypeError(f"no TOML value for {type(v).__name__} {v!r}")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, Sequence) and not isinstance(v, str) and len(v) > 0 \
        and all(isinstance(x, Mapping) for x in v)


def _table(path: list[str], t: Mapping[str, Any], header: str | None, lines: list[str]) -> None:
    """``t``'s scalars under ``header``, then its sub-tables and arrays of tables."""
    if header is not None:
        lines.append("")
        lines.append(header)
    for k, v in t.items():
        if not isinstance(v, Mapping) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {value(v)}")
    for k, v in t.items():
        sub = path + [_key(k)]
        if isinstance(v, Mapping):
            _table(sub, v, f"[{'.'.join(sub)}]", lines)
        elif _is_table_array(v):
            for item in v:
                _table(sub, item, f"[[{'.'.join(sub)}]]", lines)


def toml_document(doc: Mapping[str, Any], comment: str = "") -> str:
    """The TOML text of ``doc`` (nested mappings become tables, lists of
    mappings arrays of tables), ``comment`` as leading ``#`` lines."""
    lines = [("# " + c).rstrip() for c in comment.splitlines()] if comment else []
    _table([], doc, None, lines)
    return "\n".join(lines).lstrip("\n") + "\n"
