"""Motion-model checkpoints: versioned, atomic, carrying their config (torch files).

A checkpoint ``MODEL`` is a ``torch.save`` dict with ``format``/``version``, the config,
network and optimizer state, the iteration, RNG states and the loss history. Beside it,
``MODEL.json`` (:mod:`.status`) holds a small summary that Blender's panel reads
without torch.
"""

from __future__ import annotations

import io
from pathlib import Path

import torch

from ..common.fileio import FormatError, atomic_write, check_header
from . import status as status_module

CHECKPOINT_FORMAT = "fpc-motion-model"
# Version 2: the paper's eq. 2 / eq. 3 losses, FOMM's schedule, per-pair random draws.
CHECKPOINT_VERSION = 2


class MotionModelError(ValueError):
    """A checkpoint that cannot be used for what was asked (wrong config, missing)."""


def save_checkpoint(path: str | Path, payload: dict, summary: dict | None = None) -> Path:
    """Write ``payload`` (plus format header) atomically; also the JSON ``summary``."""
    path = Path(path)
    data = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **payload}
    buffer = io.BytesIO()
    torch.save(data, buffer)
    atomic_write(path, lambda f: f.write(buffer.getvalue()))
    if summary is not None:
        status_module.write_status(path, summary)
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """Read a checkpoint (``weights_only=True``); refuses foreign files and other versions."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: motion model not found; train one with `fpc train-motion`"
        )
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many kinds for a file that is not a checkpoint
        raise FormatError(f"{path}: not an FPC motion model ({type(exc).__name__}: {exc})") from exc
    refuse_old_version(data, path)
    check_header(data, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, str(path))
    for key in ("config", "model", "iteration"):
        if key not in data:
            raise FormatError(f"{path}: motion model is missing {key!r}; re-train it with this FPC")
    return data


def refuse_old_version(data, path: Path) -> None:
    """A motion model of an earlier version: refused with the fix (retrain)."""
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        return
    version = data.get("version")
    if isinstance(version, int) and version < CHECKPOINT_VERSION:
        raise FormatError(
            f"{path}: motion model version {version} was trained by an earlier FPC with other "
            f"losses (this FPC reads version {CHECKPOINT_VERSION}); retrain it with "
            "`fpc train-motion ... --out NEW_MODEL` (or delete it and run the same command)"
        )
