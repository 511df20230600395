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

The points of the brows and the lips lie on contours, and a detector places them along
the contour loosely: they slide along it from frame to frame and from face to face
(semi-landmarks), while their motion across it is the expression. So each such point's
motion is weighed along the normal and the tangent of its contour on the rest face
(:data:`CONTOUR_WEIGHTS`), the same way on the take and on the rig.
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
# (points along the contour, closed, weight across it, weight along it), measured on the 16
# shared recordings and the ground-truth renders together (docs/benchmarks.md, "Points that
# slide along their contour"). Brows: across counts 1.5 times, so that the eyes' larger
# motion (blinks, squints), which the rig's lids never quite match, leaks less into the
# brow keys; along counts half. Lips: along counts half. The jaw line, the face mesh's
# least certain contour, counts 0.75 either way: less of its motion is explained by
# mouth keys that do not move (false activation on the renders 0.0202 -> 0.0194, ICT),
# and the clips lose nothing; at 0.5, or half along it, the lip press is lost. The eyes
# are left as they are: weighed, they cost the lids on the renders.
CONTOUR_WEIGHTS: tuple[tuple[tuple[int, ...], bool, float, float], ...] = (
    (RIGHT_BROW, False, 1.5, 0.5),
    (LEFT_BROW, False, 1.5, 0.5),
    (OUTER_LIPS, True, 1.0, 0.5),
    (INNER_LIPS, True, 1.0, 0.5),
    (JAW, False, 0.75, 0.75),
)
# Where a closed contour turns too sharply to have a tangent: the mouth corners, whose
# motion is counted as it is in every direction.
CORNERS: tuple[int, ...] = (48, 54, 60, 64)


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


def _contour_neighbours() -> tuple[np.ndarray, ...]:
    """``(points, before, after, across, along)``, one entry per weighed point of
    :data:`CONTOUR_WEIGHTS` (not the :data:`CORNERS`): its neighbours on the contour
    (itself at the ends of an open one) and its two weights."""
    rows = []
    for points, closed, across, along in CONTOUR_WEIGHTS:
        n = len(points)
        for k, point in enumerate(points):
            if point in CORNERS:
                continue
            if closed:
                before, after = points[(k - 1) % n], points[(k + 1) % n]
            else:
                before, after = points[max(k - 1, 0)], points[min(k + 1, n - 1)]
            rows.append((point, before, after, across, along))
    columns = list(zip(*rows, strict=True))
    return tuple(np.array(c, np.int64 if i < 3 else np.float64) for i, c in enumerate(columns))


_NEIGHBOURS = _contour_neighbours()


def contour_metric(rest: np.ndarray) -> np.ndarray:
    """``(68, 2, 2)``: for each point of ``rest (68, 2)``, the symmetric matrix
    ``a n n^T + b t t^T`` that weighs its motion across (``n``) and along (``t``) its
    contour on the rest face, by :data:`CONTOUR_WEIGHTS` ``(a, b)``; the identity for the
    points of no weighed contour and for :data:`CORNERS`. The tangent at a point is the
    direction from its neighbour before to its neighbour after (one-sided at the ends of
    an open contour). A tangent of zero length (coinciding neighbours) counts as none."""
    ref = _landmarks("rest", rest, 2)
    points, before, after, across, along = _NEIGHBOURS
    tangent = ref[after] - ref[before]
    length = np.linalg.norm(tangent, axis=1)
    ok = np.isfinite(length) & (length > 1e-9)
    t = tangent[ok] / length[ok, None]
    n = np.stack([-t[:, 1], t[:, 0]], 1)
    out = np.broadcast_to(np.eye(2), (LANDMARK_COUNT, 2, 2)).copy()
    across_nn = across[ok, None, None] * np.einsum("pi,pj->pij", n, n)
    along_tt = along[ok, None, None] * np.einsum("pi,pj->pij", t, t)
    out[points[ok]] = across_nn + along_tt
    return out


def motion_offsets(
    landmarks: np.ndarray,
    rest: np.ndarray,
    frontal: bool = False,
    weighed: bool = True,
    halves: tuple[str, ...] = tuple(FIT_POINTS),
) -> dict[str, np.ndarray]:
    """Half -> ``(T, 2 P)`` float32: each frame of ``landmarks (T, 68, 2)`` put onto
    ``rest (68, 2)`` by a similarity on :data:`ANCHORS`, minus the rest face, over the
    rest's inter-ocular distance; the half's :data:`FIT_POINTS`, (x, y) interleaved.
    ``frontal``: the landmarks are frontalised already, and the upper half is read
    without the similarity (module docstring). ``weighed``: each point's motion weighed
    across and along its contour (:func:`contour_metric`); False: as it is. ``halves``:
    the halves to measure (a calibration measures each from its own rest face). Frames
    with a NaN anchor come back NaN."""
    lm = _landmarks("landmarks", landmarks, 3)
    ref = _landmarks("rest", rest, 2)
    iod = interocular(ref)
    idx = list(ANCHORS)
    scale, rot, trans = fit_similarity(lm[:, idx], ref[idx])
    aligned = scale[:, None, None] * np.einsum("tij,tnj->tni", rot, lm) + trans[:, None]
    read = {UPPER: aligned, LOWER: aligned}
    if frontal:  # NaN anchors give a NaN similarity: such a frame stays NaN here too
        read[UPPER] = np.where(np.isfinite(scale)[:, None, None], lm, np.nan)
    metric = contour_metric(ref) if weighed else None
    out = {}
    for h in halves:
        points = FIT_POINTS[h]
        motion = (read[h][:, list(points)] - ref[list(points)]) / iod
        if metric is not None:
            motion = np.einsum("pij,tpj->tpi", metric[list(points)], motion)
        out[h] = motion.reshape(len(lm), -1).astype(np.float32)
    return out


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
