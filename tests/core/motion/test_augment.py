"""Pair-consistent augmentation of motion-model training pairs (core.motion.augment)."""

from __future__ import annotations

import numpy as np

from fpc.core.common import regions as R
from fpc.core.motion.augment import apply_colour, colour_params, flip_pair
from fpc.core.motion.data import RENDER, FrameGroup, TrainingData


def _face(size: int = 8) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    image = np.zeros((size, size, 3), np.uint8)
    image[2:6, 1:7] = [100, 150, 200]
    image[3, 1] = [10, 20, 30]  # marks the image's left side
    masks = {r: np.zeros((size, size), bool) for r in R.REGIONS}
    masks[R.FACE][2:6, 1:7] = True
    masks[R.LEFT_EYE][2, 1:3] = True
    masks[R.RIGHT_EYE][2, 5:7] = True
    masks[R.MOUTH][5, 2:6] = True
    return image, masks


def test_flip_mirrors_frames_and_swaps_the_eye_masks():
    image, masks = _face()
    src, drv, out = flip_pair(image, image.copy(), masks)
    np.testing.assert_array_equal(src, image[:, ::-1])
    np.testing.assert_array_equal(drv[3, 6], [10, 20, 30])
    np.testing.assert_array_equal(out[R.FACE], masks[R.FACE][:, ::-1])
    np.testing.assert_array_equal(out[R.LEFT_EYE], masks[R.RIGHT_EYE][:, ::-1])
    np.testing.assert_array_equal(out[R.RIGHT_EYE], masks[R.LEFT_EYE][:, ::-1])
    assert out[R.LEFT_EYE][2, 1:3].all()  # the left-eye model keeps the eye on its side
    only_face = flip_pair(image, image, {R.FACE: masks[R.FACE]})[2]
    assert set(only_face) == {R.FACE}


def test_colour_change_keeps_black_black_and_matches_hand_values():
    image, masks = _face()
    same = apply_colour(image, np.ones(6))
    np.testing.assert_array_equal(same, image)
    brighter = apply_colour(image, np.array([1.1, 1, 1, 1, 1, 1]))
    np.testing.assert_array_equal(brighter[2, 2], [110, 165, 220])
    assert (brighter[~masks[R.FACE]] == 0).all()
    # Full desaturation: every face pixel becomes its grey level 0.299 R + 0.587 G + 0.114 B.
    grey = apply_colour(image, np.array([1, 1, 0, 1, 1, 1]))
    np.testing.assert_array_equal(grey[2, 2], [141, 141, 141])
    gains = apply_colour(image, np.array([1, 1, 1, 0.5, 1, 2]))
    np.testing.assert_array_equal(gains[2, 2], [50, 150, 255])  # 400 clipped
    params = colour_params(np.random.default_rng(0), 0.1)
    assert params.shape == (6,)
    assert (np.abs(params[:3] - 1) <= 0.1).all() and (np.abs(params[3:] - 1) <= 0.05).all()


def test_training_pairs_share_one_augmentation():
    image, masks = _face()
    group = FrameGroup(RENDER, "one", image[None], {r: m[None] for r, m in masks.items()})
    data = TrainingData([group], flip=1.0, colour=0.3)
    batch = data.sample(np.random.default_rng(0), 16)
    np.testing.assert_array_equal(batch.source, batch.driving)  # same frame, same change
    assert len({batch.driving[b].tobytes() for b in range(16)}) == 16  # a new change per pair
    # Flipped: the marker pixel now differs from its neighbour on the image's right side.
    assert (batch.driving[:, 3, 6] != batch.driving[:, 3, 5]).any(axis=-1).all()
    np.testing.assert_array_equal(batch.driving[:, 3, 1], batch.driving[:, 3, 2])
    assert batch.masks[R.LEFT_EYE][:, 2, 1:3].all() and not batch.masks[R.LEFT_EYE][:, 2, 5:].any()
    plain = TrainingData([group]).sample(np.random.default_rng(0), 2)
    np.testing.assert_array_equal(plain.driving[0], image)
