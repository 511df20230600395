"""Bounded ridge fit of shape-key weights to landmark offsets (FISTA)."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.solve.landmark_fit import LandmarkFitError, best_rest_frame, fit_weights


def _basis(m: int = 4, d: int = 30, seed: int = 0) -> np.ndarray:
    """A well-conditioned ``(m, d)`` basis: random rows of unit length."""
    b = np.random.default_rng(seed).normal(size=(m, d))
    return b / np.linalg.norm(b, axis=1, keepdims=True)


def test_recovers_known_weights_without_ridge():
    b = _basis()
    w = np.random.default_rng(1).uniform(0.05, 0.95, (6, 4))
    w[0] = 0.0  # the neutral
    w[1, 2] = 1.0  # on the upper bound
    got = fit_weights(w @ b, b, ridge=0.0, sparsity=0.0, iterations=2000)
    assert got.shape == (6, 4) and got.dtype == np.float32
    np.testing.assert_allclose(got, w, atol=1e-4)
    # the default iteration count is enough on a well-conditioned basis
    np.testing.assert_allclose(fit_weights(w @ b, b, ridge=0.0, sparsity=0.0), w, atol=1e-3)


def test_weights_are_clamped_to_unit_interval():
    b = np.eye(3, 5)  # orthonormal: the bounded problem separates per key
    y = np.array([[2.0, -1.0, 0.5, 0.0, 0.0]])
    got = fit_weights(y, b, ridge=0.0, sparsity=0.0, iterations=500)
    np.testing.assert_allclose(got, [[1.0, 0.0, 0.5]], atol=1e-6)
    # any target, however large: the weights never leave [0, 1]
    rng = np.random.default_rng(2)
    got = fit_weights(rng.normal(0, 10, (20, 30)), _basis(), ridge=0.1)
    assert got.min() >= 0.0 and got.max() <= 1.0


def test_ridge_matches_closed_form_where_bounds_are_inactive():
    b = _basis(seed=3) * 2.0
    w = np.random.default_rng(4).uniform(0.3, 0.7, (5, 4))
    y = w @ b
    lam = 0.5
    closed = y @ b.T @ np.linalg.inv(b @ b.T + lam * np.eye(4))  # (B B^T + lam I)^-1 B y
    assert (closed > 0).all() and (closed < 1).all()  # the bounds do not bind
    got = fit_weights(y, b, ridge=lam, iterations=2000)
    np.testing.assert_allclose(got, closed, atol=1e-4)
    # the ridge shrinks towards 0: smaller than the exact weights, more so with a larger lam
    assert (got < w).all()
    assert (fit_weights(y, b, ridge=5.0, sparsity=0.0, iterations=2000) < got).all()


def test_ridge_on_orthonormal_basis_hand_value():
    # one key, |b| = 1: w = y.b / (1 + lam) = 0.8 / 1.5
    b = np.array([[0.6, 0.8]])
    y = np.array([[0.6, 0.8]]) * 0.8
    np.testing.assert_allclose(
        fit_weights(y, b, ridge=0.5, sparsity=0.0, iterations=200), [[0.8 / 1.5]], atol=1e-6
    )


def test_zero_basis_rows_get_weight_zero():
    b = _basis(m=3)
    b = np.vstack([b[:1], np.zeros((1, 30)), b[1:]])  # key 1 moves nothing
    w = np.array([[0.2, 0.9, 0.5, 0.7]])
    y = w @ b
    got = fit_weights(y, b, ridge=0.0, sparsity=0.0, iterations=2000)
    assert got[0, 1] == 0.0
    np.testing.assert_allclose(got[0, [0, 2, 3]], [0.2, 0.5, 0.7], atol=1e-4)


def test_empty_take_gives_empty_weights():
    assert fit_weights(np.zeros((0, 30)), _basis()).shape == (0, 4)


@pytest.mark.parametrize(
    ("offsets", "basis", "match"),
    [
        (np.zeros(30), np.zeros((4, 30)), r"offsets \(30,\) and basis \(4, 30\) must be"),
        (np.zeros((2, 30)), np.zeros((4, 29)), r"\(2, 30\).*\(4, 29\).*\(T, D\) and \(m, D\)"),
        (np.zeros((2, 30)), np.zeros(30), r"must be \(T, D\) and \(m, D\)"),
    ],
)
def test_shape_errors(offsets, basis, match):
    with pytest.raises(LandmarkFitError, match=match):
        fit_weights(offsets, basis)


def test_nan_and_ridge_errors():
    b = _basis()
    y = np.zeros((2, 30))
    y[1, 3] = np.nan
    with pytest.raises(LandmarkFitError, match="NaN; fill missing frames first"):
        fit_weights(y, b)
    bad = b.copy()
    bad[0, 0] = np.nan
    with pytest.raises(LandmarkFitError, match="NaN"):
        fit_weights(np.zeros((2, 30)), bad)
    for ridge in (-0.1, float("nan")):
        with pytest.raises(LandmarkFitError, match="ridge must be zero or positive"):
            fit_weights(np.zeros((2, 30)), b, ridge=ridge)
    assert issubclass(LandmarkFitError, ValueError)


def test_sparsity_hand_value_and_zero_for_a_key_that_barely_helps():
    # one key, |b| = 1, no ridge: w = (y.b - mu) / |b|^2 = 0.8 - 0.05
    b = np.array([[0.6, 0.8]])
    y = np.array([[0.6, 0.8]]) * 0.8
    np.testing.assert_allclose(
        fit_weights(y, b, ridge=0.0, sparsity=0.05, iterations=200), [[0.75]], atol=1e-6
    )
    # a motion smaller than the key's cost leaves the key at exactly 0
    assert fit_weights(y * 0.05, b, ridge=0.0, sparsity=0.05)[0, 0] == 0.0
    with pytest.raises(LandmarkFitError, match="sparsity must be zero or positive"):
        fit_weights(y, b, sparsity=-1.0)


def test_antagonists_are_not_traded():
    # a raise, and a lower that undoes it plus a small side motion e: a raise with a trace
    # of e is explained exactly as more raise and some lower (0.62 and 0.02); the
    # sparsity cost keeps the lower key at 0 and leaves the trace unexplained
    raise_ = np.array([0.0, -1.0, 0.0, -0.8])
    e = np.array([0.5, 0.0, 0.5, 0.0])
    b = np.stack([raise_, -raise_ + e])
    y = (0.6 * raise_ + 0.02 * e)[None]
    exact = fit_weights(y, b, ridge=0.0, sparsity=0.0, iterations=5000)
    np.testing.assert_allclose(exact, [[0.62, 0.02]], atol=1e-3)
    sparse = fit_weights(y, b, ridge=0.0, sparsity=0.02, iterations=5000)
    assert sparse[0, 1] == 0.0 and 0.55 < sparse[0, 0] < 0.6


def test_prior_fills_what_the_landmarks_do_not_see():
    # key 1 is nearly invisible: with a prior its weight follows the prior, key 0 the data
    b = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1e-3]])
    y = np.array([[0.4, 0.0, 0.0]])
    prior = np.array([[0.9, 0.7]])
    got = fit_weights(y, b, ridge=0.01, sparsity=0.0, prior=prior, iterations=3000)
    np.testing.assert_allclose(got[0, 1], 0.7, atol=1e-3)
    np.testing.assert_allclose(got[0, 0], (0.4 + 0.01 * 0.9) / 1.01, atol=1e-4)
    with pytest.raises(LandmarkFitError, match="prior must be finite"):
        fit_weights(y, b, prior=np.zeros((2, 2)))


def test_best_rest_frame_finds_the_neutral_when_the_rest_frame_was_not():
    # weights of a take whose frame 3 (the current rest) has key 0 at 0.4: its motion is
    # measured from there, and frame 7 is the real neutral
    b = _basis(m=4, d=30, seed=5)
    rng = np.random.default_rng(6)
    w = rng.uniform(0.0, 1.0, (40, 4)) * (rng.random((40, 4)) < 0.4)
    w[3] = [0.4, 0.0, 0.0, 0.0]
    w[7] = 0.0
    offsets = (w - w[3]) @ b
    rest = best_rest_frame(offsets, b, ridge=0.001, sparsity=0.0001)
    assert np.allclose(w[rest], 0.0)
    np.testing.assert_allclose(
        fit_weights(offsets - offsets[rest], b, ridge=0.0, sparsity=0.0, iterations=3000),
        w,
        atol=2e-3,
    )
