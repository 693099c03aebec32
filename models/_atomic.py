"""Atomic file writes: a temporary file in the target folder, then a rename.

A write that fails (a full disk, a file-size limit, no permission) leaves no temporary file, and its ``OSError``
names the file it was writing (the operating system's error for a failed ``write`` names none).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_text_file", "naming"]


def naming(exc: OSError, path) -> OSError:
    """``exc`` with ``path`` as its file name when it names none (same type and errno), else ``exc`` itself.

    ``str()`` of the result reads ``[Errno 27] File too large: 'm.npz'``, the CLI's one error line.
    """
    if exc.filename is not None or exc.errno is None:
        return exc
    return type(exc)(exc.errno, exc.strerror, str(path))


def atomic_write_bytes(path, data: bytes, *, fsync: bool = True) -> Path:
    """Write ``data`` to ``path`` so that ``path`` is either absent, the old file, or complete.

    The parent folder is created if needed; the file gets the usual permissions
    (``0666`` less the umask), not ``mkstemp``'s ``0600``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:
            raise naming(exc, path) from exc
        raise
    return path


def atomic_write_text(path, text: str, *, fsync: bool = False) -> Path:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"), fsync=fsync)


@contextlib.contextmanager
def atomic_text_file(path, *, encoding: str = "utf-8") -> Iterator[TextIO]:
    """A text file handle for ``path`` that is renamed into place when the block ends without an error.

    For files too large to hold in memory at once: written to a temporary file in the target folder (created if
    needed), removed if the block raises, so ``path`` is either absent, the old file, or complete.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding=encoding, newline="\n") as fh:
            yield fh
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:
            raise naming(exc, path) from exc
        raise
