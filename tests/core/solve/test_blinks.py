"""Blinks kept: the lid closure, its fast rises as a floor under eyeBlink, the same frame
by frame (live) as over a whole take, and the floor carried by the solve's inputs."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.solve import blinks
from fpc.core.solve.inputs import SolveInputs


def test_lid_closure_by_hand():
    openness = np.array([[0.3, 0.3], [0.15, 0.0], [np.nan, 0.45]])
    closure = blinks.lid_closure(openness, np.array([0.3, 0.3]))
    np.testing.assert_allclose(closure, [[0, 0], [0.5, 1], [0, -0.5]])


def _take(frames: int = 60) -> np.ndarray:
    c = np.zeros((frames, 2))
    c[20:23] = 0.75  # a 3-frame blink of both eyes
    c[40:60, 1] = np.linspace(0.0, 0.6, 20)  # the left lid lowering slowly (a squint)
    return c


def test_a_fast_closure_is_a_blink_and_a_slow_one_is_not():
    c = _take()
    floor = blinks.blink_floor(c, fps=25.0, floor=0.2, depth=0.9)
    assert floor.shape == (60, 2) and floor.dtype == np.float32
    np.testing.assert_allclose(floor[20:23], (0.75 - 0.2) / 0.7, atol=1e-6)
    assert not floor[:20].any() and not floor[23:40].any()
    # the squint's rise over the median of the 10 frames before it stays below 0.2
    assert floor[40:, 1].max() == 0.0
    shut = np.r_[np.zeros((10, 2)), np.ones((2, 2))]
    np.testing.assert_array_equal(blinks.blink_floor(shut, 25.0, depth=0.9)[10:], 1.0)  # at most 1
    by_default = (1.0 - blinks.FLOOR) / (blinks.DEPTH - blinks.FLOOR)
    np.testing.assert_allclose(blinks.blink_floor(shut, 25.0)[10:], min(by_default, 1.0))


def test_no_frames_give_no_floor():
    assert blinks.blink_floor(np.zeros((0, 2)), 25.0).shape == (0, 2)


def test_frame_by_frame_with_its_history_reads_the_whole_take_s_values():
    c = _take()
    whole = blinks.blink_floor(c, 25.0)
    n = blinks.window_frames(25.0)
    assert n == 10
    history = np.zeros((0, 2))
    for t in range(len(c)):
        one = blinks.blink_floor(c[t : t + 1], 25.0, history)
        history = np.vstack([history, c[t : t + 1]])[-n:]
        np.testing.assert_allclose(one[0], whole[t], atol=1e-6)


def test_blink_weights_are_named_per_eye_and_need_a_rest_gap():
    openness = np.full((30, 2), 0.3)
    openness[12:15, 0] = 0.03  # the subject's right eye shuts
    weights = blinks.blink_weights(openness, np.array([0.3, 0.3]), 25.0)
    assert list(weights) == ["eyeBlinkRight", "eyeBlinkLeft"]
    want = (0.9 - blinks.FLOOR) / (blinks.DEPTH - blinks.FLOOR)  # closure 0.9, from 0
    np.testing.assert_allclose(weights["eyeBlinkRight"][12:15], want, atol=1e-6)
    assert not weights["eyeBlinkLeft"].any() and not weights["eyeBlinkRight"][:12].any()
    assert blinks.blink_weights(openness, None, 25.0) is None
    assert blinks.blink_weights(openness, np.array([np.nan, 0.3]), 25.0) is None


def _inputs(floor: np.ndarray | None) -> SolveInputs:
    t = 5
    return SolveInputs(
        key_names=["eyeBlink_L", "jawOpen", "eyeLookUp_L"],
        halves=["upper", "lower", "upper"],
        take_codes={h: np.zeros((t, 2), np.float32) for h in ("upper", "lower")},
        library_codes={h: np.zeros((1, 2), np.float32) for h in ("upper", "lower")},
        library_weights=np.zeros((1, 3), np.float32),
        library_names=["neutral"],
        direct_names=["eyeLookUp_L"],
        direct_weights=np.full((t, 1), 0.25, np.float32),
        floor_names=["eyeBlink_L"] if floor is not None else [],
        floor_weights=floor,
    )


def test_the_floor_raises_a_key_and_survives_a_save(tmp_path):
    floor = np.array([[0.0], [0.9], [0.1], [0.0], [0.0]], np.float32)
    inputs = _inputs(floor)
    solved = np.full((5, 3), 0.3, np.float32)
    out = inputs.with_floor(solved)
    np.testing.assert_allclose(out[:, 0], [0.3, 0.9, 0.3, 0.3, 0.3])  # max, never lower
    np.testing.assert_allclose(out[:, 1:], 0.3)
    assert solved[1, 0] == pytest.approx(0.3)  # a copy
    direct = inputs.with_direct(out)
    np.testing.assert_allclose(direct[:, 2], 0.25)  # direct keys replace
    np.testing.assert_allclose(direct[:, :2], out[:, :2])
    inputs.save(tmp_path)
    again = SolveInputs.load(tmp_path)
    assert again.floor_names == ["eyeBlink_L"]
    np.testing.assert_array_equal(again.floor_weights, floor)
    _inputs(None).save(tmp_path / "none")
    assert SolveInputs.load(tmp_path / "none").floor_weights is None
