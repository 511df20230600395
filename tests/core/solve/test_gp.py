"""The Gaussian-process solve (eq. 7-8), its sigma heuristic, smoothing and weight export."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpc.core.common.fileio import FormatError
from fpc.core.rig.spec import RigSpec
from fpc.core.solve import export as wx
from fpc.core.solve.gp import default_sigma, gp_mean, linear_in_time, smooth_in_time, solve
from fpc.core.solve.keyframes import Keyframe, KeyframeError, Pick

KEYS = ["browInnerUp_L", "eyeBlink_L", "jawOpen", "mouthSmile_L"]


def test_gp_mean_two_keyframes_hand_computed():
    codes = np.array([[0.0], [1.0]])
    weights = np.array([[1.0], [0.0]])
    out = gp_mean(codes, weights, np.array([[0.0], [0.5], [1.0]]), sigma=1.0, jitter=0.0)
    # K = [[1, e^-1/2], [e^-1/2, 1]]; at 0.5 both kernels are e^-1/8:
    # w = e^-1/8 (1 - e^-1/2) / (1 - e^-1) = e^-1/8 / (1 + e^-1/2)
    expected_mid = math.exp(-1 / 8) / (1 + math.exp(-1 / 2))
    np.testing.assert_allclose(out[:, 0], [1.0, expected_mid, 0.0], atol=1e-12)


def test_default_sigma_is_median_nearest_keyframe_distance():
    codes = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [0.0, 10.0]])
    # nearest other keyframe: 3, 3, 4, 6 -> median 3.5
    assert default_sigma(codes) == pytest.approx(3.5)
    assert default_sigma(codes[:1]) == 1.0
    assert default_sigma(np.zeros((3, 2))) == 1.0


def _rig():
    return RigSpec.from_names(KEYS)


def test_solve_returns_keyframe_weights_at_keyframes_per_half():
    rng = np.random.default_rng(0)
    t = 50
    codes = {"upper": rng.normal(size=(t, 8)), "lower": rng.normal(size=(t, 8))}
    frames = [0, 12, 30, 49]
    kfs = [
        Keyframe(
            f,
            {
                "upper": Pick(f"u{f}", rng.random(4).astype(np.float32)),
                "lower": Pick(f"l{f}", rng.random(4).astype(np.float32)),
            },
        )
        for f in frames
    ]
    rig = _rig()
    result = solve(codes, kfs, rig)
    assert result.weights.shape == (t, 4) and result.weights.dtype == np.float32
    up, low = rig.half_mask("upper"), rig.half_mask("lower")
    for kf in kfs:
        np.testing.assert_allclose(
            result.weights[kf.frame, up], kf.picks["upper"].weights[up], atol=1e-4
        )
        np.testing.assert_allclose(
            result.weights[kf.frame, low], kf.picks["lower"].weights[low], atol=1e-4
        )
    assert 0.0 <= result.weights.min() and result.weights.max() <= 1.0
    assert result.keyframes_per_half == {"upper": 4, "lower": 4}
    assert result.sigma["upper"] == pytest.approx(default_sigma(codes["upper"][frames]))
    # a user-set sigma is used as given
    assert solve(codes, kfs, rig, sigma={"upper": 2.5}).sigma["upper"] == 2.5


def test_halves_are_solved_separately_and_clamped():
    codes = {"upper": np.array([[0.0], [1.0], [2.0]]), "lower": np.array([[0.0], [5.0], [9.0]])}
    ones = np.ones(4, np.float32)
    kfs = [Keyframe(0, {"upper": Pick("a", ones)}), Keyframe(2, {"lower": Pick("b", ones * 0.5)})]
    w = solve(codes, kfs, _rig()).weights
    # upper keys come only from the upper keyframe, lower keys only from the lower one
    np.testing.assert_allclose(w[0, :2], 1.0, atol=1e-5)
    np.testing.assert_allclose(w[2, 2:], 0.5, atol=1e-5)
    np.testing.assert_allclose(w[0, 2:], 0.5 * math.exp(-81 / 2), atol=1e-6)
    # a GP overshoot above 1 is clamped
    codes = {"upper": np.array([[0.0], [0.1], [0.05]]), "lower": np.zeros((3, 1))}
    kfs = [Keyframe(0, {"upper": Pick("a", ones)}), Keyframe(1, {"upper": Pick("b", ones)})]
    w = solve(codes, kfs, _rig(), sigma={"upper": 0.01}).weights
    assert w.max() <= 1.0


def test_solve_errors():
    codes = {"upper": np.zeros((5, 2)), "lower": np.zeros((5, 2))}
    with pytest.raises(KeyframeError, match="no keyframes"):
        solve(codes, [], _rig())
    kf = Keyframe(9, {"upper": Pick("a", np.zeros(4, np.float32))})
    with pytest.raises(KeyframeError, match="outside the take"):
        solve(codes, [kf], _rig())


def test_smoothing_keeps_constants_and_reduces_noise():
    const = np.full((20, 2), 0.3)
    np.testing.assert_allclose(smooth_in_time(const, 2.0), const)
    noisy = np.random.default_rng(0).random((200, 1))
    assert smooth_in_time(noisy, 3.0).std() < 0.5 * noisy.std()
    np.testing.assert_array_equal(smooth_in_time(noisy, 0), noisy)


def test_linear_in_time_baseline():
    out = linear_in_time(np.array([0, 4]), np.array([[0.0], [1.0]]), 5)
    np.testing.assert_allclose(out[:, 0], [0, 0.25, 0.5, 0.75, 1.0])


def test_weights_csv_and_json_round_trip(tmp_path):
    w = np.array([[0.0, 0.5, 1.0, 0.25], [0.125, 0.0, 0.0, 1.0]], np.float32)
    wx.write_weights_csv(tmp_path / "w.csv", KEYS, w, frame_start=10, fps=25)
    text = (tmp_path / "w.csv").read_text().splitlines()
    assert text[0] == "frame,time_s," + ",".join(KEYS)
    assert text[2].startswith("11,0.040000,0.125000")
    names, frames, back = wx.read_weights_csv(tmp_path / "w.csv")
    assert names == KEYS and frames.tolist() == [10, 11]
    np.testing.assert_allclose(back, w)
    wx.write_weights_json(tmp_path / "w.json", KEYS, w, frame_start=10, fps=25)
    names, start, fps, back = wx.read_weights_json(tmp_path / "w.json")
    assert (names, start, fps) == (KEYS, 10, 25.0)
    np.testing.assert_allclose(back, w)
    assert wx.read_eye_euler(tmp_path / "w.json") is None
    eyes = np.array([[[10.0, -3.5], [9.0, -3.0]], [[0.0, 0.0], [np.nan, 1.25]]])
    wx.write_weights_json(tmp_path / "e.json", KEYS, w, eye_euler=eyes)
    np.testing.assert_allclose(wx.read_eye_euler(tmp_path / "e.json"), np.nan_to_num(eyes))
    with pytest.raises(ValueError, match=r"eye_euler \(1, 2, 2\) does not match 2 frames"):
        wx.write_weights_json(tmp_path / "x.json", KEYS, w, eye_euler=eyes[:1])
    with pytest.raises(ValueError, match="do not match 3 key names"):
        wx.write_weights_csv(tmp_path / "x.csv", KEYS[:3], w)
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(FormatError, match="bad.csv: not an FPC weights CSV"):
        wx.read_weights_csv(tmp_path / "bad.csv")


def test_default_sigma_merges_repeated_keyframe_codes():
    # two keyframes with the same pose (codes equal up to rounding) must not drive the
    # median nearest distance to ~0
    codes = np.array([[0.0, 0.0], [1e-9, 0.0], [3.0, 0.0], [3.0, 4.0]])
    assert default_sigma(codes) == pytest.approx(3.0)
    assert default_sigma(np.array([[1.0, 2.0], [1.0, 2.0 + 1e-12]])) == 1.0


def test_neutral_anchor_gives_neutral_at_the_neutral_code():
    codes = {"upper": np.array([[0.0], [0.0], [2.0]]), "lower": np.array([[0.0], [0.0], [2.0]])}
    ones = np.ones(4, np.float32)
    kfs = [Keyframe(2, {h: Pick("a", ones) for h in ("upper", "lower")})]
    neutral = {"upper": np.array([0.0]), "lower": np.array([0.0])}
    plain = solve(codes, kfs, _rig(), sigma={"upper": 4.0, "lower": 4.0}).weights
    anchored = solve(codes, kfs, _rig(), sigma={"upper": 4.0, "lower": 4.0}, neutral=neutral)
    # one keyframe alone: w(0) = k(0, 2) = e^(-4/32); with the anchor it is 0 there
    np.testing.assert_allclose(plain[0], math.exp(-4 / 32), atol=1e-6)
    np.testing.assert_allclose(anchored.weights[0], 0.0, atol=1e-5)
    np.testing.assert_allclose(anchored.weights[2], 1.0, atol=1e-5)
    # the anchor is a keyframe of the sigma heuristic: distinct codes 0 and 2
    assert solve(codes, kfs, _rig(), neutral=neutral).sigma["upper"] == pytest.approx(2.0)


def test_linear_trend_keeps_keyframes_and_does_not_collapse_between():
    key_codes = np.array([[0.0], [10.0]])  # neutral anchor, one expression
    key_w = np.array([[0.0], [1.0]])
    query = np.array([[0.0], [5.0], [10.0]])
    plain = gp_mean(key_codes, key_w, query, sigma=1.0, jitter=0.0)
    trend = gp_mean(key_codes, key_w, query, sigma=1.0, jitter=0.0, trend_origin=np.zeros(1))
    np.testing.assert_allclose(trend[[0, 2], 0], [0.0, 1.0], atol=1e-9)
    # s^2 = (0 + 100) / 2 = 50; K ~ diag(1, 1 + 100/50), k*(5) ~ (0, 50/50): w = 1/3
    assert plain[1, 0] < 1e-5
    assert trend[1, 0] == pytest.approx(1 / 3, abs=1e-5)
    with pytest.raises(ValueError, match="needs the neutral codes"):
        solve({"upper": query, "lower": query}, [Keyframe(0, {})], _rig(), trend=True)


def test_neutral_index_and_solve_inputs_neutral_codes():
    from fpc.core.solve.inputs import SolveInputs
    from fpc.core.solve.proposals import neutral_index

    w = np.array([[0.2, 0.0], [0.0, 0.0], [0.0, 0.0]], np.float32)
    assert neutral_index(w) == 1
    assert neutral_index(w[:1]) is None
    inputs = SolveInputs(
        key_names=["a", "b"],
        halves=["upper", "lower"],
        take_codes={"upper": np.zeros((4, 2)), "lower": np.zeros((4, 2))},
        library_codes={
            "upper": np.arange(6.0).reshape(3, 2),
            "lower": -np.arange(6.0).reshape(3, 2),
        },
        library_weights=w,
        library_names=["x", "rest", "rest2"],
    )
    np.testing.assert_array_equal(inputs.neutral_codes()["upper"], [2.0, 3.0])
    np.testing.assert_array_equal(inputs.neutral_codes()["lower"], [-2.0, -3.0])


def test_acted_performance_builds_holds_and_releases_from_neutral():
    from fpc.fpc_addon.demo import acted_performance

    library = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.8]], np.float32)
    weights, events = acted_performance(library, seconds=6.0, fps=24, seed=3, skip=(0,))
    assert weights.shape == (144, 2) and weights.dtype == np.float32
    assert np.all(weights[0] == 0) and 0 <= weights.min() and weights.max() <= 1
    assert events
    for pose, start, end in events:
        assert pose in (1, 2)
        held = weights[start : end + 1]
        assert (end - start + 1) >= 12 or end == 143  # holds 0.5-1 s (cut at the end)
        np.testing.assert_allclose(held, held[:1].repeat(len(held), 0))
        # 70-100 % of the library pose
        ratio = held[0].max() / library[pose].max()
        assert 0.7 - 1e-6 <= ratio <= 1.0 + 1e-6
