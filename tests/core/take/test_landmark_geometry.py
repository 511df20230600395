"""Rest frames per half and similarity alignment of iBUG-68 landmark sequences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpc.core.take.landmark_geometry import (
    LandmarkGeometryError,
    align_to_reference,
    auto_rest_frames,
    fit_similarity,
)

# ------------------------------------------------------------------------- landmarks


def _face() -> np.ndarray:
    """A frontal iBUG-68 face in px: inter-ocular distance (36-45) 40."""
    p = np.zeros((68, 2))
    p[0:17] = np.stack([np.linspace(20, 80, 17), 50 + 30 * np.sin(np.linspace(0, np.pi, 17))], 1)
    p[17:22] = np.stack([np.linspace(28, 46, 5), np.full(5, 30.0)], 1)
    p[22:27] = np.stack([np.linspace(54, 72, 5), np.full(5, 30.0)], 1)
    p[27:31] = np.stack([np.full(4, 50.0), np.linspace(40, 58, 4)], 1)
    p[31:36] = np.stack([np.linspace(44, 56, 5), np.full(5, 62.0)], 1)
    eye = np.array([[0, 0], [4, -3], [8, -3], [12, 0], [8, 3], [4, 3]], float)
    p[36:42] = eye + [30, 40]
    p[42:48] = eye + [58, 40]
    outer = np.array([[0, 0], [4, -3], [8, -4], [12, -4], [16, -4], [20, -3], [24, 0]], float)
    p[48:55] = outer + [38, 80]
    p[55:60] = np.stack([np.linspace(58, 42, 5), np.full(5, 85.0)], 1)
    p[60:65] = np.stack([np.linspace(40, 60, 5), np.full(5, 80.0)], 1)
    p[65:68] = np.stack([np.linspace(56, 44, 3), np.full(3, 80.0)], 1)
    return p


def _pose(face: np.ndarray, angle: float, scale: float, shift) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return scale * face @ np.array([[c, s], [-s, c]]) + np.asarray(shift)


def _spread(rng, t: int, lo: float, hi: float, fixed: dict[int, int]) -> np.ndarray:
    """``t`` distinct values ``linspace(lo, hi, t)`` in random frames, except that frame f
    gets the value of sorted index ``fixed[f]``; the value just below the median is moved
    half a step down, so the one just above it is the unique second closest to it."""
    values = np.linspace(lo, hi, t)
    values[t // 2 - 1] -= 0.5 * (values[1] - values[0])
    out = np.empty(t)
    free = [i for i in range(t) if i not in fixed.values()]
    frames = [f for f in range(t) if f not in fixed]
    out[frames] = values[rng.permutation(free)]
    for f, i in fixed.items():
        out[f] = values[i]
    return out


def test_auto_rest_frames_on_a_synthetic_take():
    rng = np.random.default_rng(5)
    t, mid = 51, 25  # odd: the median is a sample; frames 3 and 25 lose their face
    missing = [3, 25]
    closed = list(range(10, 20))  # the 20 % closest mouths
    lip_gap = rng.uniform(4, 16, t)  # px; inter-ocular 40
    lip_gap[closed] = rng.uniform(0.0, 0.4, len(closed))
    # widths: the median itself on an open mouth (frame 30), the next one on closed frame 13;
    # the missing frames take the extremes so the median over the valid frames stays put
    width = _spread(rng, t, 18, 32, {30: mid, 13: mid + 1, 3: 0, 25: t - 1})
    blink = list(range(2, 8))
    eye = rng.uniform(2.5, 3.4, t)  # half lid gap, px
    eye[blink] = 0.2
    eye[40] = 3.5
    # brows: the median on a blink (frame 4) must not win; frame 40 (eyes open) is next
    brow = _spread(rng, t, -4, 4, {4: mid, 40: mid + 1, 3: 0, 25: t - 1})
    frames = []
    for i in range(t):
        f = _face()
        f[62, 1], f[66, 1] = 80 - lip_gap[i] / 2, 80 + lip_gap[i] / 2
        f[48, 0], f[54, 0] = 50 - width[i] / 2, 50 + width[i] / 2
        for up, lo in ((37, 41), (38, 40), (43, 47), (44, 46)):
            f[up, 1], f[lo, 1] = 40 - eye[i], 40 + eye[i]
        f[17:27, 1] = 30 - brow[i]
        frames.append(_pose(f, rng.uniform(-0.3, 0.3), rng.uniform(0.5, 2), rng.uniform(0, 99, 2)))
    lm = np.stack(frames)
    lm[missing, 40] = np.nan
    assert auto_rest_frames(lm) == {"upper": 40, "lower": 13}
    lm[40, 20] = np.nan  # the upper rest frame lost: another frame, never a NaN one
    assert auto_rest_frames(lm)["upper"] not in (*missing, 40, *blink)


def test_auto_rest_frames_errors():
    with pytest.raises(LandmarkGeometryError, match="no frame"):
        auto_rest_frames(np.full((4, 68, 2), np.nan))
    with pytest.raises(LandmarkGeometryError, match=r"\(T, 68, 2\)"):
        auto_rest_frames(np.zeros((4, 5, 2)))


def test_align_recovers_known_similarity_transforms():
    rng = np.random.default_rng(6)
    ref = _face()
    angles = [0.0, math.pi / 2, -2.5, 0.3]
    scales = [1.0, 2.0, 0.25, 1.7]
    shifts = rng.uniform(-200, 200, (4, 2))
    lm = np.stack([_pose(ref, a, s, t) for a, s, t in zip(angles, scales, shifts, strict=True)])
    np.testing.assert_allclose(
        align_to_reference(lm, ref), np.broadcast_to(ref, lm.shape), atol=1e-4
    )
    scale, rot, trans = fit_similarity(lm, ref)
    np.testing.assert_allclose(scale, 1 / np.array(scales), rtol=1e-6)
    # frame 1 was rotated by +90 deg (and x2): the fit undoes it with -90 deg (and /2)
    np.testing.assert_allclose(rot[1], [[0.0, 1.0], [-1.0, 0.0]], atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0)
    back = scale[:, None, None] * np.einsum("tij,tnj->tni", rot, lm) + trans[:, None]
    np.testing.assert_allclose(back, np.broadcast_to(ref, lm.shape), atol=1e-4)


def test_align_uses_only_the_anchors_and_never_reflects():
    ref = _face()
    moved = _pose(ref, 0.4, 1.3, [10.0, -5.0])
    moved[48:68] += [0.0, 6.0]  # the mouth opens: not an anchor, must not bend the fit
    out = align_to_reference(moved[None], ref)[0]
    anchors = [36, 39, 42, 45, 27, 28, 29, 30, 31, 33, 35]
    np.testing.assert_allclose(out[anchors], ref[anchors], atol=1e-4)
    assert np.abs(out[48:68] - ref[48:68]).max() > 1.0
    mirrored = ref * [-1.0, 1.0]  # a reflection: the best rotation, det +1, shrunk
    scale, rot, _ = fit_similarity(mirrored[None, anchors], ref[anchors])
    assert np.linalg.det(rot[0]) == pytest.approx(1.0)
    assert scale[0] < 1.0


def test_align_nan_frames_and_errors():
    ref = _face()
    lm = np.stack([ref, ref])
    lm[1, 36] = np.nan
    out = align_to_reference(lm, ref)
    np.testing.assert_allclose(out[0], ref, atol=1e-9)
    assert np.isnan(out[1]).all()
    with pytest.raises(LandmarkGeometryError, match=r"reference must be \(68, 2\)"):
        align_to_reference(lm, ref[:10])
    with pytest.raises(LandmarkGeometryError, match="anchors"):
        align_to_reference(lm, ref, anchors=(36,))
    with pytest.raises(LandmarkGeometryError, match="reference has"):
        align_to_reference(lm, np.full((68, 2), np.nan))
