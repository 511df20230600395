"""One process at a time for work that several may start at once (two captures of the same
rig both needing its encoder): an exclusive lock on ``<path>.lock`` held by the operating
system, so a process that dies releases it.

The lock file is left in place (deleting it while another process waits on it would let a
third one in); it is empty and a few bytes of metadata.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .progress import Cancelled

POLL_S = 0.25


def _try_lock(fd: int) -> bool:
    """Take the lock on ``fd`` without waiting; False while another process holds it."""
    try:
        if os.name == "nt":
            import msvcrt

            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        else:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def _unlock(fd: int) -> None:
    if os.name == "nt":
        import msvcrt

        os.lseek(fd, 0, os.SEEK_SET)
        msvcrt.locking(fd, msvcrt.LK_UNLCK, 1)
    else:
        import fcntl

        fcntl.flock(fd, fcntl.LOCK_UN)


@contextmanager
def exclusive(
    path: str | Path,
    waiting: Callable[[], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
    poll_s: float = POLL_S,
) -> Iterator[None]:
    """Hold the lock of ``path`` (the file ``<path>.lock``) for the block. Where another
    process holds it, ``waiting()`` is called once and this waits (raising
    :class:`core.common.progress.Cancelled` when ``should_cancel()`` turns True)."""
    lock = Path(str(path) + ".lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        told = False
        while not _try_lock(fd):
            if not told and waiting is not None:
                waiting()
            told = True
            if should_cancel is not None and should_cancel():
                raise Cancelled(f"cancelled while waiting for {lock}")
            time.sleep(poll_s)
        try:
            yield
        finally:
            _unlock(fd)
    finally:
        os.close(fd)
