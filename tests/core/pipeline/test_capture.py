"""Capture without renders: warped identities, training features, the cache key and the
landmark encoder trained on projected landmarks."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.expression.encoder import EncoderBundle
from fpc.core.pipeline import capture
from fpc.core.pipeline.errors import PipelineError
from fpc.core.take.face_detect import TEMPLATE

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _take(frames: int = 12, seed: int = 0, identity: int = 0) -> np.ndarray:
    """``(frames, 68, 2)`` px: the template face (about 120 px), frame 0 neutral, the others
    with random smooth expression offsets; ``identity`` changes the face shape."""
    rng = np.random.default_rng([seed, identity])
    face = TEMPLATE * [120.0, 130.0] + [40.0, 30.0]
    face = face + np.random.default_rng([99, identity]).normal(0, 1.5, face.shape)
    deltas = rng.normal(0, 2.0, (4, 68, 2))
    weights = rng.uniform(0, 1, (frames, 4)) * (rng.random((frames, 4)) < 0.5)
    weights[0] = 0
    return (face + np.einsum("tk,kpc->tpc", weights, deltas)).astype(np.float32)


# ----------------------------------------------------------------- synthetic identities


def test_synthetic_identities_shape_determinism_and_difference():
    lm = _take()
    out = capture.synthetic_identities(lm, 3, seed=5)
    assert out.shape == (3, 12, 68, 2) and out.dtype == np.float32
    np.testing.assert_array_equal(out, capture.synthetic_identities(lm, 3, seed=5))
    assert not np.allclose(out, capture.synthetic_identities(lm, 3, seed=6))
    size = np.ptp(lm[0], axis=0).max()
    for i in range(3):
        moved = np.abs(out[i] - lm).max()
        assert 0.5 < moved < 0.5 * size  # another face, not a different picture
        for j in range(i):
            assert np.abs(out[i] - out[j]).max() > 0.5
        # the face keeps its size within the warp's limits (12 % scale, 6 % shear, bulge)
        ratio = np.ptp(out[i, 0], axis=0) / np.ptp(lm[0], axis=0)
        assert ((ratio > 0.7) & (ratio < 1.35)).all()


def test_synthetic_identities_are_one_smooth_map_for_every_frame():
    lm = _take(frames=10)
    lm[4] = lm[0]  # a frame back at the neutral
    out = capture.synthetic_identities(lm, 2, seed=1).astype(np.float64)
    # zero offsets stay zero: the copy's frame 4 is its own frame 0
    np.testing.assert_allclose(out[:, 4], out[:, 0], atol=1e-6)
    # the same map for every frame: frames reordered (neutral first) come back reordered
    perm = np.r_[0, np.random.default_rng(2).permutation(np.arange(1, 10))]
    reordered = capture.synthetic_identities(lm[perm], 2, seed=1)
    np.testing.assert_allclose(reordered, out[:, perm], atol=1e-4)
    # ... and a quadratic map of the image plane: one fit over all frames explains it
    p = lm.reshape(-1, 2).astype(np.float64)
    p = (p - p.mean(0)) / 100.0
    design = np.stack([np.ones(len(p)), p[:, 0], p[:, 1], p[:, 0] ** 2, p[:, 0] * p[:, 1]], 1)
    design = np.column_stack([design, p[:, 1] ** 2])
    for copy in out:
        q = copy.reshape(-1, 2)
        coef, *_ = np.linalg.lstsq(design, q, rcond=None)
        assert np.abs(design @ coef - q).max() < 1e-3  # px, float32 rounding only
    # the expression motion is carried over: the copy's offsets follow the original's
    offsets = (lm - lm[:1]).reshape(-1)
    for copy in out:
        copy_offsets = (copy - copy[:1]).reshape(-1)
        assert np.corrcoef(offsets, copy_offsets)[0, 1] > 0.9


def test_synthetic_identities_shape_error():
    with pytest.raises(PipelineError, match=r"\(N, 68, 2\), got \(4, 5, 2\)"):
        capture.synthetic_identities(np.zeros((4, 5, 2)), 2)
    with pytest.raises(PipelineError, match=r"\(N, 68, 2\)"):
        capture.synthetic_identities(np.zeros((2, 4, 68, 2)), 2)


# ----------------------------------------------------------------- training features


def test_training_features_relative_to_each_identity_rest_pose():
    lm = np.stack([_take(identity=0), _take(identity=1)])
    feats = capture.training_features(lm, rest_index=0)
    assert len(feats) == 2
    for f in feats:
        assert set(f) == {"face", "mouth", "left_eye", "right_eye"}
        kp, _jac = f["mouth"]
        assert kp.shape == (12, 20, 2)
        np.testing.assert_array_equal(kp[0], 0.0)  # the neutral is the rest
        assert np.abs(kp[1:]).max() > 0
    other = capture.training_features(lm, rest_index=3)[0]["face"][0]
    np.testing.assert_array_equal(other[3], 0.0)


def test_training_features_refuse_nan_and_bad_shapes():
    lm = np.stack([_take(identity=0), _take(identity=1)])
    lm[1, :, 7] = np.nan
    with pytest.raises(PipelineError, match="fpc_landmark") as err:
        capture.training_features(lm)
    assert "Rig panel" in str(err.value)
    with pytest.raises(PipelineError, match=r"\(I, N, 68, 2\), got \(12, 68, 2\)"):
        capture.training_features(_take())


# ----------------------------------------------------------------- cache key


def _key_args() -> dict:
    neutral = np.round(np.random.default_rng(0).uniform(0, 200, (2, 68, 2))) + 0.3
    return dict(
        key_names=["jawOpen", "eyeBlink_L"],
        identity_names=["A", "B"],
        neutral_landmarks=neutral,
        library_weights=np.array([[0.0, 0.0], [1.0, 0.5]]),
    )


def test_cache_key_is_short_and_deterministic():
    key = capture.cache_key(**_key_args())
    assert len(key) == 12 and int(key, 16) >= 0
    assert capture.cache_key(**_key_args()) == key


def _nudge(name: str, index: tuple, by: float):
    """A change of one value of array argument ``name``."""

    def change(args: dict) -> None:
        args[name] = args[name].copy()
        args[name][index] += by

    return change


@pytest.mark.parametrize(
    "change",
    [
        {"key_names": ["jawOpen", "eyeBlink_R"]},
        {"key_names": ["eyeBlink_L", "jawOpen"]},
        {"identity_names": ["A", "C"]},
        _nudge("neutral_landmarks", (1, 30, 0), 0.02),  # beyond the 0.01 px resolution
        _nudge("library_weights", (1, 1), 0.01),
        {"poses": capture.TRAINING_POSES + 1},
        {"schedule_scale": 0.1},
        {"seed": 1},
    ],
    ids=["key", "key-order", "identity", "neutral", "library", "poses", "schedule", "seed"],
)
def test_cache_key_changes_with_what_the_encoder_depends_on(change):
    base = capture.cache_key(**_key_args())
    args = _key_args()
    if callable(change):
        change(args)
    else:
        args.update(change)
    assert capture.cache_key(**args) != base


def test_cache_key_ignores_sub_resolution_changes():
    base = capture.cache_key(**_key_args())
    args = _key_args()
    args["neutral_landmarks"] = args["neutral_landmarks"] + 0.001  # below 0.01 px
    args["library_weights"] = args["library_weights"] + 1e-6
    assert capture.cache_key(**args) == base
    assert capture.cache_key(**{**_key_args(), "schedule_scale": capture.SCHEDULE_SCALE}) == base


# ----------------------------------------------------------------- encoder training


def test_train_landmark_encoder_two_identities(tmp_path):
    lm = np.stack([_take(20, identity=0), _take(20, identity=1)])
    out = tmp_path / "enc" / "capture.pt"
    messages = []
    bundle = capture.train_landmark_encoder(
        lm, out, ["k0", "k1", "k2"], ["A", "B"], schedule_scale=0.002, notify=messages.append
    )
    assert out.is_file() and not out.with_name(out.name + ".partial").exists()
    loaded = EncoderBundle.load(out)
    assert loaded.extra["key_names"] == ["k0", "k1", "k2"]
    assert loaded.extra["train_identities"] == ["A", "B"]
    assert loaded.extra["capture_encoder_version"] == capture.CAPTURE_ENCODER_VERSION
    assert loaded.config.identities == 2 and loaded.config.features == "exact"
    assert loaded.config.image_size == 256
    feats = capture.training_features(lm)[0]
    for half in ("upper", "lower"):
        np.testing.assert_allclose(
            loaded.encode(feats, half), bundle.encode(feats, half), atol=1e-5
        )
    assert any("2 identities x 20 poses" in m for m in messages)
    assert not any("warped" in m for m in messages)


def test_train_landmark_encoder_one_identity_adds_warped_copies(tmp_path):
    lm = _take(20)[None]
    out = tmp_path / "one.pt"
    messages = []
    capture.train_landmark_encoder(
        lm, out, ["k0"], ["Solo"], schedule_scale=0.002, notify=messages.append
    )
    loaded = EncoderBundle.load(out)
    n = capture.SYNTHETIC_IDENTITIES
    names = loaded.extra["train_identities"]
    assert names == ["Solo"] + [f"warped:Solo:{i}" for i in range(n)]
    assert loaded.config.identities == 1 + n
    assert any("warped copies" in m for m in messages)
