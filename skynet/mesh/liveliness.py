"""Liveliness: a declared :class:`Token` and the :class:`LivelinessEvent`
a liveliness subscription yields when a token appears or vanishes."""

from __future__ import annotations

import contextlib
import dataclasses
from typing import Any

__all__ = ["LivelinessEvent", "Token"]


@dataclasses.dataclass(frozen=True, slots=True)
class LivelinessEvent:
    """A liveliness token appeared (``alive``) or vanished; ``t_ns`` local UTC."""

    key: str
    alive: bool
    t_ns: int


class Token:
    """A liveliness token; ``close()`` (or the session's end) withdraws it."""

    def __init__(self, ztok: Any, key: str) -> None:
        self._ztok = ztok
        self.key = key
        self._closed = False

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):
                self._ztok.undeclare()

    def __enter__(self) -> Token:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
