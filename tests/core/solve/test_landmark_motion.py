"""Landmark motion measured the same way on a take and on a rig."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.solve.landmark_motion import (
    ANCHORS,
    CONTOUR_WEIGHTS,
    FIT_POINTS,
    LandmarkMotionError,
    contour_metric,
    interocular,
    key_basis,
    motion_offsets,
)
from fpc.core.take.face_detect import TEMPLATE


def _face(scale: float = 120.0) -> np.ndarray:
    return (TEMPLATE * [scale, scale * 1.1] + [40.0, 30.0]).astype(np.float64)


def _similar(points: np.ndarray, scale: float, angle: float, shift) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return scale * points @ np.array([[c, -s], [s, c]]).T + np.asarray(shift)


def test_offsets_in_interocular_units_and_blind_to_pose_and_size():
    rest = _face()
    frame = rest.copy()
    frame[57, 1] += 6.0  # the lower lip drops 6 px
    frame[19, 1] -= 3.0  # a brow rises 3 px
    iod = interocular(rest)
    off = motion_offsets(frame[None], rest, weighed=False)
    lower = off["lower"][0].reshape(-1, 2)
    upper = off["upper"][0].reshape(-1, 2)
    np.testing.assert_allclose(lower[FIT_POINTS["lower"].index(57)], [0.0, 6.0 / iod], atol=1e-9)
    np.testing.assert_allclose(upper[FIT_POINTS["upper"].index(19)], [0.0, -3.0 / iod], atol=1e-9)
    assert np.abs(np.delete(lower, FIT_POINTS["lower"].index(57), 0)).max() < 1e-9
    # the same face, turned, scaled and moved in the image: the same motion, weighed or not
    moved = _similar(frame, 0.7, 0.3, [12.0, -5.0])
    for weighed in (False, True):
        np.testing.assert_allclose(
            motion_offsets(moved[None], rest, weighed=weighed)["lower"],
            motion_offsets(frame[None], rest, weighed=weighed)["lower"],
            atol=1e-9,
        )
    # a face twice the size making the same expression in proportion: the same offsets,
    # weighed or not (the contours' directions do not change with the size)
    big_rest = _similar(rest, 2.0, 0.0, [0.0, 0.0])
    big = _similar(frame, 2.0, 0.0, [0.0, 0.0])
    for weighed in (False, True):
        np.testing.assert_allclose(
            motion_offsets(big[None], big_rest, weighed=weighed)["upper"],
            motion_offsets(frame[None], rest, weighed=weighed)["upper"],
            atol=1e-7,
        )


def _weights(across: float, along: float, tangent) -> np.ndarray:
    t = np.asarray(tangent, np.float64) / np.linalg.norm(tangent)
    n = np.array([-t[1], t[0]])
    return across * np.outer(n, n) + along * np.outer(t, t)


def test_contour_metric_weighs_motion_across_and_along_the_contour():
    """A point of a level brow: a rise (across) counts 1.5 times, a slide (along) half; a
    brow's ends take the tangent to their one neighbour; a tilted lip line turns the
    weights with it; the jaw line counts 0.75 either way; the mouth corners and the eyes
    count as they move; a missing or coinciding neighbour leaves a point unweighed."""
    rest = _face()
    weights = {points[0]: (closed, a, b) for points, closed, a, b in CONTOUR_WEIGHTS}
    assert weights == {
        17: (False, 1.5, 0.5),
        22: (False, 1.5, 0.5),
        48: (True, 1.0, 0.5),
        60: (True, 1.0, 0.5),
        0: (False, 0.75, 0.75),
    }
    level = rest.copy()
    level[17:27, 1] = 100.0  # both brows level
    metric = contour_metric(level)
    for point in (17, 19, 21, 22, 24, 26):  # the ends too: one-sided, still along the brow
        np.testing.assert_allclose(metric[point], [[0.5, 0.0], [0.0, 1.5]], atol=1e-12)
    # the right brow's end 17 takes the direction to 18 alone, its middle 19 from 18 to 20
    bent = level.copy()
    bent[18] += [0.0, -5.0]
    np.testing.assert_allclose(
        contour_metric(bent)[17], _weights(1.5, 0.5, bent[18] - bent[17]), atol=1e-12
    )
    np.testing.assert_allclose(
        contour_metric(bent)[19], _weights(1.5, 0.5, bent[20] - bent[18]), atol=1e-12
    )
    # lips: 57's neighbours 56 -> 58 at 45 degrees; on the closed contours, 61 lies between
    # 60 and 62, 67 between 66 and 60, 59 between 58 and 48
    tilted = rest.copy()
    tilted[58] = tilted[56] + [10.0, 10.0]
    np.testing.assert_allclose(
        contour_metric(tilted)[57], _weights(1.0, 0.5, [1.0, 1.0]), atol=1e-12
    )
    np.testing.assert_allclose(
        contour_metric(rest)[61], _weights(1.0, 0.5, rest[62] - rest[60]), atol=1e-12
    )
    np.testing.assert_allclose(
        contour_metric(rest)[67], _weights(1.0, 0.5, rest[60] - rest[66]), atol=1e-12
    )
    np.testing.assert_allclose(
        contour_metric(rest)[59], _weights(1.0, 0.5, rest[48] - rest[58]), atol=1e-12
    )
    for point in (48, 54, 60, 64, *range(36, 48), *range(27, 36)):
        np.testing.assert_array_equal(contour_metric(rest)[point], np.eye(2))
    for point in range(0, 17):  # the jaw line: 0.75 whichever way it moves
        np.testing.assert_allclose(contour_metric(rest)[point], 0.75 * np.eye(2), atol=1e-12)
    # no tangent (neighbours coincide, or one is missing): the point counts as it moves
    flat, missing = rest.copy(), rest.copy()
    flat[20] = flat[18]
    missing[18] = np.nan
    np.testing.assert_array_equal(contour_metric(flat)[19], np.eye(2))
    assert np.isfinite(contour_metric(missing)).all()
    np.testing.assert_array_equal(contour_metric(missing)[19], np.eye(2))
    # the brow at 19 rises 3 px and slides 2 px: the fit sees 1.5 x the rise, 0.5 x the slide
    frame = level.copy()
    frame[19] += [2.0, -3.0]
    iod = interocular(level)
    upper = motion_offsets(frame[None], level)["upper"][0].reshape(-1, 2)
    np.testing.assert_allclose(
        upper[FIT_POINTS["upper"].index(19)], [0.5 * 2.0 / iod, -1.5 * 3.0 / iod], atol=1e-7
    )
    # one half alone, as a calibration measures each from its own rest face: the same
    lower = motion_offsets(frame[None], level, halves=("lower",))
    assert list(lower) == ["lower"]
    np.testing.assert_array_equal(lower["lower"], motion_offsets(frame[None], level)["lower"])
    # a rig's basis is weighed on its own neutral, as a take is on its rest face
    basis = key_basis(np.stack([level, frame]), ["upper"])
    np.testing.assert_allclose(basis["upper"][0], upper.reshape(-1), atol=1e-6)


def test_frontal_upper_half_is_read_without_the_anchors_similarity():
    """A squint drags the eye corners (anchors) down 2 px with the brows still: aligned on
    the anchors, the brows would seem to rise; read frontal, they stay. The lower half is
    aligned either way."""
    rest = _face()
    frame = rest.copy()
    frame[[36, 39, 42, 45], 1] += 2.0
    frame[57, 1] += 6.0
    upper = FIT_POINTS["upper"]
    aligned = motion_offsets(frame[None], rest)
    frontal = motion_offsets(frame[None], rest, frontal=True)
    iod = interocular(rest)
    brows = frontal["upper"][0].reshape(-1, 2)[[upper.index(i) for i in range(17, 27)]]
    np.testing.assert_allclose(brows, 0.0, atol=1e-9)
    corner = frontal["upper"][0].reshape(-1, 2)[upper.index(36)]
    np.testing.assert_allclose(corner, [0.0, 2.0 / iod], atol=1e-9)
    seeming = aligned["upper"][0].reshape(-1, 2)[[upper.index(i) for i in range(17, 27)], 1]
    assert (seeming < -0.5 / iod).all()  # the similarity lifted the still brows
    np.testing.assert_array_equal(frontal["lower"], aligned["lower"])
    # a frame without its anchors stays NaN; a rig's basis reads as the take does
    missing = frame.copy()
    missing[27] = np.nan
    assert np.isnan(motion_offsets(missing[None], rest, frontal=True)["upper"]).all()
    basis = key_basis(np.stack([rest, frame]), ["upper"], frontal=True)
    np.testing.assert_allclose(basis["upper"][0], frontal["upper"][0], atol=1e-6)


def test_fit_points_cover_brows_eyes_nose_mouth_and_chin_but_not_anchors_twice():
    assert set(range(17, 27)) <= set(FIT_POINTS["upper"])
    assert set(range(36, 48)) <= set(FIT_POINTS["upper"])
    assert set(range(48, 68)) <= set(FIT_POINTS["lower"])
    assert 8 in FIT_POINTS["lower"]  # the chin: jawOpen moves it more than the lips
    assert not set(FIT_POINTS["upper"]) & set(FIT_POINTS["lower"])
    assert all(a in range(27, 48) for a in ANCHORS)


def test_key_basis_rows_per_half():
    neutral = _face()
    jaw, brow = neutral.copy(), neutral.copy()
    jaw[[8, 57, 66], 1] += 8.0
    brow[17:22, 1] -= 4.0
    basis = key_basis(np.stack([neutral, jaw, brow]), ["lower", "upper"])
    np.testing.assert_array_equal(basis["upper"][0], 0.0)  # the jaw key is a lower key
    np.testing.assert_array_equal(basis["lower"][1], 0.0)
    np.testing.assert_allclose(basis["lower"][0], motion_offsets(jaw[None], neutral)["lower"][0])
    assert basis["upper"][1].reshape(-1, 2)[:5, 1].max() < 0  # the brow rises (-y)


def test_errors():
    rest = _face()
    with pytest.raises(LandmarkMotionError, match=r"landmarks must be \(T, 68, 2\)"):
        motion_offsets(rest, rest)
    with pytest.raises(LandmarkMotionError, match=r"rest must be \(68, 2\)"):
        motion_offsets(rest[None], rest[None])
    flat = rest.copy()
    flat[45] = flat[36]
    with pytest.raises(LandmarkMotionError, match="outer eye corners coincide"):
        motion_offsets(rest[None], flat)
    with pytest.raises(LandmarkMotionError, match="2 single-key poses but 1 key halves"):
        key_basis(np.stack([rest, rest, rest]), ["upper"])
