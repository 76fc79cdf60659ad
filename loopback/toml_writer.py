"""TOML text of the configs the loopback generates (flat tables of scalars and lists).

A small writer of our own instead of a dependency: tomli-w would do it (and
nested tables), but it would have to be installed wherever a config is
written, which includes the tests and benchmarks of a plain ``[dev]``
install; our configs are one level of ``[section]`` tables of strings,
numbers, booleans and lists of those.
"""

from __future__ import annotations

import json
from typing import Any


def _toml_value(v: Any) -> str:
    """One TOML value: booleans, numbers and lists as themselves, anything
    else as a basic string (JSON's string escapes are valid TOML ones)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))


def toml_text(data: dict[str, Any]) -> str:
    """``data``'s top-level keys, then one ``[table]`` per dict value."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"
