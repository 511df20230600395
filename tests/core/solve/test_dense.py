"""Tests of the dense solve: kNN regression, halves, One-Euro filter, keyframes, landmarks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpc.core.solve.dense import (
    DenseSolveError,
    OneEuro,
    apply_keyframes,
    dense_solve,
    estimate_lag,
    filter_weights,
    knn_regress,
    one_euro,
)

FPS = 30.0

# ------------------------------------------------------------------------ knn_regress


@pytest.mark.parametrize("kernel", ["gaussian", "inverse"])
def test_exact_hit_returns_that_examples_weights(kernel):
    rng = np.random.default_rng(0)
    codes = rng.normal(size=(200, 8)) * 3.0 + 50.0  # offset: exercises the centring
    weights = rng.uniform(size=(200, 5))
    out = knn_regress(codes[[3, 77, 199]], codes, weights, k=16, kernel=kernel)
    assert out.dtype == np.float32 and out.shape == (3, 5)
    np.testing.assert_allclose(out, weights[[3, 77, 199]], atol=1e-6)


def test_exact_hit_on_duplicated_examples_is_their_mean():
    codes = np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 0.0]])
    weights = np.array([[0.2], [0.6], [1.0]])
    np.testing.assert_allclose(knn_regress([[0.0, 0.0]], codes, weights, k=3), [[0.4]])


@pytest.mark.parametrize("kernel", ["gaussian", "inverse"])
def test_midpoint_of_two_examples_is_their_mean(kernel):
    codes = np.array([[0.0, 0.0], [2.0, 0.0], [50.0, 50.0]])
    weights = np.array([[0.0, 1.0], [1.0, 0.0], [0.3, 0.3]])
    out = knn_regress([[1.0, 0.0]], codes, weights, k=2, kernel=kernel)
    np.testing.assert_allclose(out, [[0.5, 0.5]], atol=1e-7)
    # k > N: all examples, still the mean of the two equidistant ones with only two
    np.testing.assert_allclose(
        knn_regress([[1.0, 0.0]], codes[:2], weights[:2], k=16, kernel=kernel),
        [[0.5, 0.5]],
    )


def test_hand_computed_kernel_weights():
    codes = np.array([[1.0], [-2.0], [10.0]])
    weights = np.array([[1.0], [0.0], [0.5]])
    # k = 2: distances 1 and 2; gaussian bandwidth h = 2
    g1, g2 = math.exp(-0.5 * (1 / 2) ** 2), math.exp(-0.5)
    assert knn_regress([[0.0]], codes, weights, k=2, kernel="gaussian")[0, 0] == pytest.approx(
        g1 / (g1 + g2)
    )
    # inverse distance: 1/1 and 1/2 -> 2/3
    out = knn_regress([[0.0]], codes, weights, k=2, kernel="inverse")
    assert out[0, 0] == pytest.approx(2 / 3)
    # k = 1 is the nearest neighbour
    assert knn_regress([[0.0]], codes, weights, k=1)[0, 0] == 1.0


@pytest.mark.parametrize("kernel", ["gaussian", "inverse"])
def test_far_queries_return_the_nearest_examples_not_neutral(kernel):
    rng = np.random.default_rng(1)
    near = rng.normal(scale=0.1, size=(16, 4))  # a cluster at the origin, pose A
    other = rng.normal(scale=0.1, size=(16, 4)) + [10.0, 0, 0, 0]  # pose B
    codes = np.vstack([near, other])
    weights = np.vstack([np.tile([0.8, 0.0, 0.3], (16, 1)), np.tile([0.0, 1.0, 0.0], (16, 1))])
    far = np.array([[-4.0, 0, 0, 0], [-1000.0, 3.0, 0, 0], [14.0, 0, 0, 0]])
    out = knn_regress(far, codes, weights, k=16, kernel=kernel)
    np.testing.assert_allclose(out, [[0.8, 0, 0.3], [0.8, 0, 0.3], [0, 1, 0]], atol=1e-6)


def test_chunking_does_not_change_the_result():
    rng = np.random.default_rng(2)
    codes, weights = rng.normal(size=(300, 6)), rng.uniform(size=(300, 4))
    query = rng.normal(size=(101, 6)) * 2.0
    full = knn_regress(query, codes, weights, k=16, chunk=4096)
    np.testing.assert_array_equal(full, knn_regress(query, codes, weights, k=16, chunk=7))
    # a convex blend stays within the examples' range
    assert full.min() >= 0 and full.max() <= 1


def test_empty_query_gives_empty_result():
    out = knn_regress(np.zeros((0, 3)), np.zeros((4, 3)), np.zeros((4, 2)))
    assert out.shape == (0, 2) and out.dtype == np.float32


@pytest.mark.parametrize(
    ("args", "kw", "message"),
    [
        (([[0.0]], [[0.0]], [[1.0]]), {"k": 0}, "k must be"),
        (([[np.nan]], [[0.0]], [[1.0]]), {}, "query has 1 NaN"),
        (([[0.0]], [[0.0]], [[np.inf]]), {}, "weights has 1 NaN"),
        (([[0.0, 1.0]], [[0.0]], [[1.0]]), {}, "2 dimensions"),
        (([[0.0]], [[0.0], [1.0]], [[1.0]]), {}, "2 example codes but 1"),
        (([[0.0]], np.zeros((0, 1)), np.zeros((0, 1))), {}, "empty"),
        (([0.0], [[0.0]], [[1.0]]), {}, "query must be 2-D"),
        (([[0.0]], [[0.0]], [[1.0]]), {"kernel": "epanechnikov"}, "kernel"),
        (([[0.0]], [[0.0]], [[1.0]]), {"chunk": 0}, "chunk"),
    ],
)
def test_knn_errors(args, kw, message):
    with pytest.raises(DenseSolveError, match=message):
        knn_regress(*args, **kw)


# ------------------------------------------------------------------------ dense_solve


def test_each_half_keys_come_from_that_halfs_codes():
    halves = ["upper", "lower", "upper", "lower"]
    ex_w = np.array([[1.0, 0.1, 0.9, 0.2], [0.0, 0.7, 0.0, 0.8]])
    ex_codes = {
        "upper": np.array([[0.0, 0.0], [9.0, 9.0]]),
        "lower": np.array([[0.0], [5.0]]),
    }
    # frame 0: upper looks like example 0, lower like example 1; frame 1 the other way round
    take = {
        "upper": np.array([[0.0, 0.0], [9.0, 9.0]]),
        "lower": np.array([[5.0], [0.0]]),
    }
    out = dense_solve(take, ex_codes, ex_w, halves, k=1)
    np.testing.assert_allclose(out, [[1.0, 0.7, 0.9, 0.8], [0.0, 0.1, 0.0, 0.2]])


def test_dense_solve_errors():
    ex_w = np.zeros((2, 2))
    codes = {"upper": np.zeros((2, 1)), "lower": np.zeros((2, 1))}
    with pytest.raises(DenseSolveError, match="unknown half"):
        dense_solve(codes, codes, ex_w, ["upper", "middle"])
    with pytest.raises(DenseSolveError, match="each of the 2 keys"):
        dense_solve(codes, codes, ex_w, ["upper"])
    with pytest.raises(DenseSolveError, match="lower half need"):
        dense_solve({"upper": np.zeros((3, 1))}, codes, ex_w, ["upper", "lower"])
    with pytest.raises(DenseSolveError, match="same frames"):
        dense_solve(
            {"upper": np.zeros((3, 1)), "lower": np.zeros((4, 1))},
            codes,
            ex_w,
            ["upper", "lower"],
        )
    with pytest.raises(DenseSolveError, match="lower half: query has"):
        dense_solve(
            {"upper": np.zeros((1, 1)), "lower": np.full((1, 1), np.nan)},
            codes,
            ex_w,
            ["upper", "lower"],
        )


# ---------------------------------------------------------------------------- filter


def _gaussian_smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    r = int(3 * sigma)
    taps = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    return np.convolve(np.pad(x, r, mode="edge"), taps / taps.sum(), "valid")


def test_one_euro_keeps_a_3_frame_blink_and_halves_the_jitter():
    rng = np.random.default_rng(0)
    clean = np.zeros(300)
    clean[150:153] = 1.0  # 0 -> 1 -> 1 -> 1 -> 0
    noisy = clean + rng.normal(0.0, 0.03, clean.shape)
    flat = np.r_[0:130, 175:300]  # away from the blink
    noise_in = (noisy - clean)[flat].std()
    out = filter_weights(noisy[:, None], FPS)[:, 0]  # defaults: zero phase
    assert out[145:160].max() >= 0.8
    assert (out - clean)[flat].std() <= 0.5 * noise_in
    # one causal pass smooths less (about 0.53 x here) and keeps the blink too
    causal = filter_weights(noisy[:, None], FPS, zero_phase=False)[:, 0]
    assert causal[145:160].max() >= 0.8
    assert (causal - clean)[flat].std() <= 0.7 * noise_in
    # a Gaussian of sigma 2 frames that smooths as much loses the blink
    gauss = _gaussian_smooth(noisy, 2.0)
    assert (gauss - clean)[flat].std() <= 0.5 * noise_in
    assert gauss[145:160].max() < 0.8


def test_one_euro_first_steps_by_hand():
    x = np.array([[0.0], [1.0], [1.0]])
    min_cutoff, beta, d_cutoff = 1.0, 4.0, 2.0

    def alpha(fc: float) -> float:
        return 1.0 / (1.0 + FPS / (2 * math.pi * fc))

    speed = alpha(d_cutoff) * 1.0 * FPS
    y1 = alpha(min_cutoff + beta * speed) * 1.0
    speed2 = alpha(d_cutoff) * (1.0 - y1) * FPS + (1 - alpha(d_cutoff)) * speed
    a2 = alpha(min_cutoff + beta * speed2)
    y2 = a2 * 1.0 + (1 - a2) * y1
    np.testing.assert_allclose(one_euro(x, FPS, min_cutoff, beta, d_cutoff)[:, 0], [0, y1, y2])


def test_zero_phase_removes_the_lag():
    t = np.arange(600)
    clean = 0.5 + 0.3 * np.sin(2 * np.pi * 0.3 * t / FPS)  # slow brow-like motion
    noisy = clean + np.random.default_rng(3).normal(0, 0.03, t.shape)
    causal = filter_weights(noisy[:, None], FPS, zero_phase=False)[:, 0]
    both = filter_weights(noisy[:, None], FPS, zero_phase=True)[:, 0]
    assert estimate_lag(clean, causal) >= 1
    assert estimate_lag(clean, both) == 0
    assert estimate_lag(clean, np.roll(clean, 3)) == 3  # the lag measure itself


def test_filter_keeps_constants_and_checks_input():
    const = np.full((20, 3), 0.4)
    np.testing.assert_allclose(filter_weights(const, FPS), const, atol=1e-7)
    assert filter_weights(np.zeros((0, 2)), FPS).shape == (0, 2)
    with pytest.raises(DenseSolveError, match="fps must be positive"):
        filter_weights(const, 0.0)
    with pytest.raises(DenseSolveError, match="beta"):
        filter_weights(const, FPS, beta=-1.0)
    with pytest.raises(DenseSolveError, match="NaN"):
        filter_weights(np.array([[0.0], [np.nan]]), FPS)
    with pytest.raises(DenseSolveError, match="2-D"):
        filter_weights(np.zeros(5), FPS)


def test_each_key_its_own_filter_setting():
    rng = np.random.default_rng(5)
    x = rng.uniform(0.0, 1.0, (80, 3))
    mc, beta, dc = np.array([1.0, 2.0, 1.0]), np.array([4.0, 0.0, 8.0]), np.array([2.0, 2.0, 8.0])
    both = filter_weights(x, FPS, mc, beta, dc)
    for j in range(3):  # the same as filtering each column alone with its setting
        alone = filter_weights(x[:, [j]], FPS, mc[j], beta[j], dc[j])
        np.testing.assert_allclose(both[:, j], alone[:, 0], atol=1e-6)
    stream = OneEuro(FPS, mc, beta, dc)  # the live filter takes them too
    causal = np.stack([stream.step(row) for row in x])
    np.testing.assert_allclose(
        causal, filter_weights(x, FPS, mc, beta, dc, zero_phase=False), atol=1e-6
    )
    with pytest.raises(DenseSolveError, match="one per key"):
        filter_weights(x, FPS, min_cutoff=np.ones(2))
    with pytest.raises(DenseSolveError, match="d_cutoff must be positive"):
        filter_weights(x, FPS, d_cutoff=np.array([2.0, 0.0, 2.0]))


def test_a_faster_speed_estimate_keeps_a_short_lip_closure():
    """A 2-frame closure of 0.15 in speech (the jaw at 0.2 around it): the jaw's own
    setting (core.pipeline.solving.KEY_FILTERS) keeps more of its depth."""
    from fpc.core.pipeline.solving import filter_settings

    jaw = np.full(120, 0.2)
    jaw[60:62] = 0.05
    mc, beta, dc = filter_settings(["jawOpen", "browInnerUp"])
    assert (mc[1], beta[1], dc[1]) == (1.0, 4.0, 2.0)  # the defaults for the rest
    x = np.stack([jaw, jaw], 1)
    out = filter_weights(x, FPS, mc, beta, dc)
    depth = 0.2 - out[55:67].min(0)
    assert depth[0] > 1.2 * depth[1]  # 0.12 against 0.10 at 30 fps
    assert depth[0] > 0.75 * 0.15


# ------------------------------------------------------------------------- keyframes

HALVES4 = ["upper", "upper", "lower", "lower"]


def test_keyframe_overrides_its_half_and_fades_out_within_the_radius():
    rng = np.random.default_rng(4)
    dense = rng.uniform(0.2, 0.8, (200, 4))
    picked = np.array([0.0, 1.0, 0.9, 0.1])
    out = apply_keyframes(dense, [(100, "lower", picked)], HALVES4, radius_frames=20)
    np.testing.assert_allclose(out[100, 2:], picked[2:])
    np.testing.assert_allclose(out[:, :2], dense[:, :2], atol=1e-7)  # upper untouched
    far = np.abs(np.arange(200) - 100) >= 20
    assert np.abs(out[far] - dense[far]).max() < 1e-3
    corr = out[:, 2] - dense[:, 2]
    # hand-computed: Wendland C2 at r = 1/2 is (1/2)^4 (4/2 + 1) = 0.1875
    resid = picked[2] - dense[100, 2]
    assert corr[110] == pytest.approx(0.1875 * resid, rel=1e-5)
    # the fade is monotone on each side
    assert np.all(np.diff(np.abs(corr[100:121])) <= 1e-7)
    assert np.all(np.diff(np.abs(corr[80:101])) >= -1e-7)


def test_several_keyframes_interpolate_their_residuals():
    dense = np.full((120, 4), 0.5)
    a, b = np.array([0.9, 0.9, 0.5, 0.5]), np.array([0.2, 0.8, 0.5, 0.5])
    keys = [
        (40, "upper", a),
        (50, "upper", b),
        (100, "lower", np.array([0, 0, 1.0, 0])),
    ]
    out = apply_keyframes(dense, keys, HALVES4, radius_frames=15)
    np.testing.assert_allclose(out[40, :2], a[:2], atol=1e-6)
    np.testing.assert_allclose(out[50, :2], b[:2], atol=1e-6)
    np.testing.assert_allclose(out[100, 2:], [1.0, 0.0], atol=1e-6)
    # key 1 has the same residual (+0.4, +0.3) at both: it stays close to it in between
    assert np.all(out[41:50, 1] > 0.5 + 0.3 * 0.75)
    # key 0 goes from +0.4 to -0.3 smoothly: between the two values
    assert np.all(np.diff(out[40:51, 0]) < 0)
    np.testing.assert_allclose(out[:25], dense[:25], atol=1e-3)  # beyond the radius
    np.testing.assert_allclose(out[66:85], dense[66:85], atol=1e-3)


def test_keyframes_clip_and_errors():
    dense = np.full((10, 4), 0.9)
    out = apply_keyframes(dense, [(5, "upper", np.ones(4))], HALVES4, radius_frames=4)
    assert out.max() <= 1.0
    kf = np.zeros(4)
    with pytest.raises(DenseSolveError, match="outside the take"):
        apply_keyframes(dense, [(10, "upper", kf)], HALVES4, 3)
    with pytest.raises(DenseSolveError, match="two upper keyframes"):
        apply_keyframes(dense, [(2, "upper", kf), (2, "upper", kf)], HALVES4, 3)
    with pytest.raises(DenseSolveError, match="unknown half"):
        apply_keyframes(dense, [(2, "mouth", kf)], HALVES4, 3)
    with pytest.raises(DenseSolveError, match=r"must be \(4,\)"):
        apply_keyframes(dense, [(2, "lower", np.zeros(3))], HALVES4, 3)
    with pytest.raises(DenseSolveError, match="radius_frames"):
        apply_keyframes(dense, [], HALVES4, 0)
