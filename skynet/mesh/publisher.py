"""A declared publisher on one key with one QoS class."""

from __future__ import annotations

import contextlib
from typing import Any

from .errors import MeshClosed
from .qos import QoS

__all__ = ["Publisher"]


class Publisher:
    """A declared Zenoh publisher on one key with one QoS class."""

    def __init__(self, zpub: Any, key: str, qos: QoS) -> None:
        self._zpub = zpub
        self.key = key
        self.qos = qos
        self.published = 0
        self._closed = False

    def put(self, payload: bytes) -> None:
        """Publish ``payload``. STATE never blocks (drops on congestion);
        CONTROL/BULK may block briefly while the link drains."""
        if self._closed:
            raise MeshClosed(f"publisher {self.key!r} is closed")
        self._zpub.put(payload)
        self.published += 1

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):
                self._zpub.undeclare()
