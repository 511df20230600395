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
