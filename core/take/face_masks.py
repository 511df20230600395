"""Square face crop, black background and region masks (Sec. 4.2-4.3).

One code path for recorded takes and rendered training images: given an image and its
68 iBUG landmarks in pixels, :func:`prepare_face` returns the 256 px crop the models
consume, with everything outside the convex hull of the landmarks set to black, and the
masks of the paper's regions (``core.regions``): the convex hull of each region's
landmarks grown by ``margin`` crop pixels. The face region's mask is the background mask.

Coordinates are continuous pixels (x right, y down, pixel centres at i + 0.5), so a
point maps into the crop as ``(p - (x0, y0)) * size / side``. Crop boxes are
``(x0, y0, x1, y1)`` with integer corners, square, and may extend past the frame:
the outside is padded with black.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common import regions
from ..common.optional import cv2
from ..common.regions import LANDMARK_COUNT

CROP_SIZE = 256
DEFAULT_MARGIN = 10.0  # crop pixels (of 256) by which region hulls grow
# The crop's side is this times the larger side of the landmarks' box, centred on the
# box moved up by CROP_LIFT of its height (the forehead lies above the brow points).
CROP_SCALE = 1.3
CROP_LIFT = 0.06
MASK_REGIONS: tuple[str, ...] = regions.REGIONS


@dataclass
class PreparedFace:
    """A model-ready face: ``image`` (size, size, 3) uint8 RGB, black background;
    ``masks`` region name -> (size, size) bool; ``landmarks`` (68, 2) float32 in crop
    pixels; ``crop_box`` (4,) x0, y0, x1, y1 in source pixels."""

    image: np.ndarray
    masks: dict[str, np.ndarray]
    landmarks: np.ndarray
    crop_box: np.ndarray


def _check_landmarks(landmarks: np.ndarray) -> np.ndarray:
    pts = np.asarray(landmarks, np.float32)
    if pts.shape != (LANDMARK_COUNT, 2):
        raise ValueError(f"expected 68 landmarks of shape (68, 2), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("landmarks contain NaN or infinite values")
    return pts


def crop_box_from_landmarks(landmarks: np.ndarray, scale: float = CROP_SCALE) -> np.ndarray:
    """Square box (4,) float32 x0, y0, x1, y1 (integer corners) centred on the face."""
    pts = _check_landmarks(landmarks)
    lo, hi = pts.min(0), pts.max(0)
    side = max(float(np.max(hi - lo)) * scale, 8.0)
    cx = float(lo[0] + hi[0]) / 2
    cy = float(lo[1] + hi[1]) / 2 - CROP_LIFT * float(hi[1] - lo[1])
    return square_box(cx, cy, side)


# Eye corners and nose: points that stay put when the jaw opens or the brows rise.
STABLE_POINTS = (36, 39, 42, 45, 27, 28, 29, 30, 31, 33, 35)
# Side of the crop in inter-ocular distances (36-45), and the centre's offset below the
# stable points' mean in the same unit: the median of :func:`crop_box_from_landmarks` on
# the resting first frames of 8 real clips (face-mesh landmarks; range 1.95-2.24 / 0.09-0.26).
STABLE_SIDE = 2.05
STABLE_DROP = 0.21


def stable_crop_box(landmarks: np.ndarray) -> np.ndarray:
    """Square box (4,) like :func:`crop_box_from_landmarks`, placed from the eye corners
    and nose only, so its size and position do not follow an opening jaw (a box from all
    68 points grows by up to a quarter with the mouth, and the face shrinks in the crop)."""
    pts = _check_landmarks(landmarks)
    eyes = pts[45] - pts[36]
    iod = max(float(np.hypot(*eyes)), 1e-3)
    down = np.array([-eyes[1], eyes[0]]) / iod  # perpendicular to the eye line, downwards
    centre = pts[list(STABLE_POINTS)].mean(0) + STABLE_DROP * iod * down
    return square_box(float(centre[0]), float(centre[1]), max(STABLE_SIDE * iod, 8.0))


def square_box(cx: float, cy: float, side: float) -> np.ndarray:
    """The square (x0, y0, x1, y1) with integer corners nearest to centre and side px."""
    s = max(int(round(side)), 1)
    x0 = int(round(cx - s / 2))
    y0 = int(round(cy - s / 2))
    return np.array([x0, y0, x0 + s, y0 + s], np.float32)


def crop_image(image: np.ndarray, box: np.ndarray, size: int = CROP_SIZE) -> np.ndarray:
    """Cut ``box`` out of ``image`` (H, W, C), padding outside parts with black, resize
    to (size, size). Area filtering when shrinking, bilinear when enlarging."""
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    side = x1 - x0
    if side <= 0 or y1 - y0 != side:
        raise ValueError(f"crop box {list(box)} is not a square with positive side")
    h, w = image.shape[:2]
    patch = np.zeros((side, side) + image.shape[2:], image.dtype)
    sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if sx1 > sx0 and sy1 > sy0:
        patch[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = image[sy0:sy1, sx0:sx1]
    interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    return cv2.resize(patch, (size, size), interpolation=interp)


def to_crop(points: np.ndarray, box: np.ndarray, size: int = CROP_SIZE) -> np.ndarray:
    """Source pixels -> crop pixels for points (..., 2)."""
    box = np.asarray(box, np.float32)
    return ((np.asarray(points, np.float32) - box[:2]) * (size / (box[2] - box[0]))).astype(
        np.float32
    )


def from_crop(points: np.ndarray, box: np.ndarray, size: int = CROP_SIZE) -> np.ndarray:
    """Crop pixels -> source pixels for points (..., 2)."""
    box = np.asarray(box, np.float32)
    return (np.asarray(points, np.float32) * ((box[2] - box[0]) / size) + box[:2]).astype(
        np.float32
    )


def hull_mask(points: np.ndarray, size: int, margin: float = 0.0) -> np.ndarray:
    """(size, size) bool: the convex hull of ``points`` (n, 2) crop px, grown by
    ``margin`` px (a disc dilation)."""
    pts = np.asarray(points, np.float64)
    mask = np.zeros((size, size), np.uint8)
    # fillConvexPoly treats integer coords as pixel centres; 4 fractional bits of shift.
    fixed = np.round((pts - 0.5) * 16).astype(np.int32)
    hull = cv2.convexHull(fixed)
    cv2.fillConvexPoly(mask, hull, 1, lineType=cv2.LINE_8, shift=4)
    r = int(round(margin))
    if r > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        # Dilated only around the hull (the same pixels: nothing outside its box grows):
        # an eye's box is a twentieth of the crop, and the dilations were 30 % of reading
        # a take's frames for the landmark model.
        x, y, w, h = cv2.boundingRect(hull)  # in 1/16 px
        x0, y0 = max((x >> 4) - r - 1, 0), max((y >> 4) - r - 1, 0)
        x1, y1 = min(((x + w) >> 4) + r + 2, size), min(((y + h) >> 4) + r + 2, size)
        if x1 > x0 and y1 > y0:
            mask[y0:y1, x0:x1] = cv2.dilate(mask[y0:y1, x0:x1], kernel)
    return mask.astype(bool)


def polygon_mask(points: np.ndarray, size: int = CROP_SIZE) -> np.ndarray:
    """(size, size) bool filled polygon (n, 2) crop px (need not be convex): a user's
    region override."""
    mask = np.zeros((size, size), np.uint8)
    fixed = np.round((np.asarray(points, np.float64) - 0.5) * 16).astype(np.int32)
    cv2.fillPoly(mask, [fixed], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def region_masks(
    landmarks_crop: np.ndarray,
    size: int = CROP_SIZE,
    margin: float = DEFAULT_MARGIN,
    face_margin: float = 0.0,
) -> dict[str, np.ndarray]:
    """Masks of every region in ``core.regions.REGIONS`` from crop-pixel landmarks."""
    pts = _check_landmarks(landmarks_crop)
    out = {}
    for name in MASK_REGIONS:
        grow = face_margin if name == regions.FACE else margin
        out[name] = hull_mask(pts[list(regions.REGION_LANDMARKS[name])], size, grow)
    return out


def prepare_face(
    image: np.ndarray,
    landmarks68: np.ndarray,
    size: int = CROP_SIZE,
    margin: float = DEFAULT_MARGIN,
    crop_box: np.ndarray | None = None,
    face_margin: float = 0.0,
) -> PreparedFace:
    """Crop, resize, black out the background and build region masks.

    ``image`` (H, W, 3) uint8 RGB; ``landmarks68`` (68, 2) source px (for renders: the
    exact projected points); ``margin`` and ``face_margin`` in output px. ``crop_box``
    overrides the automatic square (:func:`crop_box_from_landmarks`).
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected an RGB uint8 image (H, W, 3), got {image.dtype} {image.shape}")
    pts = _check_landmarks(landmarks68)
    box = crop_box_from_landmarks(pts) if crop_box is None else np.asarray(crop_box, np.float32)
    crop = crop_image(image, box, size)
    local = to_crop(pts, box, size)
    masks = region_masks(local, size, margin, face_margin)
    crop[~masks[regions.FACE]] = 0
    return PreparedFace(crop, masks, local, box)


