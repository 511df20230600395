"""Features interface, matching (eq. 6), accuracy (eq. 11), proposals and keyframe suggestions."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fpc.core.common.fileio import FormatError
from fpc.core.common.regions import REGION_LANDMARKS
from fpc.core.expression import features as ft
from fpc.core.expression.matching import (
    cross_identity_accuracy,
    match,
    matching_accuracy,
    neutral_normalised,
    normalised_ranks,
)
from fpc.core.solve.keyframes import (
    Keyframe,
    KeyframeError,
    Pick,
    auto_keyframes,
    farthest_point_keyframes,
    latent_speed,
    load_keyframes,
    save_keyframes,
    snap_keyframes,
    suggest_keyframes,
    uniform_keyframes,
)
from fpc.core.solve.proposals import propose


def test_features_from_landmarks_normalise_and_group_by_region():
    lm = np.zeros((2, 68, 2), np.float32)
    lm[:, :, 0] = np.arange(68)
    lm[1, :, 1] = 64.0
    feats = ft.features_from_landmarks(lm, 64)
    assert set(feats) == {"face", "mouth", "left_eye", "right_eye"}
    kp, jac = feats["mouth"]
    assert kp.shape == (2, 20, 2) and jac.shape == (2, 20, 2, 2)
    np.testing.assert_allclose(kp[0, :, 0], np.arange(48, 68) / 32.0 - 1.0)
    np.testing.assert_allclose(kp[1, :, 1], 1.0)  # 64 px of 64 -> +1 (bottom edge)
    np.testing.assert_allclose(kp[0, :, 1], -1.0)
    np.testing.assert_array_equal(jac[1, 3], np.eye(2))
    assert feats["left_eye"][0].shape == (2, len(REGION_LANDMARKS["left_eye"]), 2)


def test_crop_reference_and_missing_frames():
    rng = np.random.default_rng(0)
    base = rng.uniform(40, 90, (68, 2)).astype(np.float32)
    seq = base[None] + rng.normal(0, 1, (9, 68, 2)).astype(np.float32)
    # one crop for the sequence: a shifted, 2x larger copy lands on the same crop pixels
    # (up to the crop box's integer corners: a few crop pixels of 256)
    np.testing.assert_allclose(ft.crop_landmarks(seq * 2 + 30), ft.crop_landmarks(seq), atol=3)
    feats = ft.relative_to_median(ft.features_from_landmarks(ft.crop_landmarks(seq), 256))
    kp, jac = feats["mouth"]
    np.testing.assert_allclose(np.median(kp, axis=0), 0.0, atol=1e-6)
    np.testing.assert_array_equal(jac[0, 0], np.eye(2))
    gaps = seq.copy()
    gaps[[2, 3]] = np.nan
    filled, count = ft.fill_missing(gaps)
    assert count == 2
    np.testing.assert_allclose(filled[2], seq[1] + (seq[4] - seq[1]) / 3, atol=1e-4)
    with pytest.raises(ft.FeatureError, match="no frame has landmarks"):
        ft.fill_missing(np.full((3, 68, 2), np.nan))


def test_flatten_layout_is_keypoints_then_jacobians_and_splits_back():
    rng = np.random.default_rng(0)
    feats = {
        "a": (rng.random((3, 2, 2), dtype=np.float32), rng.random((3, 2, 2, 2), dtype=np.float32)),
        "b": (rng.random((3, 1, 2), dtype=np.float32), rng.random((3, 1, 2, 2), dtype=np.float32)),
    }
    x = ft.flatten_features(feats, ["a", "b"])
    assert x.shape == (3, 18)
    np.testing.assert_array_equal(x[:, :4], feats["a"][0].reshape(3, 4))
    np.testing.assert_array_equal(x[:, 4:6], feats["b"][0].reshape(3, 2))
    np.testing.assert_array_equal(x[:, 6:14], feats["a"][1].reshape(3, 8))
    kp, jac = ft.split_flat(x, 3)
    np.testing.assert_array_equal(kp[:, 2], feats["b"][0][:, 0])
    np.testing.assert_array_equal(jac[:, :2], feats["a"][1])


def test_feature_errors_are_clear():
    with pytest.raises(ft.FeatureError, match=r"shape \(N, 68, 2\)"):
        ft.features_from_landmarks(np.zeros((2, 5, 2)), 64)
    bad = np.zeros((3, 68, 2))
    bad[1, 4, 0] = np.nan
    with pytest.raises(ft.FeatureError, match="1 of 3 landmark sets contain NaN"):
        ft.features_from_landmarks(bad, 64)
    with pytest.raises(ft.FeatureError, match="no region 'mouth'"):
        ft.flatten_features({"face": (np.zeros((1, 2, 2)), np.zeros((1, 2, 2, 2)))}, ["mouth"])


class _FakeMotionModel:
    def keypoints(self, images):
        b = len(images)
        kp = np.full((b, 3, 2), images.mean(axis=(1, 2, 3))[:, None, None] / 255.0)
        return {
            "mouth": (kp, np.tile(np.eye(2), (b, 3, 1, 1))),
            "face": {"value": kp, "jacobian": np.zeros((b, 3, 2, 2))},
        }


def test_motion_model_adapter_collects_batches():
    batches = [np.full((2, 8, 8, 3), 51, np.uint8), np.full((1, 8, 8, 3), 255, np.uint8)]
    calls = []
    feats = ft.features_from_motion_model(
        _FakeMotionModel(), batches, lambda d, t, m: calls.append(d)
    )
    assert feats["mouth"][0].shape == (3, 3, 2) and feats["face"][1].shape == (3, 3, 2, 2)
    np.testing.assert_allclose(feats["mouth"][0][:, 0, 0], [0.2, 0.2, 1.0])
    assert calls == [1, 2]
    with pytest.raises(ft.FeatureError, match="no .keypoints"):
        ft.features_from_motion_model(object(), batches)


def test_normalised_rank_eq11_hand_computed():
    d = np.array([[0.5, 0.1, 0.9, 0.3], [0.2, 0.2, 0.2, 0.0]])
    # query 0: true 0 (0.5), closer: 0.1 and 0.3 -> 2/3; query 1: true 1 (0.2), closer 0.0,
    # one tie (0.2 at index 0 and 2 -> two ties) -> (1 + 0.5 * 2) / 3
    np.testing.assert_allclose(normalised_ranks(d, np.array([0, 1])), [2 / 3, 2 / 3])
    np.testing.assert_allclose(normalised_ranks(d, np.array([1, 3])), [0.0, 0.0])


def test_matching_accuracy_perfect_reversed_and_chance():
    a = np.arange(5, dtype=float)[:, None]
    assert matching_accuracy(a, a + 0.1) == 0.0
    # candidate i of query i is the farthest one except for the middle element
    assert matching_accuracy(a, a[::-1]) == pytest.approx((1 + 0.75 + 0 + 0.75 + 1) / 5)
    rng = np.random.default_rng(0)
    assert abs(matching_accuracy(rng.random((400, 4)), rng.random((400, 4))) - 0.5) < 0.03
    codes = [a, a + 0.1, a[::-1]]
    assert cross_identity_accuracy(codes, [0], [1]) == 0.0
    assert cross_identity_accuracy(codes, [1, 2], [0]) == pytest.approx(np.mean([0.0, 0.7]))


def test_match_eq6_and_neutral_normalisation():
    lib = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_array_equal(
        match(np.array([[0.9, 0.2], [0.1, 0.1], [0.2, 0.7]]), lib), [1, 0, 2]
    )
    neutral = np.array([[1.0, 1.0], [3.0, 1.0]])  # centre (2, 1), rms radius 1
    out = neutral_normalised(np.array([[[2.0, 1.0], [4.0, 1.0]]]), neutral)
    np.testing.assert_allclose(out, [[0.0, 0.0, 2.0, 0.0]])


def test_proposals_are_nearest_first_and_diverse():
    codes = np.array([[0.0], [0.1], [0.2], [0.3], [5.0], [0.05], [0.4]])
    weights = np.array([[0, 0], [1, 0], [0, 1], [1, 1], [0.5, 0.5], [0.02, 0], [0.9, 0.1]], float)
    # no frames: pose 5 is a near-copy of pose 0 in weights, skipped; pose 6 of pose 1
    assert propose(np.array([0.0]), codes, weights, count=4) == [0, 1, 2, 3]
    assert propose(np.array([0.0]), codes, weights, count=6) == [0, 1, 2, 3, 4]
    frames = [0, 10, 12, 30, 40, 100, 50]
    # with frames, pose 2 (frame 12) is too close in time to pose 1 (frame 10)
    assert propose(np.array([0.0]), codes, weights, 6, frames, min_frame_gap=6) == [0, 1, 3, 4]
    only_time = propose(np.array([0.0]), codes, weights, 6, frames, 6, min_weight_distance=0)
    assert only_time == [0, 5, 1, 3, 6, 4]
    # only key 0 counts for this half: pose 2 equals pose 0 there
    assert 2 not in propose(np.array([0.0]), codes, weights, 6, key_mask=np.array([True, False]))


def test_uniform_keyframes_about_one_per_second():
    np.testing.assert_array_equal(uniform_keyframes(100, 24), [0, 24, 48, 72, 99])
    np.testing.assert_array_equal(uniform_keyframes(50, 24), [0, 24, 49])
    np.testing.assert_array_equal(uniform_keyframes(1, 24), [0])
    np.testing.assert_array_equal(uniform_keyframes(10, 4, per_second=2), [0, 2, 4, 6, 8, 9])
    with pytest.raises(KeyframeError, match="no frames"):
        uniform_keyframes(0, 24)


def test_farthest_point_keyframes_cover_distinct_expressions():
    # three plateaus of codes: farthest-point needs one keyframe per plateau
    codes = np.concatenate(
        [np.zeros((30, 2)), np.full((30, 2), 5.0), np.tile([[5.0, -5.0]], (30, 1))]
    )
    frames = farthest_point_keyframes(codes, count=3)
    assert frames[0] == 0 and len(frames) == 3
    assert {int(f) // 30 for f in frames} == {0, 1, 2}
    # with a tolerance it stops once everything is covered
    assert len(farthest_point_keyframes(codes, count=10, tolerance=0.5)) == 3
    assert len(farthest_point_keyframes(codes, fps=24)) == 2  # default: one per 2 s


def test_auto_keyframes_take_the_top_proposal_and_round_trip(tmp_path):
    lib_w = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    lib_codes = {"upper": np.eye(3), "lower": np.eye(3)[::-1].copy()}
    codes = {
        "upper": np.array([[0.9, 0, 0], [0, 0, 1.0]]),
        "lower": np.array([[0.9, 0, 0], [0, 1.0, 0]]),
    }
    kfs = auto_keyframes(np.array([0, 1]), codes, lib_codes, lib_w, ["a", "b", "c"])
    assert [kf.picks["upper"].pose for kf in kfs] == ["a", "c"]
    assert [kf.picks["lower"].pose for kf in kfs] == ["c", "b"]
    path = save_keyframes(tmp_path / "k.json", ["x", "y", "z"], kfs)
    back = load_keyframes(path, ["x", "y", "z"])
    assert [k.frame for k in back] == [0, 1]
    np.testing.assert_array_equal(back[1].picks["lower"].weights, [0, 1, 0])
    assert back[0].picks["upper"].index == 0
    with pytest.raises(KeyframeError, match="sets 'x', which the target rig does not have"):
        load_keyframes(path, ["y", "z", "w"])
    data = json.loads(path.read_text())
    data["keyframes"][1]["lower"]["weights"] = {"z": 0.5}  # edited by hand
    path.write_text(json.dumps(data))
    with pytest.raises(
        FormatError, match='damaged.*edited the file by hand, delete its "checksum"'
    ):
        load_keyframes(path, ["x", "y", "z"])
    del data["checksum"]
    path.write_text(json.dumps(data))
    np.testing.assert_array_equal(
        load_keyframes(path, ["x", "y", "z"])[1].picks["lower"].weights, [0, 0, 0.5]
    )
    (tmp_path / "bad.json").write_text('{"format": "fpc-keyframes", "version": 7}')
    with pytest.raises(FormatError, match="version 7 is not supported"):
        load_keyframes(tmp_path / "bad.json", ["x"])
    assert Keyframe(3, {"upper": Pick("p", np.zeros(3))}).picks["upper"].index == -1


def _take_with_holds():
    """1-D codes of a take (88 frames): rest 0..5, build 6..15 to 4, hold 15..27, release
    28..37, rest 38..49, build 50..59 to -3, hold 59..71, release 72..81, rest 82..87."""
    s = np.linspace(0, 1, 11)[1:]
    s = s * s * (3 - 2 * s)
    rest, parts = np.zeros(6), []
    for level in (4.0, -3.0):
        parts += [rest, level * s, np.full(12, level), level * (1 - s), rest]
    return np.concatenate(parts)[:, None]


def test_snap_keyframes_moves_to_held_extremes():
    codes = _take_with_holds()
    hold_a, hold_b = range(15, 28), range(59, 72)
    snapped = snap_keyframes(np.array([0, 12, 36, 62, 87]), codes, fps=24, radius_s=0.5)
    assert snapped[1] in hold_a  # 12 is mid-build: moved into the hold
    assert snapped[2] == 27  # 36 is mid-release: back to the last held frame
    assert snapped[3] == 62  # already in a hold: stays
    assert list(snapped) == sorted(set(snapped.tolist()))
    # windows stop half-way to the neighbours: keyframes two frames apart stay distinct
    close = snap_keyframes(np.array([20, 22]), codes, fps=24, radius_s=0.5)
    assert close[0] < close[1]
    # the entry point: snapped uniform suggestions, about one per second
    frames = suggest_keyframes({"upper": codes, "lower": codes}, fps=24)
    assert len(frames) == len(uniform_keyframes(88, 24))
    assert any(f in hold_a for f in frames) and any(f in hold_b for f in frames)
    np.testing.assert_array_equal(
        suggest_keyframes({"upper": codes, "lower": codes}, 24, snap=False), [0, 24, 48, 72, 87]
    )
    with pytest.raises(KeyframeError, match="unknown keyframe suggestion"):
        suggest_keyframes({"upper": codes}, 24, method="every")
    assert latent_speed(codes[16:28]).max() == 0.0


def test_farthest_point_skips_glitches_and_transitions():
    codes = _take_with_holds()
    codes[20] = 50.0  # a one-frame tracking glitch inside the first hold
    frames = farthest_point_keyframes(codes, count=3)
    assert 20 not in frames
    assert frames[0] == 0 and len(frames) == 3
    # one keyframe per held expression, none mid-transition
    assert sum(f in range(15, 28) for f in frames) == 1
    assert sum(f in range(59, 72) for f in frames) == 1
    # with the neutral code as reference, the rest face needs no keyframe
    with_ref = farthest_point_keyframes(codes, count=2, reference=np.zeros(1))
    assert {f in range(15, 28) for f in with_ref} == {True, False}
    assert all(f in range(15, 28) or f in range(59, 72) for f in with_ref)
    # exact repeats are never picked twice, however many keyframes are asked for
    assert len(farthest_point_keyframes(np.repeat(np.eye(2), 5, 0), count=8)) == 2
