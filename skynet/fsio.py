"""Durable file writes, shared by every process that must not lose data.

``atomic_write`` writes a file so that a reader (or a process restarted after
a crash or power loss) sees either the whole old content or the whole new
one: the data goes to a temporary name in the same directory, is fsynced,
renamed over the target, and the directory is fsynced so the rename itself
is durable. ``fsync_dir`` makes a directory's entries (a created, renamed or
deleted file) durable.
"""

from __future__ import annotations

import os
import pathlib
import threading

#: Suffix of a temporary file being written; a file left with it was never
#: renamed into place, so a crash interrupted its write and it can be deleted.
TMP_SUFFIX = ".tmp"


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """fsync the directory ``path`` so that its entries survive a power loss."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: str | os.PathLike[str]) -> None:
    """fsync an existing file's content (e.g. one found already written, whose first write a
    crash may have cut short of durable)."""
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())


def tmp_path(path: pathlib.Path) -> pathlib.Path:
    """A temporary name beside ``path``, unique per process and thread, so two
    writers of the same target never write into one temporary file."""
    return path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}{TMP_SUFFIX}")


def atomic_write(path: str | os.PathLike[str], data: bytes | str, *, mode: int | None = None,
                 sync_dir: bool = True) -> pathlib.Path:
    """Write ``data`` to ``path`` atomically and durably; return the path.

    ``mode`` sets the file's permission bits before the rename (e.g. 0o600 for
    a key), so the file is never visible with wider ones. On an OSError
    (ENOSPC, EIO, ...) the temporary file is removed and the error re-raised:
    nothing half-written is left and the old content is untouched.
    """
    path = pathlib.Path(path)
    raw = data.encode() if isinstance(data, str) else data
    tmp = tmp_path(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666 if mode is None else mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    if sync_dir:
        fsync_dir(path.parent)
    return path
