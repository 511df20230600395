"""The dense solve's landmark fit: gaze keys held, the rest frame chosen, the blend."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.pipeline import solving
from fpc.core.pipeline.errors import PipelineError
from fpc.core.solve.inputs import SolveInputs

KEYS = ["browInnerUp", "eyeLookUpLeft", "jawOpen", "mouthSmileLeft"]
HALVES = ["upper", "upper", "lower", "lower"]


def _inputs(truth: np.ndarray, direct: bool, rest: int = 0) -> SolveInputs:
    """Inputs whose landmark motion is exactly ``truth @ basis`` measured from frame
    ``rest``; the gaze key (eyeLookUp) moves the brow points a little, as lids do."""
    rng = np.random.default_rng(0)
    basis = {
        "upper": np.vstack([rng.normal(0, 0.05, (2, 12)), np.zeros((2, 12))]),
        "lower": np.vstack([np.zeros((2, 10)), rng.normal(0, 0.05, (2, 10))]),
    }
    basis["upper"][1] = 0.6 * basis["upper"][0] + rng.normal(0, 0.01, 12)
    t = len(truth)
    codes = {h: np.zeros((t, 2), np.float32) for h in ("upper", "lower")}
    return SolveInputs(
        key_names=KEYS,
        halves=HALVES,
        take_codes=codes,
        library_codes={h: np.zeros((1, 2), np.float32) for h in codes},
        library_weights=np.zeros((1, 4), np.float32),
        library_names=["neutral"],
        fps=25.0,
        fit_offsets={h: ((truth - truth[rest]) @ b).astype(np.float32) for h, b in basis.items()},
        fit_basis={h: b.astype(np.float32) for h, b in basis.items()},
        direct_names=["eyeLookUpLeft"] if direct else [],
        direct_weights=truth[:, [1]].astype(np.float32) if direct else None,
    )


def _truth() -> np.ndarray:
    rng = np.random.default_rng(1)
    w = rng.uniform(0.0, 0.9, (60, 4)) * (rng.random((60, 4)) < 0.5)
    w[0] = 0.0
    return w


def test_measured_gaze_is_held_and_its_motion_taken_out():
    truth = _truth()
    held = solving.fit_landmark_motion(_inputs(truth, True), ridge=1e-4, sparsity=0.0)
    np.testing.assert_allclose(held[:, 0], truth[:, 0], atol=0.02)
    # without the measured gaze, the brow key absorbs the eyes' motion
    free = solving.fit_landmark_motion(_inputs(truth, False), ridge=1e-4, sparsity=0.0)
    err_held = np.abs(held[:, 0] - truth[:, 0]).mean()
    err_free = np.abs(free[:, 0] - truth[:, 0]).mean()
    assert err_free > 3 * err_held


def test_rest_frame_that_is_not_neutral_is_replaced():
    truth = _truth()
    truth[10] = [0.0, 0.0, 0.5, 0.0]  # the given rest has the jaw half open
    inputs = _inputs(truth, True, rest=10)
    chosen = solving.fit_landmark_motion(inputs, ridge=1e-4, sparsity=0.0)
    kept = solving.fit_landmark_motion(inputs, ridge=1e-4, sparsity=0.0, choose_rest=False)
    np.testing.assert_allclose(chosen[:, 2], truth[:, 2], atol=0.02)
    assert np.abs(kept[:, 2] - truth[:, 2]).mean() > 0.1


def test_dense_solve_blends_fit_and_matching_and_puts_the_gaze_in():
    truth = _truth()
    inputs = _inputs(truth, True)
    fit = solving.fit_landmark_motion(inputs)
    out = solving.solve_dense(inputs, temporal_filter=False).weights
    # the matching has one all-neutral example: the blend is the fit times its share,
    # half for the brow and the smile, a quarter for the jaw (KEY_FIT_SHARES)
    np.testing.assert_allclose(out[:, [0, 3]], 0.5 * fit[:, [0, 3]], atol=1e-6)
    np.testing.assert_allclose(out[:, 2], 0.25 * fit[:, 2], atol=1e-6)
    np.testing.assert_allclose(out[:, 1], truth[:, 1], atol=1e-6)
    alone = solving.solve_dense(inputs, temporal_filter=False, fit_share=1.0).weights
    np.testing.assert_allclose(alone[:, [0, 2, 3]], fit[:, [0, 2, 3]], atol=1e-6)


def test_fit_shares_per_key_by_base_name():
    names = ["jawOpen", "mouthSmile_L", "browInnerUp", "eyeBlinkLeft", "eyeSquint_R"]
    np.testing.assert_array_equal(solving.fit_shares(names), [0.25, 0.5, 0.5, 0.5, 1.0])
    np.testing.assert_array_equal(solving.fit_shares(names, 0.0), [0.0] * 5)
    np.testing.assert_array_equal(solving.fit_shares(["Jaw_Open", "JAW"]), [0.25, 0.5])
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(PipelineError, match="share"):
            solving.fit_shares(names, bad)


def test_a_calibrated_neutral_is_kept_and_saved_with_the_inputs(tmp_path):
    truth = _truth()
    truth[:5] = 0.0
    truth[5:, 2] = np.maximum(truth[5:, 2], 0.3)  # the jaw never closes after the first frames
    inputs = _inputs(truth, False, rest=20)  # measured from a frame with the jaw open
    rest = solving.fit_rest_offsets(inputs, frames=5)  # the neutral of the first five frames
    np.testing.assert_allclose(rest["lower"], inputs.fit_offsets["lower"][0], atol=1e-6)
    kept = solving.fit_landmark_motion(inputs, ridge=1e-4, sparsity=0.0, choose_rest=False)
    assert np.abs(kept[:, 2] - truth[:, 2]).mean() > 0.1  # from the open jaw: wrong
    inputs.fit_rest = rest
    fit = solving.fit_landmark_motion(inputs, ridge=1e-4, sparsity=0.0, choose_rest=False)
    np.testing.assert_allclose(fit[:, 2], truth[:, 2], atol=0.02)  # from the window's neutral
    inputs.save(tmp_path)
    back = SolveInputs.load(tmp_path)
    np.testing.assert_array_equal(back.fit_rest["lower"], rest["lower"])
    again = solving.fit_landmark_motion(back, 1e-4, 0.0, choose_rest=False)
    np.testing.assert_allclose(again, fit, atol=1e-6)


def test_the_landmark_fit_and_the_matching_do_not_depend_on_the_block_size(monkeypatch):
    """A long take is fitted and matched a block of frames at a time: tiny blocks give
    the weights of one block, and the rest offsets are a copy, not a view of the take's."""
    from fpc.core.solve import dense, landmark_fit

    inputs = _inputs(_truth(), direct=True)
    rng = np.random.default_rng(4)
    inputs.take_codes = {h: rng.normal(size=(60, 2)).astype(np.float32) for h in ("upper", "lower")}
    inputs.library_codes = {
        h: rng.normal(size=(9, 2)).astype(np.float32) for h in ("upper", "lower")
    }
    inputs.library_weights = rng.random((9, 4)).astype(np.float32)
    inputs.library_names = [f"p{i}" for i in range(9)]
    whole = solving.blend_weights(inputs, k=3)
    rest = solving.fit_rest_offsets(inputs)
    assert all(v.base is None for v in rest.values())
    monkeypatch.setattr(landmark_fit, "CHUNK_FRAMES", 7)
    monkeypatch.setattr(dense, "_MAX_ELEMENTS", 20)  # 2 queries a block against 9 examples
    np.testing.assert_array_equal(solving.blend_weights(inputs, k=3), whole)


