"""Atomic writes and versioned file headers shared by every on-disk format.

Every writer goes through a temporary file in the destination folder followed by
``os.replace``, so a crash or cancel never leaves a half-written file behind.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np


class FormatError(ValueError):
    """A file of the wrong kind or of a version this FPC cannot read."""


def atomic_write(path: str | Path, write: Callable[[io.BufferedWriter], None]) -> Path:
    """Call ``write(f)`` on a temp file next to ``path``, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


@contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """For writers that want a file name (Blender, OpenCV): yield a fresh temp path beside
    ``path`` with the same suffix (the writers pick the format by it), rename it into place
    when the block ends, remove it if the block raises."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # A name that does not exist yet: Blender would back up an existing file as .blend1.
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented JSON atomically."""
    return atomic_write_text(path, json.dumps(data, indent=2) + "\n")


def atomic_save_npy(path: str | Path, array: np.ndarray) -> Path:
    """``np.save`` atomically (no pickled objects)."""
    return atomic_write(path, lambda f: np.save(f, np.asarray(array), allow_pickle=False))


def atomic_save_npz(path: str | Path, **arrays: np.ndarray) -> Path:
    """``np.savez_compressed`` atomically."""
    return atomic_write(path, lambda f: np.savez_compressed(f, **arrays))


def check_header(data: dict, expected_format: str, supported_version: int, source: str) -> None:
    """Refuse ``data`` unless it carries ``format == expected_format`` and a known version."""
    if not isinstance(data, dict) or data.get("format") != expected_format:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise FormatError(f"{source}: not an FPC {expected_format} file (format is {found!r})")
    version = data.get("version")
    if version != supported_version:
        raise FormatError(
            f"{source}: {expected_format} version {version!r} is not supported; this FPC "
            f"reads version {supported_version}. Re-create the file with this FPC."
        )


def read_json(path: str | Path, expected_format: str, supported_version: int) -> dict:
    """Load a versioned JSON file, with clear errors for missing, broken or foreign files."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(f"{path}: not valid JSON ({exc})") from exc
    check_header(data, expected_format, supported_version, str(path))
    return data
