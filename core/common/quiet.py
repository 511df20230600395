"""Silencing native libraries that print on the process's own file descriptors (Blender's
"Saved: ..." per render, MediaPipe's start-up log lines), which Python cannot redirect."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def quiet_descriptor(fd: int) -> Iterator[None]:
    """Send file descriptor ``fd`` (1 stdout, 2 stderr) to the null device inside the block."""
    (sys.stdout if fd == 1 else sys.stderr).flush()
    try:
        saved = os.dup(fd)
    except OSError:  # no usable descriptor (e.g. a GUI Blender on Windows)
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        _flush_c_streams()  # C stdio may still hold the silenced text in its buffer
        os.dup2(saved, fd)
        os.close(saved)


def _flush_c_streams() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # no C library to ask (e.g. Windows)
        pass
