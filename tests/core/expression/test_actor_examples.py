"""Sec. 5.3's actor examples (core.actor_examples) and one-box sequence crops."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.common import regions as R
from fpc.core.expression import actor_examples as ax
from fpc.core.motion.synthetic import synthetic_group, synthetic_groups
from fpc.core.take.face_masks import (
    DEFAULT_MARGIN,
    crop_box_from_landmarks,
    prepare_face,
    prepare_sequence,
)


def test_neutral_sample_is_the_smallest_total_weight():
    poses = np.array([[0.5, 0.0], [0.1, -0.05], [0.0, 0.3]])
    assert ax.neutral_sample(poses) == 1
    with pytest.raises(ValueError, match="non-empty"):
        ax.neutral_sample(np.zeros((0, 3)))


def test_representative_frame_is_nearest_the_median_face():
    kp = np.array([[[0.0, 0.0]], [[1.0, 0.0]], [[0.2, 0.1]], [[5.0, 5.0]], [[0.3, 0.0]]])
    jac = np.zeros((5, 1, 2, 2))
    # Median point (0.3, 0.0): frame 4 is on it, frame 2 is 0.14 away.
    assert ax.representative_frame({"face": (kp, jac)}) == 4
    # Regions add up: a mouth whose median (3, 0) is frame 2 makes frame 2 the nearest.
    mouth = np.array([[[9.0, 0.0]], [[9.0, 0.0]], [[3.0, 0.0]], [[0.0, 0.0]], [[1.0, 0.0]]])
    assert ax.representative_frame({"face": (kp, jac), "mouth": (mouth, jac)}) == 2


def test_prepare_sequence_uses_one_box_for_every_frame():
    group, _expr, landmarks = synthetic_group(0, 3, 64)
    landmarks[1, 5:12] += [0.0, 8.0]  # frame 1 opens its jaw: its own box would grow
    crops, masks = prepare_sequence(group.images, landmarks, size=32)
    assert crops.shape == (3, 32, 32, 3) and crops.dtype == np.uint8
    assert set(masks) == set(R.REGIONS) and masks["face"].shape == (3, 32, 32)
    assert (crops[~masks["face"]] == 0).all()
    # Every frame is cut with the median landmarks' box, margins scaled to 32 px.
    box = crop_box_from_landmarks(np.median(landmarks, axis=0))
    for i in range(3):
        face = prepare_face(
            group.images[i], landmarks[i], 32, DEFAULT_MARGIN * 32 / 256, crop_box=box
        )
        np.testing.assert_array_equal(crops[i], face.image)
        np.testing.assert_array_equal(masks["mouth"][i], face.masks["mouth"])
    own_box = prepare_face(group.images[1], landmarks[1], 32).crop_box
    assert not np.array_equal(own_box, box)  # so the test tells the two apart
    with pytest.raises(ValueError, match="3 images but 2 landmark sets"):
        prepare_sequence(group.images, landmarks[:2])


def test_actor_wears_every_rendered_expression():
    torch = pytest.importorskip("torch")
    from fpc.core.motion.config import TINY_OVERRIDES, make_config
    from fpc.core.motion.inference import MotionModel
    from fpc.core.motion.model import MotionNetwork

    torch.manual_seed(0)
    cfg = make_config("cpu", **TINY_OVERRIDES)
    model = MotionModel(MotionNetwork(cfg).eval())
    actor, renders = synthetic_groups(2, 5, 32)
    messages = []
    worn = ax.actor_wearing(
        model, actor.images, actor.masks, renders.images, 0, batch=2, progress=messages.append
    )
    feats = ax.wearing_features(model, worn, batch=2)
    for region, k in cfg.num_keypoints.items():
        kp, jac = feats[region]
        assert kp.shape == (5, k, 2) and jac.shape == (5, k, 2, 2)
        np.testing.assert_allclose(np.median(kp, axis=0), 0.0, atol=1e-6)  # relative
    assert messages and messages[0].startswith("actor frame ")
    with pytest.raises(ValueError, match="neutral sample 9 outside"):
        ax.actor_wearing(model, actor.images, actor.masks, renders.images, 9)
    with pytest.raises(ValueError, match=r"\(T, S, S, 3\)"):
        ax.actor_wearing(model, actor.images[0], actor.masks, renders.images, 0)
