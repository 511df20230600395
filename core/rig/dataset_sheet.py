"""A contact sheet of a rendered dataset: how every identity is framed.

One row per identity, ``columns`` samples spread over the dataset, each image with its
68 landmarks drawn (green; red for any outside the image), so a wrong framing (a head cut
off, a black image, landmarks off the face) shows at a glance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..common.images import contact_sheet, write_png
from .dataset import Dataset, DatasetError
from .shards import sample_block

INSIDE = (40, 230, 60)
OUTSIDE = (240, 40, 40)


def draw_landmarks(image: np.ndarray, landmarks: np.ndarray, radius: int = 1) -> np.ndarray:
    """A copy of ``(H, W, 3)`` uint8 ``image`` with ``(68, 2)`` pixel landmarks as dots."""
    out = np.array(image, np.uint8, copy=True)
    h, w = out.shape[:2]
    for x, y in np.asarray(landmarks, np.float64):
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        inside = 0 <= x <= w and 0 <= y <= h
        cx, cy = int(np.clip(x, 0, w - 1)), int(np.clip(y, 0, h - 1))
        out[max(cy - radius, 0) : cy + radius + 1, max(cx - radius, 0) : cx + radius + 1] = (
            INSIDE if inside else OUTSIDE
        )
    return out


def framing_sheet(dataset: Dataset, columns: int = 4) -> np.ndarray:
    """``(H, W, 3)`` uint8 sheet: identities x ``columns`` finished samples (evenly spread
    over the dataset's samples), landmarks drawn, rows labelled with the identity names."""
    if columns < 1:
        raise ValueError(f"columns must be at least 1, not {columns}")
    missing = set(dataset.missing())
    block = sample_block(dataset.manifest)
    picks = np.unique(np.linspace(block.start, block.stop - 1, columns).round().astype(int))
    landmarks = dataset.landmarks()
    grid = []
    for i in range(len(dataset.identities)):
        row = []
        for s in picks:
            if (i, int(s)) in missing:
                row.append(None)
                continue
            image = dataset.load_image(i, int(s))
            row.append(draw_landmarks(image, landmarks[i, s], max(1, image.shape[0] // 96)))
        grid.append(row)
    if all(cell is None for row in grid for cell in row):
        raise DatasetError(f"{dataset.root}: no rendered images yet; render the dataset first")
    labels = [f"{i} {name}" for i, name in enumerate(dataset.identities)]
    return contact_sheet(grid, row_labels=labels, col_labels=[f"sample {s}" for s in picks])


def write_framing_sheet(dataset: Dataset, path: str | Path, columns: int = 4) -> Path:
    """Write :func:`framing_sheet` as a PNG (atomically); returns ``path``."""
    return write_png(Path(path), framing_sheet(dataset, columns))
