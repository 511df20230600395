"""Training the motion model: data pairs, loss behaviour, checkpoints, resume, inference."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fpc.core.common import integrity
from fpc.core.common import regions as R
from fpc.core.common.fileio import DamagedFileError, FormatError
from fpc.core.common.progress import Cancelled
from fpc.core.motion.checkpoint import CHECKPOINT_FORMAT, MotionModelError, load_checkpoint
from fpc.core.motion.config import TINY_OVERRIDES, make_config
from fpc.core.motion.data import RECORDING, RENDER, FrameGroup, TrainingData, groups_from_dataset
from fpc.core.motion.inference import MotionModel, style_transfer_expressions
from fpc.core.motion.losses import background_loss
from fpc.core.motion.status import read_status
from fpc.core.motion.synthetic import synthetic_groups, write_synthetic_dataset
from fpc.core.motion.train import Trainer, check_resumable, images_to_tensor, train_motion

pytestmark = pytest.mark.usefixtures("one_torch_thread")


# A tiny model: 32 px, 8-32 channels (about 0.1 s per step on one core).
TINY = dict(TINY_OVERRIDES, kp_num_blocks=3, pyramid_scales=(1.0, 0.5))


@pytest.fixture(scope="module")
def data():
    return TrainingData(synthetic_groups(3, 12, 32), 0.5)


def test_pairs_come_from_one_group_and_mix_renders_and_recordings():
    def group(kind, value):
        images = np.full((3, 4, 4, 3), value, np.uint8)
        images[:, 0, 0, 0] = [0, 1, 2]  # frame id
        masks = {r: np.zeros((3, 4, 4), bool) for r in R.REGIONS}
        return FrameGroup(kind, f"{kind}{value}", images, masks)

    data = TrainingData([group(RENDER, 10), group(RENDER, 20), group(RECORDING, 30)], p_render=0.5)
    batch = data.sample(np.random.default_rng(0), 400)
    assert batch.source.shape == (400, 4, 4, 3) and batch.masks[R.MOUTH].shape == (400, 4, 4)
    np.testing.assert_array_equal(batch.source[:, 1, 1, 0], batch.driving[:, 1, 1, 0])
    assert (batch.source[:, 0, 0, 0] != batch.driving[:, 0, 0, 0]).all()  # distinct frames
    renders = np.mean([k == RENDER for k in batch.kinds])
    assert 0.42 < renders < 0.58
    assert set(batch.source[np.array(batch.kinds) == RECORDING, 1, 1, 0]) == {30}
    only = TrainingData([group(RECORDING, 30)], p_render=0.5).sample(np.random.default_rng(0), 10)
    assert only.kinds == [RECORDING] * 10
    with pytest.raises(ValueError, match="no training frames"):
        TrainingData([])


def test_dataset_groups_are_cropped_masked_renders(tmp_path):
    write_synthetic_dataset(tmp_path / "ds", identities=2, samples=3, size=48)
    groups = groups_from_dataset(tmp_path / "ds", 32, max_frames=2)
    assert [g.kind for g in groups] == [RENDER, RENDER] and len(groups[0]) == 2
    g = groups[0]
    assert g.images.shape == (2, 32, 32, 3) and set(g.masks) == set(R.REGIONS)
    assert (g.images[~g.masks[R.FACE]] == 0).all()  # black background outside the face
    assert g.masks[R.MOUTH].sum() < g.masks[R.FACE].sum()


def _held_out_bg(trainer, batch):
    trainer.net.eval()
    with torch.no_grad():
        kp = trainer.net.models[R.FACE].detector(images_to_tensor(batch.driving, trainer.device))
    background = 1 - torch.from_numpy(batch.masks[R.FACE]).float()
    return background_loss(kp["heatmap"], background).item()


def test_training_lowers_reconstruction_and_l_bg_keeps_keypoints_on_the_face(data):
    held = TrainingData(synthetic_groups(2, 8, 32, seed=5)).sample(np.random.default_rng(1), 8)
    results = {}
    for lam in (5.0, 0.0):
        trainer = Trainer(make_config("cpu", regions="full", lambda_bg=lam, **TINY), "cpu")
        for _ in range(30):
            trainer.step(data)
        rec = trainer.history["reconstruction"]
        results[lam] = (np.mean(rec[:5]), np.mean(rec[-5:]), _held_out_bg(trainer, held))
    for first, last, _ in results.values():
        assert last < 0.85 * first
    assert results[5.0][2] < 0.5 * results[0.0][2]


def test_resume_gives_the_same_state_as_an_uninterrupted_run(tmp_path, data):
    cfg = make_config("cpu", regions="full", **TINY)
    straight = train_motion(cfg, data, tmp_path / "a.pt", 4, device="cpu")
    calls = []

    def cancel_after_two():
        calls.append(1)
        return len(calls) >= 2

    with pytest.raises(Cancelled):
        train_motion(cfg, data, tmp_path / "b.pt", 4, should_cancel=cancel_after_two, device="cpu")
    assert load_checkpoint(tmp_path / "b.pt")["iteration"] == 2
    resumed = train_motion(cfg, data, tmp_path / "b.pt", 4, device="cpu")
    assert resumed.iteration == straight.iteration == 4
    for (name, a), b in zip(
        straight.net.state_dict().items(), resumed.net.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b), name
    assert straight.history == resumed.history
    sa, sb = straight.optimizer.state_dict()["state"], resumed.optimizer.state_dict()["state"]
    assert all(torch.equal(sa[k]["exp_avg"], sb[k]["exp_avg"]) for k in sa)
    status = read_status(tmp_path / "b.pt")
    assert (
        status["iteration"] == 4
        and status["preset"] == "cpu"
        and "reconstruction" in status["losses"]
    )


def test_checkpoint_of_other_version_or_config_is_refused(tmp_path, data):
    cfg = make_config("cpu", regions="full", **TINY)
    train_motion(cfg, data, tmp_path / "m.pt", 1, device="cpu")
    other = make_config("cpu", regions="full", **{**TINY, "kp_block_expansion": 4})
    with pytest.raises(
        MotionModelError,
        match=r"m\.pt: was trained with another configuration \(kp_block_expansion",
    ):
        train_motion(other, data, tmp_path / "m.pt", 2, device="cpu")
    payload = torch.load(tmp_path / "m.pt", weights_only=True)
    payload["version"] = 99
    torch.save(integrity.with_checksum(payload), tmp_path / "v99.pt")
    with pytest.raises(FormatError, match="v99.pt: fpc-motion-model version 99 is not supported"):
        MotionModel.load(tmp_path / "v99.pt", "cpu")
    payload["version"] = 1  # the losses before the paper's eq. 2 / eq. 3
    del payload[integrity.CHECKSUM_KEY]  # version 1 files carried none
    torch.save(payload, tmp_path / "v1.pt")
    with pytest.raises(
        FormatError,
        match=r"v1\.pt: fpc-motion-model version 1 is not supported.*; retrain it with `fpc train-motion",
    ):
        MotionModel.load(tmp_path / "v1.pt", "cpu")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(FormatError, match="junk.pt: not an FPC fpc-motion-model file"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(FileNotFoundError, match="none.pt: motion model not found"):
        load_checkpoint(tmp_path / "none.pt")
    assert payload["format"] == CHECKPOINT_FORMAT


def test_damaged_checkpoint_is_refused_and_set_aside_when_resuming(tmp_path, data):
    cfg = make_config("cpu", regions="full", **TINY)
    train_motion(cfg, data, tmp_path / "m.pt", 1, device="cpu")
    raw = bytearray((tmp_path / "m.pt").read_bytes())
    raw[len(raw) // 2] ^= 0x01  # one bit of some tensor
    (tmp_path / "m.pt").write_bytes(bytes(raw))
    with pytest.raises(DamagedFileError, match=r"m\.pt: damaged \(.*\); retrain it"):
        MotionModel.load(tmp_path / "m.pt", "cpu")
    with pytest.warns(integrity.DamagedFileWarning, match="starts from iteration 0"):
        assert check_resumable(cfg, tmp_path / "m.pt") == 0
    assert (tmp_path / "m.pt.damaged").read_bytes() == bytes(raw)
    assert train_motion(cfg, data, tmp_path / "m.pt", 1, device="cpu").iteration == 1


def test_motion_model_inference_api(tmp_path, data):
    cfg = make_config("cpu", **TINY)
    train_motion(cfg, data, tmp_path / "m.pt", 1, device="cpu")
    model = MotionModel.load(tmp_path / "m.pt", "cpu")
    assert model.regions == R.REGIONS and model.image_size == 32 and model.iteration == 1
    group = data.by_kind[RENDER][0]
    images = np.stack(
        [np.kron(im, np.ones((2, 2, 1), np.uint8)) for im in group.images[:5]]
    )  # 64 px
    feats = model.keypoints(images)
    for region in R.REGIONS:
        kp, jac = feats[region]
        k = R.KEYPOINTS_PER_REGION[region]
        assert kp.shape == (5, k, 2) and jac.shape == (5, k, 2, 2) and kp.dtype == np.float32
    small = model.keypoints(images, batch_size=2)
    np.testing.assert_allclose(small[R.MOUTH][0], feats[R.MOUTH][0], atol=1e-5)
    as_float = model.keypoints(torch.from_numpy(images).float() / 255)
    np.testing.assert_allclose(as_float[R.FACE][0], feats[R.FACE][0], atol=1e-5)
    shifted = model.keypoints(images, shifted=True)
    assert shifted[R.FACE][0].shape == (5, 24, 2)
    assert not np.allclose(shifted[R.FACE][0], feats[R.FACE][0])
    # Sec. 5.4: detection on the frames re-made from the first by the merged model with the
    # frames' own masks (self_transfer is that image, rounded to uint8).
    masks = {r: m[:5] for r, m in group.masks.items()}
    merged = model.keypoints(images, shifted=True, masks=masks)
    remade = model.self_transfer(images, masks=masks)
    assert remade.shape == (5, 32, 32, 3) and remade.dtype == np.uint8
    again = model.keypoints(remade)
    for region in R.REGIONS:
        np.testing.assert_allclose(merged[region][0], again[region][0], atol=0.02)
    assert not np.allclose(merged[R.MOUTH][0], shifted[R.MOUTH][0], atol=1e-4)
    out = model.transfer(
        group.images[0], group.images[:3], masks={r: m[:3] for r, m in group.masks.items()}
    )
    assert out.shape == (3, 32, 32, 3) and out.dtype == np.uint8
    styled = style_transfer_expressions(model, group.images[0], group.images[1:4], group.images[0])
    assert styled.shape == (3, 32, 32, 3)
    with pytest.raises(ValueError, match="2 source images for 3 driving images"):
        model.transfer(group.images[:2], group.images[:3])


def test_training_follows_fomms_learning_rate_milestones(tmp_path, data):
    # 3 groups x 4 repeats / batch 4: an epoch is 3 steps; x0.1 from epoch 1 on.
    cfg = make_config("cpu", regions="full", **TINY, num_repeats=4, epoch_milestones=(1,))
    trainer = train_motion(cfg, data, tmp_path / "m.pt", 3, device="cpu")
    assert trainer.steps_per_epoch == 3
    assert trainer.optimizer.param_groups[0]["lr"] == pytest.approx(cfg.lr)
    trainer = train_motion(cfg, data, tmp_path / "m.pt", 4, device="cpu")  # resumed
    assert trainer.optimizer.param_groups[0]["lr"] == pytest.approx(0.1 * cfg.lr)
    assert load_checkpoint(tmp_path / "m.pt")["steps_per_epoch"] == 3


def test_mixed_precision_and_channels_last_train_the_same_model(data):
    from fpc.core.motion.train import resolve_amp

    cfg = make_config("cpu", regions="full", **TINY)
    plain = Trainer(cfg, "cpu")
    last = Trainer(cfg, "cpu", channels_last=True)
    half = Trainer(cfg, "cpu", amp="bf16")
    for _ in range(2):
        a, b, c = plain.step(data), last.step(data), half.step(data)
    assert b["total"] == pytest.approx(a["total"], rel=1e-4)
    assert np.isfinite(c["total"]) and c["total"] == pytest.approx(a["total"], rel=0.05)
    assert half.amp_dtype == torch.bfloat16 and half.scaler is None
    assert resolve_amp("auto", torch.device("cpu")) is None
    assert resolve_amp("fp16", torch.device("cpu")) == torch.float16
    with pytest.raises(ValueError, match="unknown amp 'fast'"):
        resolve_amp("fast", torch.device("cpu"))
