"""Errors of the mesh: every one a :class:`MeshError`."""

from __future__ import annotations

__all__ = ["MeshError", "MeshOpenError", "InsecureEndpoint", "MeshClosed", "QueryTimeout", "RemoteError"]


class MeshError(RuntimeError):
    """Base class of mesh errors."""


class MeshOpenError(MeshError):
    """The session could not be opened (bad config, timeout, unreachable router)."""


class InsecureEndpoint(MeshOpenError, ValueError):
    """The configuration exposes an unauthenticated endpoint to the network
    (also a ValueError: bad input, refused when a config file is loaded)."""


class MeshClosed(MeshError):
    """The mesh (or the entity) is closed."""


class QueryTimeout(MeshError):
    """Nobody replied to a query before its timeout (or nobody serves the key)."""

    def __init__(self, key: str, timeout_s: float) -> None:
        self.key = key
        self.timeout_s = timeout_s
        super().__init__(f"no reply for {key!r} within {timeout_s:g} s")


class RemoteError(MeshError):
    """The queryable answered with an error reply; ``message`` is its text."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        self.message = message
        super().__init__(f"{key}: remote error: {message}")
