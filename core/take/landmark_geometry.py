"""Geometry of iBUG-68 landmark sequences: a rest frame per half and per-frame similarity
alignment (head roll, scale and position removed on the eye corners and nose).

Measures are taken along the face's own axes in inter-ocular units, so head roll, scale
and position do not change them; frames with NaN (no face) are skipped.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..common.regions import LANDMARK_COUNT


class LandmarkGeometryError(ValueError):
    """Landmarks of the wrong shape, or no usable frame; the message says which."""


def _finite(name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        bad = int((~np.isfinite(arr)).sum())
        raise LandmarkGeometryError(f"{name} has {bad} NaN/inf value(s); fill or drop them first")


_INNER_LIPS = (62, 66)
_MOUTH_CORNERS = (48, 54)
_EYE_CORNERS = (36, 45)
_LIDS = ((37, 41), (38, 40), (43, 47), (44, 46))
_BROWS = tuple(range(17, 27))


def _landmarks(value: object) -> np.ndarray:
    lm = np.asarray(value, np.float64)
    if lm.ndim != 3 or lm.shape[1:] != (LANDMARK_COUNT, 2):
        raise LandmarkGeometryError(f"landmarks must be (T, 68, 2) iBUG-68 points, got {lm.shape}")
    return lm


def auto_rest_frames(landmarks: np.ndarray) -> dict[str, int]:
    """A rest (neutral) frame per half from iBUG-68 landmarks ``(T, 68, 2)`` in px.

    Measures are in inter-ocular units (distance 36-45) along the face's own axes (x along
    36 -> 45, y perpendicular, pointing down the face), so head roll and size do not
    matter:

    * lower: among the frames whose lip gap (62 -> 66) is in the take's lowest 20 %, the
      one whose mouth width (48-54) is closest to the take's median;
    * upper: among the frames whose eye opening (mean of the lid gaps 37-41, 38-40,
      43-47, 44-46) is at least the median (eyes open, no blink), the one whose brow
      height (mean height of 17-26 above the 36-45 line) is closest to the median.

    Frames with a NaN point or a degenerate eye line are skipped. Returns
    ``{"upper": frame, "lower": frame}`` (0-based).
    """
    lm = _landmarks(landmarks)
    if len(lm) == 0:
        raise LandmarkGeometryError("the take has no frames")
    left, right = lm[:, _EYE_CORNERS[0]], lm[:, _EYE_CORNERS[1]]
    axis = right - left
    iod = np.linalg.norm(axis, axis=1)
    valid = np.isfinite(lm).all(axis=(1, 2)) & (iod > 1e-9)
    if not valid.any():
        raise LandmarkGeometryError("no frame has all 68 landmarks: cannot pick a rest frame")
    if not valid.all():  # (a copy of every frame otherwise: 1 kB each)
        lm, left, axis, iod = lm[valid], left[valid], axis[valid], iod[valid]
    ex = axis / iod[:, None]
    ey = np.stack([-ex[:, 1], ex[:, 0]], 1)  # image y is down: ey points down the face

    def down(a: int, b: int) -> np.ndarray:  # signed distance a -> b along ey, in IOD
        return ((lm[:, b] - lm[:, a]) * ey).sum(1) / iod

    lip_gap = down(*_INNER_LIPS)
    width = np.linalg.norm(lm[:, _MOUTH_CORNERS[1]] - lm[:, _MOUTH_CORNERS[0]], axis=1) / iod
    eye_open = np.mean([down(a, b) for a, b in _LIDS], axis=0)
    brow = -(((lm[:, list(_BROWS)] - left[:, None]) * ey[:, None]).sum(2)).mean(1) / iod
    closed = np.flatnonzero(lip_gap <= np.quantile(lip_gap, 0.2))
    lower = closed[np.argmin(np.abs(width[closed] - np.median(width)))]
    opened = np.flatnonzero(eye_open >= np.median(eye_open))
    upper = opened[np.argmin(np.abs(brow[opened] - np.median(brow)))]
    frames = np.flatnonzero(valid)
    return {"upper": int(frames[upper]), "lower": int(frames[lower])}


def fit_similarity(
    points: np.ndarray, reference: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares similarity per frame mapping ``points (T, n, 2)`` onto ``reference (n, 2)``.

    Minimises ``sum_i |s R p_i + t - r_i|^2`` over scale ``s >= 0``, rotation ``R`` (no
    reflection) and translation ``t`` (Umeyama 1991 in 2-D). In complex numbers the
    problem is linear, ``r ~ a p + t`` with ``a = s e^{i theta}``, and its solution is
    ``a = sum conj(p_c) r_c / sum |p_c|^2`` on the centred points, identical to Umeyama's
    SVD solution. Returns ``scale (T,)``, ``rotation (T, 2, 2)``, ``translation (T, 2)``;
    NaN for frames with a NaN point or all points coincident.
    """
    p = np.asarray(points, np.float64)
    r = np.asarray(reference, np.float64)
    if p.ndim != 3 or p.shape[2] != 2 or r.shape != p.shape[1:]:
        raise LandmarkGeometryError(
            f"points must be (T, n, 2) and reference (n, 2), got {p.shape} and {r.shape}"
        )
    if p.shape[1] < 2:
        raise LandmarkGeometryError("a similarity transform needs at least 2 points")
    _finite("reference", r)
    pz = p[..., 0] + 1j * p[..., 1]
    rz = r[:, 0] + 1j * r[:, 1]
    pm = pz.mean(1, keepdims=True)
    rm = rz.mean()
    pc, rc = pz - pm, rz - rm
    energy = (np.abs(pc) ** 2).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (np.conj(pc) * rc).sum(1) / energy
    a[~(energy > 1e-12 * max(1.0, float((np.abs(rc) ** 2).sum())))] = np.nan
    tz = rm - a * pm[:, 0]
    scale = np.abs(a)
    cos, sin = a.real / scale, a.imag / scale
    rot = np.stack([np.stack([cos, -sin], -1), np.stack([sin, cos], -1)], -2)
    return scale, rot, np.stack([tz.real, tz.imag], -1)


def align_to_reference(
    landmarks: np.ndarray,
    reference: np.ndarray,
    anchors: Sequence[int] = (36, 39, 42, 45, 27, 28, 29, 30, 31, 33, 35),
) -> np.ndarray:
    """Landmarks ``(T, 68, 2)`` mapped onto ``reference (68, 2)`` by a per-frame similarity.

    The transform (:func:`fit_similarity`) is fitted on the stable ``anchors`` only (eye
    corners and nose by default) and applied to all 68 points; frames whose anchors have
    a NaN come back all NaN. Units are those of ``reference``.
    """
    lm = _landmarks(landmarks)
    ref = np.asarray(reference, np.float64)
    if ref.shape != (LANDMARK_COUNT, 2):
        raise LandmarkGeometryError(f"reference must be (68, 2), got {ref.shape}")
    idx = list(anchors)
    if len(idx) < 2 or any(not 0 <= i < LANDMARK_COUNT for i in idx):
        raise LandmarkGeometryError(f"anchors must be at least 2 indices in 0..67, got {idx}")
    scale, rot, trans = fit_similarity(lm[:, idx], ref[idx])
    return scale[:, None, None] * np.einsum("tij,tnj->tni", rot, lm) + trans[:, None]
