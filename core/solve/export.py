"""Per-frame shape-key weights as CSV and JSON, in the rig's key order and names.

CSV: a header ``frame,time_s,<key names...>`` then one row per frame (weights with 6
decimals). JSON: ``{"format": "fpc-weights", "version": 2, "key_names": [...],
"frame_start": F, "fps": fps, "weights": [[...], ...], "checksum": "sha256:..."}``. Key
names are written as they are on the rig (ARKit names stay ARKit names). A JSON whose
content no longer matches its checksum, or with weights that are not finite, is refused.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..common.fileio import FormatError, atomic_write, damaged, read_json, write_json
from ..common.frame_arrays import JsonRows

WEIGHTS_FORMAT = "fpc-weights"
WEIGHTS_VERSION = 2  # 2: checksum
WEIGHTS_FIX = "export the weights again (`fpc solve --json`)"


def _check(key_names: list[str], weights: np.ndarray) -> np.ndarray:
    weights = np.asarray(weights, np.float64)
    if weights.ndim != 2 or weights.shape[1] != len(key_names):
        raise ValueError(f"weights {weights.shape} do not match {len(key_names)} key names")
    return weights


def write_weights_csv(
    path: str | Path,
    key_names: list[str],
    weights: np.ndarray,
    frame_start: int = 1,
    fps: float = 24.0,
) -> Path:
    """Write ``weights (T, m)`` as CSV; frames are ``frame_start ... frame_start + T - 1``."""
    weights = _check(key_names, weights)

    def write(handle) -> None:  # a row at a time: an hour of weights is 40 MB of text
        text = io.TextIOWrapper(handle, encoding="utf-8", newline="")
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow(["frame", "time_s", *key_names])
        for i, row in enumerate(weights):
            frame = frame_start + i
            cells = (f"{w:.6f}" for w in row)
            writer.writerow([frame, f"{(frame - frame_start) / fps:.6f}", *cells])
        text.flush()
        text.detach()  # the handle stays open for atomic_write's fsync

    return atomic_write(path, write)


def read_weights_csv(path: str | Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Read what :func:`write_weights_csv` wrote: ``(key_names, frames (T,), weights (T, m))``."""
    path = Path(path)
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    if not rows or rows[0][:2] != ["frame", "time_s"]:
        raise FormatError(f"{path}: not an FPC weights CSV (header must start with frame,time_s)")
    names = rows[0][2:]
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:]], np.float64).reshape(
            -1, len(names) + 2
        )
    except ValueError as exc:
        raise FormatError(f"{path}: not an FPC weights CSV ({exc})") from exc
    if not np.isfinite(data).all():
        raise FormatError(f"{path}: weights CSV holds values that are not finite numbers")
    return names, data[:, 0].astype(int), data[:, 2:].astype(np.float32)


def write_weights_json(
    path: str | Path,
    key_names: list[str],
    weights: np.ndarray,
    frame_start: int = 1,
    fps: float = 24.0,
    head_euler: np.ndarray | None = None,
    eye_euler: np.ndarray | None = None,
) -> Path:
    """Write ``weights (T, m)`` as versioned JSON (6 decimals); optionally the actor's head
    rotation ``head_euler (T, 3)`` degrees (yaw, pitch, roll) as ``"head_euler_deg"``, and
    the eyes' turn ``eye_euler (T, 2, 2)`` degrees (right eye yaw, pitch, left eye yaw,
    pitch; :func:`core.solve.gaze.eye_euler`) as ``"eye_euler_deg"``."""
    weights = _check(key_names, weights)
    data = {
        "format": WEIGHTS_FORMAT,
        "version": WEIGHTS_VERSION,
        "key_names": list(key_names),
        "frame_start": int(frame_start),
        "fps": float(fps),
        "weights": JsonRows(weights, 6),  # written a block of frames at a time
    }
    if head_euler is not None:
        head = np.asarray(head_euler, np.float64)
        if head.shape != (len(weights), 3):
            raise ValueError(f"head_euler {head.shape} does not match {len(weights)} frames")
        data["head_euler_deg"] = JsonRows(np.nan_to_num(head), 3)
    if eye_euler is not None:
        eyes = np.asarray(eye_euler, np.float64)
        if eyes.shape != (len(weights), 2, 2):
            raise ValueError(f"eye_euler {eyes.shape} does not match {len(weights)} frames")
        data["eye_euler_deg"] = JsonRows(np.nan_to_num(eyes.reshape(-1, 4)), 3)
    return write_json(path, data)


def read_eye_euler(path: str | Path) -> np.ndarray | None:
    """The ``(T, 2, 2)`` eye turn (degrees) stored by :func:`write_weights_json`, or None."""
    data = read_json(path, WEIGHTS_FORMAT, WEIGHTS_VERSION, WEIGHTS_FIX)
    eyes = data.get("eye_euler_deg")
    return None if eyes is None else _table(path, eyes, 4).reshape(-1, 2, 2)


def read_head_euler(path: str | Path) -> np.ndarray | None:
    """The ``(T, 3)`` head rotation (degrees) stored by :func:`write_weights_json`, or None."""
    data = read_json(path, WEIGHTS_FORMAT, WEIGHTS_VERSION, WEIGHTS_FIX)
    head = data.get("head_euler_deg")
    return None if head is None else _table(path, head, 3)


def read_weights_json(path: str | Path) -> tuple[list[str], int, float, np.ndarray]:
    """``(key_names, frame_start, fps, weights (T, m) float32)`` from :func:`write_weights_json`."""
    data = read_json(path, WEIGHTS_FORMAT, WEIGHTS_VERSION, WEIGHTS_FIX)
    try:
        names = [str(k) for k in data["key_names"]]
        frame_start, fps = int(data["frame_start"]), float(data["fps"])
    except (KeyError, TypeError, ValueError) as exc:
        raise damaged(path, f"no valid {exc}", WEIGHTS_FIX) from exc
    if not (math.isfinite(fps) and fps > 0):
        raise damaged(path, f"fps {fps}", WEIGHTS_FIX)
    return names, frame_start, fps, _table(path, data.get("weights"), len(names))


def _table(path: Path, rows, columns: int) -> np.ndarray:
    """``rows`` as a finite ``(T, columns)`` float32 array, else :class:`DamagedFileError`."""
    try:
        table = np.asarray(rows, np.float32)
    except (TypeError, ValueError) as exc:
        raise damaged(path, "rows of unequal length or not numbers", WEIGHTS_FIX) from exc
    if table.ndim != 2 or table.shape[1] != columns or not np.isfinite(table).all():
        raise damaged(
            path, f"a table of shape {table.shape}, not finite (T, {columns})", WEIGHTS_FIX
        )
    return table
