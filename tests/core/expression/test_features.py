"""Rest-face references of keypoint sequences (core.features)."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.expression import features as ft


def _features(kp: np.ndarray) -> ft.Features:
    jac = np.broadcast_to(np.eye(2, dtype=np.float32), kp.shape[:2] + (2, 2)).copy()
    return {"face": (kp.astype(np.float32), jac)}


def test_rest_frame_subtracts_that_frame_and_keeps_jacobians():
    kp = np.array(
        [[[0.0, 0.0], [1.0, 1.0]], [[0.5, 0.0], [1.0, 2.0]], [[2.0, 2.0], [3.0, 3.0]]],
        np.float32,
    )
    out = ft.relative_to_rest(_features(kp), rest_frame=1)
    rel, jac = out["face"]
    expected = np.array(
        [[[-0.5, 0.0], [0.0, -1.0]], [[0.0, 0.0], [0.0, 0.0]], [[1.5, 2.0], [2.0, 1.0]]],
        np.float32,
    )
    np.testing.assert_allclose(rel, expected)
    np.testing.assert_array_equal(jac, _features(kp)["face"][1])


def test_no_rest_frame_is_the_median_reference():
    kp = np.random.default_rng(0).normal(size=(7, 4, 2)).astype(np.float32)
    a = ft.relative_to_rest(_features(kp))["face"][0]
    b = ft.relative_to_median(_features(kp))["face"][0]
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(np.median(a, axis=0), 0.0, atol=1e-6)


def test_bad_rest_frames_are_refused_clearly():
    kp = np.zeros((3, 2, 2), np.float32)
    with pytest.raises(ft.FeatureError, match="outside the sequence of 3 frames"):
        ft.relative_to_rest(_features(kp), rest_frame=3)
    kp[1] = np.nan
    with pytest.raises(ft.FeatureError, match="rest frame 1 has no face"):
        ft.relative_to_rest(_features(kp), rest_frame=1)


def _diag(*pairs) -> np.ndarray:
    return np.stack([np.diag(p) for p in pairs]).astype(np.float32)[:, None]  # (N, 1, 2, 2)


def test_jacobians_become_relative_to_the_reference():
    """FOMM's relative motion: J @ inv(J_ref), for the rest frame and for the median."""
    kp = np.zeros((3, 1, 2), np.float32)
    jac = _diag((1.0, 1.0), (2.0, 1.0), (4.0, 1.0))
    rest = ft.relative_to_rest({"face": (kp, jac)}, rest_frame=0)["face"][1]
    np.testing.assert_allclose(rest, _diag((1.0, 1.0), (2.0, 1.0), (4.0, 1.0)))
    median = ft.relative_to_median({"face": (kp, jac)})["face"][1]  # median diag(2, 1)
    np.testing.assert_allclose(median, _diag((0.5, 1.0), (1.0, 1.0), (2.0, 1.0)))

    def rotation(deg):
        c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
        return np.array([[c, -s], [s, c]], np.float32)

    turned = np.stack([rotation(10.0), rotation(30.0)])[:, None]
    rel = ft.relative_to_rest({"face": (kp[:2], turned)}, rest_frame=-1)["face"][1]
    np.testing.assert_allclose(rel[0, 0], rotation(-20.0), atol=1e-6)
    np.testing.assert_allclose(rel[1, 0], np.eye(2), atol=1e-6)


def test_singular_reference_jacobian_is_refused():
    kp = np.zeros((2, 1, 2), np.float32)
    jac = np.zeros((2, 1, 2, 2), np.float32)
    with pytest.raises(ft.FeatureError, match="reference Jacobian is singular"):
        ft.relative_to_rest({"face": (kp, jac)}, rest_frame=0)


def _region_features(n: int, k: int, offset: float) -> tuple[np.ndarray, np.ndarray]:
    kp = np.arange(n * k * 2, dtype=np.float32).reshape(n, k, 2) + offset
    jac = np.broadcast_to(np.eye(2, dtype=np.float32) * (1 + offset), (n, k, 2, 2)).copy()
    return kp, jac


def test_combine_puts_the_first_sets_points_before_the_second_per_region():
    first = {"face": _region_features(3, 4, 0.0), "mouth": _region_features(3, 2, 0.0)}
    second = {"face": _region_features(3, 5, 100.0), "mouth": _region_features(3, 1, 100.0)}
    both = ft.combine(first, second)
    assert both["face"][0].shape == (3, 9, 2) and both["face"][1].shape == (3, 9, 2, 2)
    np.testing.assert_array_equal(both["face"][0][:, :4], first["face"][0])
    np.testing.assert_array_equal(both["face"][0][:, 4:], second["face"][0])
    np.testing.assert_array_equal(both["mouth"][1][:, 2:], second["mouth"][1])
    # the encoder's flat input: all keypoints, then all Jacobians, of the combined points
    flat = ft.flatten_features(both, ["face"])
    assert flat.shape == (3, 6 * 9)
    np.testing.assert_array_equal(flat[:, 8:18], second["face"][0].reshape(3, 10))


def test_combine_refuses_other_regions_or_frames():
    face = {"face": _region_features(3, 4, 0.0)}
    with pytest.raises(ft.FeatureError, match="different regions"):
        ft.combine(face, {"mouth": _region_features(3, 4, 0.0)})
    with pytest.raises(ft.FeatureError, match="3 samples against 2"):
        ft.combine(face, {"face": _region_features(2, 4, 0.0)})


def test_at_frames_interpolates_between_known_frames_and_holds_the_ends():
    frames = np.array([1, 3, 4])
    values = np.array([[0.0, 10.0], [2.0, 30.0], [5.0, 0.0]], np.float32)
    out = ft.at_frames(frames, values, 6)
    expected = [[0, 10], [0, 10], [1, 20], [2, 30], [5, 0], [5, 0]]
    np.testing.assert_allclose(out, expected)
    assert out.dtype == np.float32
    feats = ft.features_at_frames(frames, {"face": _region_features(3, 2, 0.0)}, 6)
    assert feats["face"][0].shape == (6, 2, 2) and feats["face"][1].shape == (6, 2, 2, 2)
    np.testing.assert_allclose(feats["face"][0][2], feats["face"][0][[1, 3]].mean(axis=0))
    with pytest.raises(ft.FeatureError, match="one per frame"):
        ft.at_frames(frames[:2], values, 6)
