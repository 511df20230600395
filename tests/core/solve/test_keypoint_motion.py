"""The keypoint motion of the landmark-model path's direct fit, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.solve import keypoint_motion as km


def _features(kp_eye: np.ndarray, kp_mouth: np.ndarray) -> dict:
    def jac(kp):
        return np.tile(np.eye(2, dtype=np.float32), (*kp.shape[:2], 1, 1))

    return {
        "left_eye": (kp_eye.astype(np.float32), jac(kp_eye)),
        "mouth": (kp_mouth.astype(np.float32), jac(kp_mouth)),
    }


def test_spread_is_the_rms_distance_from_the_centroid_over_all_regions():
    # Four points at (+-1, 0) and (0, +-1) (two per region): each is 1 from the centroid.
    eye = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    mouth = np.array([[[0.0, 1.0], [0.0, -1.0]]])
    assert km.keypoint_spread(_features(eye, mouth)) == pytest.approx(1.0)
    # A second frame scaled by 3: the median of 1 and 3 is 2.
    two = _features(np.concatenate([eye, 3 * eye]), np.concatenate([mouth, 3 * mouth]))
    assert km.keypoint_spread(two) == pytest.approx(2.0)
    flat = _features(np.zeros((1, 2, 2)), np.zeros((1, 2, 2)))
    with pytest.raises(km.KeypointMotionError, match="do not spread out"):
        km.keypoint_spread(flat)


def test_offsets_interleave_the_half_regions_and_divide_by_the_spread():
    eye = np.array([[[0.1, 0.2], [0.3, 0.4]]])
    mouth = np.array([[[0.5, 0.6], [0.7, 0.8]]])
    feats = _features(eye, mouth)
    out = km.keypoint_offsets(feats, {"upper": ["left_eye"], "lower": ["mouth"]}, 0.5)
    np.testing.assert_allclose(out["upper"], [[0.2, 0.4, 0.6, 0.8]], rtol=1e-6)
    np.testing.assert_allclose(out["lower"], [[1.0, 1.2, 1.4, 1.6]], rtol=1e-6)
    with pytest.raises(km.KeypointMotionError, match="no right_eye keypoints"):
        km.keypoint_offsets(feats, {"upper": ["right_eye"]}, 1.0)


def test_basis_rows_are_each_key_against_the_neutral_and_zero_for_the_other_half():
    # Neutral, then key 0 (upper) moves the eye's first point by (0.2, 0), key 1 (lower)
    # moves the mouth's second point by (0, -0.4); all relative to some reference (0.1).
    eye = np.full((3, 2, 2), 0.1)
    mouth = np.full((3, 2, 2), 0.1)
    eye[1, 0, 0] += 0.2
    mouth[2, 1, 1] -= 0.4
    eye[2] += 0.05  # the lower key also moves the eyes a little: not the upper basis's row
    basis = km.key_basis(
        _features(eye, mouth), ["upper", "lower"], {"upper": ["left_eye"], "lower": ["mouth"]}, 2.0
    )
    np.testing.assert_allclose(basis["upper"], [[0.1, 0, 0, 0], [0, 0, 0, 0]], atol=1e-7)
    np.testing.assert_allclose(basis["lower"], [[0, 0, 0, 0], [0, 0, 0, -0.2]], atol=1e-7)
    with pytest.raises(km.KeypointMotionError, match="2 single-key renders but 1 key halves"):
        km.key_basis(_features(eye, mouth), ["upper"], {"upper": ["left_eye"]}, 1.0)
