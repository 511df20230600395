"""The landmark motion the direct fit explains, measured the same way on a take and on the
rig (numpy only).

A frame's motion is its 68 points' displacement from the rest face, after a similarity
fitted on points that expressions barely move (the outer eye corners and the nose bridge)
has put the frame onto the rest face, in units of the rest face's inter-ocular distance
(outer eye corners 36-45). Both sides go through :func:`motion_offsets`: the take's frames
against the actor's rest frame, and each shape key at weight 1 against the rig's neutral
(:func:`key_basis`). So the basis and the take agree in alignment and units whatever the
size of the face, its crop or its position; the rig's landmarks are linear in the
weights (to 0.02 px), and a key's basis row predicts its motion on the rig.

Each half reads the points its keys move: the upper half the brows, eyes and nose
(``noseSneer``), the lower half the mouth and the jaw line below the ears (``jawOpen``,
``jawLeft``/``jawRight`` move the chin more than the lips).

Points already frontalised by a 3-D head pose (a face-mesh take, or a rig's projections,
whose head is still) keep their upper half as it is (``frontal``): a similarity on the
anchors would move the brows with the eye corners, which the face mesh drags along with
squints and blinks.
"""

from __future__ import annotations

import numpy as np

from ..common.regions import (
    INNER_LIPS,
    JAW,
    LANDMARK_COUNT,
    LEFT_BROW,
    LEFT_EYE_POINTS,
    LOWER,
    NOSE,
    OUTER_LIPS,
    RIGHT_BROW,
    RIGHT_EYE_POINTS,
    UPPER,
)
from ..take.landmark_geometry import fit_similarity

# Points that expressions move least: the outer eye corners and the nose bridge. Not the
# inner corners (39, 42): the face mesh moves them with squints, frowns and blinks, and
# aligning on them cost lip press and smile (docs/benchmarks.md, "The lower half's
# anchors").
ANCHORS: tuple[int, ...] = (36, 45, 27, 28, 29, 30)
FIT_POINTS: dict[str, tuple[int, ...]] = {
    UPPER: RIGHT_BROW + LEFT_BROW + NOSE[4:] + RIGHT_EYE_POINTS + LEFT_EYE_POINTS,
    LOWER: JAW[3:14] + OUTER_LIPS + INNER_LIPS,
}


class LandmarkMotionError(ValueError):
    """Landmarks of the wrong shape, or a degenerate rest face."""


def _landmarks(name: str, value: object, ndim: int) -> np.ndarray:
    arr = np.asarray(value, np.float64)
    if arr.ndim != ndim or arr.shape[-2:] != (LANDMARK_COUNT, 2):
        want = "(T, 68, 2)" if ndim == 3 else "(68, 2)"
        raise LandmarkMotionError(f"{name} must be {want} iBUG-68 points, got {arr.shape}")
    return arr


def interocular(rest: np.ndarray) -> float:
    """Distance between the outer eye corners (36, 45) of ``rest (68, 2)``, its units."""
    r = _landmarks("rest", rest, 2)
    iod = float(np.linalg.norm(r[45] - r[36]))
    if not np.isfinite(iod) or iod < 1e-9:
        raise LandmarkMotionError("the rest face's outer eye corners coincide or are missing")
    return iod


def motion_offsets(
    landmarks: np.ndarray, rest: np.ndarray, frontal: bool = False
) -> dict[str, np.ndarray]:
    """Half -> ``(T, 2 P)`` float32: each frame of ``landmarks (T, 68, 2)`` put onto
    ``rest (68, 2)`` by a similarity on :data:`ANCHORS`, minus the rest face, over the
    rest's inter-ocular distance; the half's :data:`FIT_POINTS`, (x, y) interleaved.
    ``frontal``: the landmarks are frontalised already, and the upper half is read
    without the similarity (module docstring). Frames with a NaN anchor come back NaN."""
    lm = _landmarks("landmarks", landmarks, 3)
    ref = _landmarks("rest", rest, 2)
    iod = interocular(ref)
    idx = list(ANCHORS)
    scale, rot, trans = fit_similarity(lm[:, idx], ref[idx])
    aligned = scale[:, None, None] * np.einsum("tij,tnj->tni", rot, lm) + trans[:, None]
    read = {UPPER: aligned, LOWER: aligned}
    if frontal:  # NaN anchors give a NaN similarity: such a frame stays NaN here too
        read[UPPER] = np.where(np.isfinite(scale)[:, None, None], lm, np.nan)
    return {
        h: ((read[h][:, list(points)] - ref[list(points)]) / iod)
        .reshape(len(lm), -1)
        .astype(np.float32)
        for h, points in FIT_POINTS.items()
    }


def key_basis(
    single_key_landmarks: np.ndarray, halves: list[str], frontal: bool = False
) -> dict[str, np.ndarray]:
    """Half -> ``(m, 2 P)``: each key's motion at weight 1 (:func:`motion_offsets` of
    ``single_key_landmarks (1 + m, 68, 2)``: the neutral, then key j alone at 1) against
    the neutral; rows of the other half's keys are zero. ``frontal``: as the take's
    (a still head's projections are frontal)."""
    lm = _landmarks("single_key_landmarks", single_key_landmarks, 3)
    if len(halves) != len(lm) - 1:
        raise LandmarkMotionError(f"{len(lm) - 1} single-key poses but {len(halves)} key halves")
    offsets = motion_offsets(lm[1:], lm[0], frontal)
    side = np.asarray(halves)
    return {h: np.where((side == h)[:, None], offsets[h], 0.0) for h in FIT_POINTS}