def test_unseen_keys_are_found_by_base_name():
    names = ["cheekPuff_L", "cheek_puff", "CheekPuffRight", "mouthSmile_L", "cheekSquint_L"]
    assert solving.unseen_names(names) == ["cheekPuff_L", "cheek_puff", "CheekPuffRight"]
    assert solving.unseen_names(KEYS) == []


def test_held_keys_are_zero_and_their_motion_goes_to_the_keys_that_make_it(tmp_path):
    truth = _truth()
    truth[:, 3] = 0.0  # the smile never moves: only the jaw makes the lower half's motion
    inputs = _inputs(truth, True)
    # the smile's row is the jaw's, a little weaker: a fit may explain the jaw by it
    inputs.fit_basis["lower"][3] = 0.9 * inputs.fit_basis["lower"][2]
    # the matching's one example is the take's every frame (codes 0) with the smile at 1
    inputs.library_weights = np.array([[0.0, 0.0, 0.0, 1.0]], np.float32)
    free = solving.blend_weights(inputs, fit_share=0.5)
    assert free[:, 3].min() >= 0.5  # the matching's smile, and the fit's share of it
    inputs.held_names = ["mouthSmileLeft"]
    held = solving.blend_weights(inputs, fit_share=0.5)
    assert not held[:, 3].any()
    fit = solving.fit_landmark_motion(inputs, ridge=1e-4, sparsity=0.0)
    assert not fit[:, 3].any()
    np.testing.assert_allclose(fit[:, 2], truth[:, 2], atol=0.02)  # the jaw explains it all
    np.testing.assert_array_equal(held[:, :2], free[:, :2])  # the other half is untouched
    inputs.save(tmp_path)
    assert SolveInputs.load(tmp_path).held_names == ["mouthSmileLeft"]
    # a picked keyframe still sets a held key
    from fpc.core.solve import keyframes as kf

    pose = kf.Pick("smile", np.array([0.0, 0.0, 0.2, 0.8], np.float32))
    pick = kf.Keyframe(frame=10, picks={"lower": pose})
    out = solving.solve_dense(inputs, [pick], temporal_filter=False).weights
    assert out[10, 3] == pytest.approx(0.8, abs=1e-6)
