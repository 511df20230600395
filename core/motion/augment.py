"""Pair-consistent augmentation of motion-model training pairs (FOMM's vox setting).

Source and driving frames of a pair get the *same* random change, so the motion between
them is untouched while the appearance varies from pair to pair: the keypoints learn to
ignore skin tone, lighting and camera colour (the sample rig has a handful of identities;
an actor's camera has its own white balance), and a horizontal flip doubles the faces'
layouts. Flipping swaps the left and right eye-and-brow masks, so each region model
keeps the eye that lies on its side of the image.
"""

from __future__ import annotations

import numpy as np

from ..common import regions as R


def flip_pair(
    source: np.ndarray, driving: np.ndarray, masks: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Mirror ``(S, S, 3)`` frames and ``(S, S)`` masks left-right; the eye masks swap
    (when both are there)."""
    both = R.LEFT_EYE in masks and R.RIGHT_EYE in masks
    swap = {R.LEFT_EYE: R.RIGHT_EYE, R.RIGHT_EYE: R.LEFT_EYE} if both else {}
    flipped = {swap.get(r, r): m[:, ::-1] for r, m in masks.items()}
    return source[:, ::-1], driving[:, ::-1], flipped


def colour_params(rng: np.random.Generator, strength: float) -> np.ndarray:
    """Brightness, contrast, saturation and three channel gains ``(6,)``, each a factor
    drawn uniformly in ``[1 - strength, 1 + strength]`` (gains in half that range)."""
    low = np.array([1.0] * 3 + [1.0] * 3) - np.array([strength] * 3 + [strength / 2] * 3)
    high = 2.0 - low
    return rng.uniform(low, high)


def apply_colour(image: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Colour change of a black-background ``(S, S, 3)`` uint8 face; black stays black.

    Order: channel gains, saturation (blend with the grey level), contrast (about the
    face's mean grey) and brightness, then clipped to 0-255.
    """
    brightness, contrast, saturation = params[:3]
    face = image.any(axis=-1)
    x = image.astype(np.float32) * params[3:6]
    grey = x @ np.array([0.299, 0.587, 0.114], np.float32)
    x = grey[..., None] + saturation * (x - grey[..., None])
    mean = float(grey[face].mean()) if face.any() else 0.0
    x = mean + contrast * (x - mean)
    x = np.clip(x * brightness, 0.0, 255.0)
    x[~face] = 0.0
    return (x + 0.5).astype(np.uint8)
