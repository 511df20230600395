"""Checksums of what FPC stores, and what a damaged file becomes.

:func:`digest` is one SHA-256 over a value tree: dicts (keys in sorted order), lists and
tuples (alike), numpy arrays, :class:`~.frame_arrays.FrameArray` (hashed as the whole
array), :class:`~.frame_arrays.JsonRows` (as its list of lists) and torch tensors
(dtype, shape and raw C-order bytes),
strings, numbers, booleans and None. Every format stores ``"sha256:<hex>"`` of its
content (the JSON minus its ``checksum`` entry; the arrays of an npz; the dict of a
torch file) and refuses a file whose content no longer gives it. See
docs/file_formats.md, "Checksums".
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .frame_arrays import FrameArray, JsonRows

CHECKSUM_KEY = "checksum"
PREFIX = "sha256:"


class DamagedFileWarning(UserWarning):
    """A damaged resume file was set aside and its job starts over."""


def digest(value: Any) -> str:
    """``"sha256:<64 hex>"`` of ``value`` (see the module docstring for what counts)."""
    h = hashlib.sha256()
    _feed(h, value)
    return PREFIX + h.hexdigest()


def _token(h, tag: bytes, payload: bytes) -> None:
    h.update(tag + len(payload).to_bytes(8, "little") + payload)


def _array_head(h, dtype: np.dtype, shape: tuple, nbytes: int) -> None:
    """What precedes an array's raw bytes: its dtype and shape, then their length."""
    _token(h, b"a", f"{dtype.str}{shape}".encode())
    h.update(b"b" + nbytes.to_bytes(8, "little"))


def _feed(h, value: Any) -> None:
    if isinstance(value, dict):
        items = sorted(value.items(), key=lambda kv: (type(kv[0]).__name__, str(kv[0])))
        _token(h, b"d", len(items).to_bytes(8, "little"))
        for key, item in items:
            _feed(h, key)
            _feed(h, item)
    elif isinstance(value, list | tuple):
        _token(h, b"l", len(value).to_bytes(8, "little"))
        for item in value:
            _feed(h, item)
    elif isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise TypeError("object arrays have no checksum")
        data = np.ascontiguousarray(value)  # hashed where it lies: no copy of a take's mesh
        _array_head(h, value.dtype, value.shape, data.nbytes)
        h.update(data.reshape(-1).view(np.uint8) if data.size else b"")
    elif isinstance(value, FrameArray):  # as the whole array, a block at a time
        _array_head(h, value.dtype, value.shape, value.nbytes)
        for _, block in value.blocks():
            h.update(block.reshape(-1).view(np.uint8) if block.size else b"")
    elif isinstance(value, JsonRows):  # as the list of lists it is written as
        _token(h, b"l", len(value).to_bytes(8, "little"))
        for row in value.rows():
            _feed(h, row)
    elif _is_tensor(value):
        _feed_tensor(h, value)
    elif isinstance(value, bool | np.bool_):
        _token(h, b"?", b"1" if value else b"0")
    elif isinstance(value, int | np.integer):
        _token(h, b"i", str(int(value)).encode())
    elif isinstance(value, float | np.floating):
        value = float(value)
        _token(h, b"f", (repr(value) if not math.isfinite(value) else value.hex()).encode())
    elif isinstance(value, str):
        _token(h, b"s", value.encode("utf-8", "surrogatepass"))
    elif isinstance(value, bytes):
        _token(h, b"y", value)
    elif value is None:
        _token(h, b"n", b"")
    else:
        raise TypeError(f"no checksum for a {type(value).__name__}")


def _is_tensor(value: Any) -> bool:
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(value, torch.Tensor)


def _feed_tensor(h, value) -> None:
    import torch

    tensor = value.detach().cpu().contiguous()
    _token(h, b"t", f"{tensor.dtype}{tuple(tensor.shape)}".encode())
    try:
        raw = tensor.numpy().tobytes()
    except TypeError:  # a dtype numpy lacks (bfloat16...): its bytes as uint8
        raw = tensor.reshape(-1).view(torch.uint8).numpy().tobytes()
    _token(h, b"b", raw)


def with_checksum(data: dict) -> dict:
    """A copy of ``data`` with ``"checksum"`` set to the digest of everything else."""
    plain = {k: v for k, v in data.items() if k != CHECKSUM_KEY}
    return {**plain, CHECKSUM_KEY: digest(plain)}


def checksum_matches(data: dict) -> bool:
    """True when ``data["checksum"]`` is the digest of the rest of ``data``."""
    stored = data.get(CHECKSUM_KEY)
    if not isinstance(stored, str):
        return False
    try:
        return stored == digest({k: v for k, v in data.items() if k != CHECKSUM_KEY})
    except TypeError:
        return False


def damaged_path(path: str | Path) -> Path:
    """Where :func:`set_aside` puts ``path``: ``<name>.damaged`` beside it."""
    path = Path(path)
    return path.with_name(path.name + ".damaged")


def set_aside(path: str | Path, reason: str) -> Path:
    """Rename a damaged resume file to ``<name>.damaged`` (replacing an older one) and warn
    (:class:`DamagedFileWarning`, one line) that its job starts over. Returns the new path."""
    path = Path(path)
    target = damaged_path(path)
    os.replace(path, target)
    warnings.warn(
        f"{path}: {reason}; moved it to {target.name} and starting this step over",
        DamagedFileWarning,
        stacklevel=2,
    )
    return target


def show_damaged_file_warnings_as_lines(stream=None) -> None:
    """Print each :class:`DamagedFileWarning` as one line ``fpc: warning: <message>`` on
    ``stream`` (default stderr) instead of Python's two-line form with a source line; other
    warnings are shown as before. For the CLI's entry point."""
    previous = warnings.showwarning
    if getattr(previous, "_fpc_lines", False):
        return

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, DamagedFileWarning):
            out = stream or file or sys.stderr
            out.write(f"fpc: warning: {message}\n")
            out.flush()
            return
        previous(message, category, filename, lineno, file, line)

    show._fpc_lines = True  # type: ignore[attr-defined]
    warnings.showwarning = show
