"""Library-pose proposals for a keyframe: the nearest latent codes, kept diverse.

Library poses often come from an animation, where neighbouring frames are nearly the
same pose; six near-copies would waste the proposal grid. Candidates are therefore taken
in order of latent distance and one is skipped when an already accepted proposal lies
within ``min_frame_gap`` frames of it in the library animation (``PoseLibrary.frames``)
or within ``min_weight_distance`` of it in weight space (Euclidean distance over the
half's keys).
"""

from __future__ import annotations

import numpy as np

from ..expression.matching import pairwise_distances

PROPOSALS = 6
MIN_FRAME_GAP = 6.0
MIN_WEIGHT_DISTANCE = 0.15


def propose(
    code: np.ndarray,
    library_codes: np.ndarray,
    library_weights: np.ndarray,
    count: int = PROPOSALS,
    frames: list[float] | np.ndarray | None = None,
    min_frame_gap: float = MIN_FRAME_GAP,
    min_weight_distance: float = MIN_WEIGHT_DISTANCE,
    key_mask: np.ndarray | None = None,
) -> list[int]:
    """Indices of up to ``count`` diverse library poses, nearest first.

    Args:
        code: ``(c,)`` latent code of the keyframe (one half).
        library_codes: ``(M, c)`` codes of the library poses on the target rig.
        library_weights: ``(M, m)`` library weights.
        frames: ``(M,)`` frame of each pose in its source animation, or None.
        key_mask: ``(m,)`` bool, the keys of this half (all keys when None).
    """
    dist = pairwise_distances(np.asarray(code)[None], library_codes)[0]
    weights = np.asarray(library_weights, np.float64)
    if key_mask is not None:
        weights = weights[:, np.asarray(key_mask, bool)]
    frames_arr = None if frames is None else np.asarray(frames, np.float64)
    chosen: list[int] = []
    for j in np.argsort(dist, kind="stable"):
        j = int(j)
        if any(
            _too_close(j, k, weights, frames_arr, min_frame_gap, min_weight_distance)
            for k in chosen
        ):
            continue
        chosen.append(j)
        if len(chosen) == count:
            break
    return chosen


def _too_close(j, k, weights, frames, min_frame_gap, min_weight_distance) -> bool:
    if frames is not None and abs(frames[j] - frames[k]) < min_frame_gap:
        return True
    return float(np.linalg.norm(weights[j] - weights[k])) < min_weight_distance


def neutral_index(library_weights: np.ndarray, tolerance: float = 1e-6) -> int | None:
    """Index of the first all-zero (neutral) pose of ``library_weights (M, m)``, or None."""
    weights = np.asarray(library_weights)
    rest = np.flatnonzero(np.abs(weights).max(axis=1) <= tolerance) if len(weights) else []
    return int(rest[0]) if len(rest) else None
