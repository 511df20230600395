"""Gaussian smoothing along time, the one definition used by takes (crop boxes and
landmark geometry) and solves (per-key weights)."""

from __future__ import annotations

import numpy as np


def gaussian_smooth(values: np.ndarray, sigma: float) -> np.ndarray:
    """``values (n, k)`` smoothed along n with a Gaussian of ``sigma`` samples, float64.

    The kernel spans ``round(3 sigma)`` samples each side (at least 1); edges are
    reflected (repeated when the sequence is shorter than the kernel). ``sigma <= 0`` or
    fewer than 2 samples: an unchanged copy.
    """
    values = np.asarray(values, np.float64)
    if sigma <= 0 or len(values) < 2:
        return values.copy()
    radius = max(1, int(3 * sigma + 0.5))
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    taps /= taps.sum()
    mode = "reflect" if len(values) > radius else "edge"
    padded = np.pad(values, ((radius, radius), (0, 0)), mode=mode)
    return np.stack(
        [np.convolve(padded[:, j], taps, mode="valid") for j in range(values.shape[1])], 1
    )
