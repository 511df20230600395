"""Small JSON summary beside a motion-model checkpoint (readable without torch).

``MODEL.json``: ``{"format": "fpc-motion-status", "version": 2, "preset", "ablation",
"regions", "image_size", "iteration", "iterations", "losses": {name: value}, "device",
"checksum"}``.
"""

from __future__ import annotations

from pathlib import Path

from ..common.fileio import FormatError, read_json, write_json

STATUS_FORMAT = "fpc-motion-status"
STATUS_VERSION = 2  # 2: checksum


def status_path(model_path: str | Path) -> Path:
    """``MODEL`` -> ``MODEL.json``."""
    model_path = Path(model_path)
    return model_path.with_name(model_path.name + ".json")


def write_status(model_path: str | Path, summary: dict) -> Path:
    """Write the summary of ``model_path`` atomically."""
    return write_json(
        status_path(model_path), {"format": STATUS_FORMAT, "version": STATUS_VERSION, **summary}
    )


def read_status(model_path: str | Path) -> dict | None:
    """The summary of ``model_path``, or None when there is none or it is unreadable or
    damaged (the panel then shows none; the next checkpoint rewrites it)."""
    path = status_path(model_path)
    if not path.is_file():
        return None
    try:
        return read_json(path, STATUS_FORMAT, STATUS_VERSION)
    except (FormatError, OSError):
        return None
