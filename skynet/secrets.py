"""Reading secret files (TLS private keys, MAVLink signing keys).

:func:`read_secret_file` refuses a file that the group or others may read or
write, as ssh does for its keys: a key readable by every account on the
board is not a secret. The error names the file and its mode, never the
contents. Callers must never log what it returns.
"""

from __future__ import annotations

import os
import pathlib
import stat

__all__ = ["SecretFileError", "read_secret_file", "check_secret_file"]


class SecretFileError(PermissionError):
    """A secret file is missing, has the wrong size, or is open to group/others."""


def check_secret_file(path: str | os.PathLike[str]) -> pathlib.Path:
    """Raise :class:`SecretFileError` unless ``path`` is a regular file with no
    group/other permission bits (mode 0600 or 0400); return it as a Path."""
    p = pathlib.Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise SecretFileError(f"{p}: cannot read secret file ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise SecretFileError(f"{p}: secret file is not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise SecretFileError(
            f"{p}: secret file has mode {mode:04o}, readable or writable by group/others; "
            f"run: chmod 600 {p}")
    return p


def read_secret_file(path: str | os.PathLike[str], size: int | None = None) -> bytes:
    """The bytes of secret file ``path`` after :func:`check_secret_file`.

    ``size``: the exact length in bytes expected (e.g. 32 for a MAVLink 2
    signing key); a file of another length raises SecretFileError.
    """
    p = check_secret_file(path)
    data = p.read_bytes()
    if size is not None and len(data) != size:
        raise SecretFileError(f"{p}: secret file holds {len(data)} bytes, expected {size}")
    return data
