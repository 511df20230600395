"""Motion-model checkpoints: versioned, atomic, carrying their config (torch files).

A checkpoint ``MODEL`` is a ``torch.save`` dict with ``format``/``version``, the config,
network and optimizer state, the iteration, RNG states, the loss history and the
``checksum`` of all of it (:func:`core.common.fileio.save_torch`). Beside it,
``MODEL.json`` (:mod:`.status`) holds a small summary that Blender's panel reads
without torch.
"""

from __future__ import annotations

from pathlib import Path

import torch

from ..common.fileio import FormatError, load_torch, save_torch
from . import status as status_module

CHECKPOINT_FORMAT = "fpc-motion-model"
# 2: the paper's eq. 2 / eq. 3 losses, FOMM's schedule, per-pair random draws;
# 3: a checksum of the whole dict.
CHECKPOINT_VERSION = 3
CHECKPOINT_FIX = (
    "retrain it with `fpc train-motion ... --out NEW_MODEL` (or delete it and run the same command)"
)


class MotionModelError(ValueError):
    """A checkpoint that cannot be used for what was asked (wrong config, missing)."""


def save_checkpoint(path: str | Path, payload: dict, summary: dict | None = None) -> Path:
    """Write ``payload`` (plus format header) atomically; also the JSON ``summary``."""
    path = Path(path)
    save_torch(path, {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **payload})
    if summary is not None:
        status_module.write_status(path, summary)
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """Read a checkpoint (``weights_only=True``); refuses foreign files and other versions
    (:class:`FormatError`) and damaged ones (its subclass ``DamagedFileError``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: motion model not found; train one with `fpc train-motion`"
        )
    data = load_torch(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, CHECKPOINT_FIX, map_location)
    for key in ("config", "model", "iteration"):
        if key not in data:
            raise FormatError(f"{path}: motion model is missing {key!r}; {CHECKPOINT_FIX}")
    return data
