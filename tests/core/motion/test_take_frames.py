"""The landmark model's view of a take: every frame's own hull and region masks."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from synthetic_media import preprocess_haar, write_take_video

from fpc.core.common import regions as R
from fpc.core.motion.data import (
    group_from_take,
    iter_take_frames,
    take_frame_masks,
    take_training_frames,
)
from fpc.core.take import face_masks
from fpc.core.take.store import DETECTED, iter_faces


@pytest.fixture(scope="module")
def helmet_take(tmp_path_factory):
    folder = tmp_path_factory.mktemp("take")
    write_take_video(folder / "actor.avi")
    return preprocess_haar(folder / "actor.avi", folder / "helmet.fpctake", helmet=True, every=3)


def test_every_frame_gets_its_own_hull_and_masks_not_the_takes_union(helmet_take):
    take = helmet_take
    frames = np.flatnonzero(take.face_found)[:6]
    got = list(iter_take_frames(take, batch=4, frames=frames))
    stored = list(iter_faces(take, batch=4, frames=frames))
    assert [len(g[0]) for g in got] == [4, 2]
    for (idx, images, masks), (_, union_images, union_masks) in zip(got, stored, strict=True):
        for b, frame in enumerate(idx):
            own = face_masks.region_masks(take.landmarks[frame], 256, take.margin)
            for r in R.REGIONS:
                np.testing.assert_array_equal(masks[r][b], own[r])
                if take.status[frame] == DETECTED:  # the stored union covers these frames
                    assert not (masks[r][b] & ~union_masks[r][b]).any()
            assert (images[b][~own[R.FACE]] == 0).all()
            both = own[R.FACE] & union_masks[R.FACE][b]  # the same crop
            np.testing.assert_array_equal(images[b][both], union_images[b][both])
    # The mouth opens and closes in the clip: the union is larger than some frame's mask.
    sizes = [m.sum() for _, _, ms in got for m in ms[R.MOUTH]]
    assert min(sizes) < got[0][2][R.MOUTH].shape[-1] ** 2
    assert min(sizes) < stored[0][2][R.MOUTH][0].sum()


def test_training_frames_are_the_detected_ones(helmet_take):
    frames = take_training_frames(helmet_take)
    assert len(frames) >= 2
    assert (helmet_take.status[frames] == DETECTED).all()
    assert len(frames) < helmet_take.face_found.sum()  # every=3: the rest were filled in


def test_take_group_uses_detected_frames_and_warns_on_estimated_landmarks(helmet_take):
    heard = []
    group = group_from_take(helmet_take.folder, 32, max_frames=100, notify=heard.append)
    assert len(group) == len(take_training_frames(helmet_take))
    assert (group.images[~group.masks[R.FACE]] == 0).all()
    if helmet_take.landmark_source == "estimated":
        assert "landmarks were estimated from the face box" in heard[0]
    else:
        assert heard == []


def test_a_users_region_polygon_stays(helmet_take, tmp_path):
    import shutil

    from fpc.core.take.preprocess import set_overrides

    copy = shutil.copytree(helmet_take.folder, tmp_path / "copy.fpctake")
    square = [[100.0, 150.0], [150.0, 150.0], [150.0, 200.0], [100.0, 200.0]]
    take = set_overrides(copy, masks={R.MOUTH: square})
    frame = int(np.flatnonzero(take.face_found)[0])
    masks = take_frame_masks(take, frame)
    np.testing.assert_array_equal(masks[R.MOUTH], face_masks.polygon_mask(np.array(square), 256))
    own = face_masks.region_masks(take.landmarks[frame], 256, take.margin)
    np.testing.assert_array_equal(masks[R.FACE], own[R.FACE])


def test_take_keypoints_through_the_shifted_detector(helmet_take):
    """Sec. 5.4 on a take: the frames re-made from the take's first face frame by the
    merged model with each frame's own masks, batch after batch, then detected."""
    from fpc.core.motion.config import TINY_OVERRIDES, make_config
    from fpc.core.motion.inference import MotionModel
    from fpc.core.motion.model import MotionNetwork
    from fpc.core.pipeline.takes import take_motion_features

    torch.manual_seed(0)
    model = MotionModel(MotionNetwork(make_config("cpu", **TINY_OVERRIDES)))
    frames, shifted = take_motion_features(helmet_take, model, shifted=True, batch=5)
    _, plain = take_motion_features(helmet_take, model, shifted=False, batch=5)
    np.testing.assert_array_equal(frames, np.flatnonzero(helmet_take.face_found))
    parts = list(iter_take_frames(helmet_take, batch=64))
    assert len(parts) == 1
    _, images, masks = parts[0]
    want = model.keypoints(images, shifted=True, reference=images[0], masks=masks)
    for region in R.REGIONS:
        np.testing.assert_allclose(shifted[region][0], want[region][0], atol=1e-5)
        np.testing.assert_allclose(plain[region][0], model.keypoints(images)[region][0], atol=1e-5)
        assert not np.allclose(shifted[region][0], plain[region][0], atol=1e-4)
    threads = torch.get_num_threads()
    runs = {}
    try:
        for count in (1, 2):  # one stream; two streams of one thread each
            torch.set_num_threads(count)
            runs[count] = take_motion_features(helmet_take, model, shifted=True, batch=5)
    finally:
        torch.set_num_threads(threads)
    np.testing.assert_array_equal(runs[2][0], runs[1][0])
    for region in R.REGIONS:
        np.testing.assert_allclose(runs[2][1][region][0], runs[1][1][region][0], atol=1e-5)
