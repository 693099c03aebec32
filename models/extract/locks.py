"""The extractor's locks: one run per output file and per shard folder, dropped by the kernel when its holder dies."""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

from models._atomic import naming
from models.errors import ModelError

__all__ = ["file_lock", "HELD_LOCK_FDS"]


HELD_LOCK_FDS: set[int] = set()  # closed in forked workers so that a lock dies with its owner


class file_lock(contextlib.AbstractContextManager):  # noqa: N801 - used like a function: ``with file_lock(p, w):``
    """An exclusive ``flock`` on ``path`` (created; removed on release), refused at once if another process holds it.

    The kernel drops the lock when its holder dies, so a killed run never blocks the next one.

    Parameters
    ----------
    path : path
        The lock file.
    what : str
        What it protects, for the refusal message (e.g. ``"output 'm.npz'"``).

    Raises
    ------
    ModelError
        Another live process (or another run in this one) holds the lock.
    """

    def __init__(self, path, what: str) -> None:
        self.path = Path(path)
        self.what = what
        self.fd: int | None = None

    def __enter__(self) -> file_lock:
        import fcntl

        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise
                holder = ""
                with contextlib.suppress(OSError):
                    holder = self.path.read_text(encoding="ascii").strip()
                raise ModelError(f"{self.what} is in use by another extraction"
                                 f"{f' (pid {holder})' if holder else ''}; lock file {str(self.path)!r}") from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:  # else the previous holder removed the file between our open and our lock: try again
                break
            os.close(fd)
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        except OSError as exc:  # a full disk: released as on exit, the error naming the lock file
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            os.close(fd)
            raise naming(exc, self.path) from exc
        self.fd = fd
        HELD_LOCK_FDS.add(fd)
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            HELD_LOCK_FDS.discard(self.fd)
            os.close(self.fd)
            self.fd = None