def prepare_sequence(
    images: np.ndarray, landmarks: np.ndarray, size: int = CROP_SIZE
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A fixed-camera sequence (one identity's renders, a helmet take) with one crop box.

    ``images`` (N, H, W, 3) uint8 and ``landmarks`` (N, 68, 2) source px -> crops
    (N, size, size, 3) uint8 with black background and region masks region -> (N, size,
    size) bool. The box is :func:`crop_box_from_landmarks` of the median landmarks, so the
    face's motion inside the sequence is kept (a box per frame would grow with an open jaw);
    margins scale with ``size`` (``DEFAULT_MARGIN`` at 256 px).
    """
    landmarks = np.asarray(landmarks, np.float32)
    if len(images) != len(landmarks):
        raise ValueError(f"{len(images)} images but {len(landmarks)} landmark sets")
    if not len(images):
        raise ValueError("an empty sequence has no crop box")
    box = crop_box_from_landmarks(np.median(landmarks, axis=0))
    margin = DEFAULT_MARGIN * size / CROP_SIZE
    faces = [
        prepare_face(im, lm, size, margin, crop_box=box)
        for im, lm in zip(images, landmarks, strict=True)
    ]
    masks = {r: np.stack([f.masks[r] for f in faces]) for r in MASK_REGIONS}
    return np.stack([f.image for f in faces]), masks


def apply_background(images: np.ndarray, face_masks: np.ndarray) -> np.ndarray:
    """Black out (in place) pixels of (B, S, S, 3) images outside (B, S, S) bool masks."""
    images[~face_masks] = 0
    return images


def draw_outlines(image: np.ndarray, masks: dict[str, np.ndarray]) -> np.ndarray:
    """RGB copy of ``image`` with each mask's outline drawn (for previews and sheets)."""
    colours = {
        regions.FACE: (255, 255, 255),
        regions.MOUTH: (255, 64, 64),
        regions.LEFT_EYE: (64, 255, 64),
        regions.RIGHT_EYE: (64, 160, 255),
    }
    out = np.ascontiguousarray(image.copy())
    for name, mask in masks.items():
        contours, _ = cv2.findContours(
            mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        cv2.drawContours(out, contours, -1, colours.get(name, (255, 255, 0)), 1)
    return out
