"""The paper's four facial regions (Sec. 4.2) and their iBUG-68 landmark groups.

Landmark indices follow the iBUG 300-W / Multi-PIE 68-point order (0-based): 0-16 jaw
line, 17-21 and 22-26 the two brows, 27-35 nose, 36-41 and 42-47 the two eyes,
48-59 outer lips, 60-67 inner lips. Points 17-21 and 36-41 are the subject's *right*
brow and eye (image left in a frontal view). Keypoint coordinates everywhere in FPC
are normalised to [-1, 1] (x to the right, y down) over the 256 px face crop, as in
FOMM.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

LANDMARK_COUNT = 68  # points of the iBUG-68 layout every landmark array in FPC uses

UPPER = "upper"
LOWER = "lower"
HALVES: tuple[str, ...] = (UPPER, LOWER)  # the two halves solved separately (Sec. 5.1)

FACE = "face"
MOUTH = "mouth"
LEFT_EYE = "left_eye"
RIGHT_EYE = "right_eye"
REGIONS: tuple[str, ...] = (FACE, MOUTH, LEFT_EYE, RIGHT_EYE)

# Keypoints per region model (paper: 24 for full face and mouth, 12 per eye).
KEYPOINTS_PER_REGION: dict[str, int] = {FACE: 24, MOUTH: 24, LEFT_EYE: 12, RIGHT_EYE: 12}

JAW = tuple(range(0, 17))
RIGHT_BROW = tuple(range(17, 22))
LEFT_BROW = tuple(range(22, 27))
NOSE = tuple(range(27, 36))
RIGHT_EYE_POINTS = tuple(range(36, 42))
LEFT_EYE_POINTS = tuple(range(42, 48))
OUTER_LIPS = tuple(range(48, 60))
INNER_LIPS = tuple(range(60, LANDMARK_COUNT))

# Landmarks whose convex hull (grown by a margin) is each region's mask.
REGION_LANDMARKS: dict[str, tuple[int, ...]] = {
    FACE: tuple(range(LANDMARK_COUNT)),
    MOUTH: OUTER_LIPS + INNER_LIPS,
    LEFT_EYE: LEFT_BROW + LEFT_EYE_POINTS,
    RIGHT_EYE: RIGHT_BROW + RIGHT_EYE_POINTS,
}

# Which regions feed the upper- and lower-half expression encoders (Sec. 5.1).
HALF_REGIONS: dict[str, tuple[str, ...]] = {
    "full": (FACE,),
    UPPER: (LEFT_EYE, RIGHT_EYE),
    LOWER: (MOUTH,),
}


def half_regions(available: Iterable[str]) -> dict[str, tuple[str, ...]]:
    """The regions each half's encoder reads from features with regions ``available``:
    :data:`HALF_REGIONS` where they are all there; a half whose regions a model lacks (a
    single-region landmark model: the No Seg and First Order ablations of Table 1) reads
    the face's keypoints."""
    have = set(available)
    return {
        half: regions if have.issuperset(regions) else (FACE,)
        for half, regions in HALF_REGIONS.items()
    }


def pixels_to_normalised(points: np.ndarray, size: int) -> np.ndarray:
    """Pixel coordinates (x right, y down; pixel centres at i + 0.5) -> [-1, 1]."""
    return np.asarray(points, dtype=np.float32) * (2.0 / size) - 1.0


def normalised_to_pixels(points: np.ndarray, size: int) -> np.ndarray:
    """Inverse of :func:`pixels_to_normalised`."""
    return (np.asarray(points, dtype=np.float32) + 1.0) * (size / 2.0)
