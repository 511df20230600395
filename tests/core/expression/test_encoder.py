"""Expression encoder: sizes, eq. 5, the input jitter, training, checkpoints (Sec. 5.1, 5.3)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fpc.core.common import integrity
from fpc.core.common.fileio import DamagedFileError, FormatError
from fpc.core.common.progress import Cancelled
from fpc.core.common.regions import HALF_REGIONS, REGION_LANDMARKS
from fpc.core.expression import encoder as enc
from fpc.core.expression.features import features_from_landmarks
from fpc.core.expression.matching import matching_accuracy, neutral_normalised
from fpc.core.expression.training import (
    Schedule,
    _Grouped,
    apply_jitter,
    eq5_loss,
    jitter_params,
    train_expression_encoders,
)


def toy_rig(identities: int, samples: int, keys: int = 12, seed: int = 0, size: int = 64):
    """Poses ``(S, keys)`` and 68 landmarks ``(I, S, 68, 2)`` px of a toy 2-D blendshape rig.

    Each identity has its own neutral shape, expression scale and per-key strength, so the
    same weights move its landmarks differently. Pose 0 is neutral.
    """
    rng = np.random.default_rng(seed)
    base = rng.uniform(-0.5, 0.5, (68, 2))
    deltas = rng.normal(0, 0.04, (keys, 68, 2))
    poses = (rng.random((samples, keys)) < 0.3) * rng.random((samples, keys))
    poses[0] = 0
    out = []
    for a in range(identities):
        r = np.random.default_rng([seed, a])
        shape = base + r.normal(0, 0.04, (68, 2))
        scale = r.uniform(0.8, 1.2)
        strength = r.uniform(0.7, 1.3, keys)
        lm = shape[None] + scale * np.einsum("sm,mkd->skd", poses * strength, deltas)
        out.append(((lm * 0.8 + 1) * size / 2).astype(np.float32))
    return poses.astype(np.float32), np.stack(out)


def test_encoder_and_decoder_layer_sizes():
    model = enc.ExpressionEncoder(input_dim=408, identities=5)
    lin = [(m.in_features, m.out_features) for m in model.encoder if isinstance(m, torch.nn.Linear)]
    assert lin == [(408, 64), (64, 48), (48, 32), (32, 32)]
    lin = [(m.in_features, m.out_features) for m in model.decoder if isinstance(m, torch.nn.Linear)]
    assert lin == [(32 + 5, 32), (32, 48), (48, 64), (64, 408)]
    assert sum(isinstance(m, torch.nn.ReLU) for m in model.encoder) == 3
    assert isinstance(model.encoder[-1], torch.nn.Linear)  # the code is linear
    x = torch.zeros(3, 408)
    assert model.encode(x).shape == (3, 32)
    assert model(x, torch.tensor([0, 4, 2])).shape == (3, 408)


def test_decoder_sees_the_identity_one_hot():
    torch.manual_seed(0)
    model = enc.ExpressionEncoder(6, identities=3)
    code = torch.randn(1, 32)
    out = [model.decode(code, torch.tensor([i])) for i in range(3)]
    assert not torch.allclose(out[0], out[1])
    first = model.decoder[0]
    expected = first(torch.cat([code, torch.tensor([[0.0, 1.0, 0.0]])], 1))
    assert torch.allclose(model.decoder[:1](torch.cat([code, torch.eye(3)[1:2]], 1)), expected)


def test_expression_loss_eq5_hand_computed():
    decoded = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    target = torch.tensor([[0.0, 2.0], [3.0, 2.0]])
    assert enc.expression_loss(decoded, target).item() == pytest.approx((1 + 0 + 0 + 4) / 4)


def test_eq5_loss_is_latent_plus_reconstruction_of_the_separate_models():
    torch.manual_seed(2)
    models = [enc.ExpressionEncoder(d, 3) for d in (6, 4)]
    grouped = _Grouped(models, 6)
    xa, xb = torch.randn(2, 5, 6), torch.randn(2, 5, 6)
    xa[1, :, 4:] = xb[1, :, 4:] = 0  # the narrower model's padding
    ident = torch.tensor([0, 2, 1, 1, 0])
    onehot = torch.nn.functional.one_hot(ident, 3).float().expand(2, 5, 3)
    mask = torch.zeros(2, 1, 6)
    mask[0, :, :6] = mask[1, :, :4] = 1 / 5
    got = eq5_loss(grouped, xa, xb, onehot, mask)
    for g, (model, d) in enumerate(zip(models, (6, 4), strict=True)):
        a, b = xa[g, :, :d], xb[g, :, :d]
        latent = ((model.encode(a) - model.encode(b)) ** 2).sum(1)
        recon = ((model(a, ident) - b) ** 2).sum(1)
        torch.testing.assert_close(got[g], (latent + recon).mean())
        only_recon = eq5_loss(grouped, xa, xb, onehot, mask, latent_weight=0.0)[g]
        torch.testing.assert_close(only_recon, recon.mean())
    # The default schedule leaves the latent term out (measured, docs/solve.md).
    assert Schedule().latent_weight == 0.0
    # The same expression on both identities: no latent term, only the reconstruction.
    same = eq5_loss(grouped, xb, xb, onehot, mask)
    torch.testing.assert_close(same, eq5_loss(grouped, xb, xb, onehot, mask, latent_weight=0.0))


def test_eq5_loss_hand_computed_on_a_one_unit_network():
    model = enc.ExpressionEncoder(1, 1)
    grouped = _Grouped([model], 1)
    with torch.no_grad():  # unit 0 of every layer passes x on (ReLU keeps x > 0), rest 0
        for p in grouped.parameters():
            p.zero_()
        for w in list(grouped.enc_w) + list(grouped.dec_w):
            w[0, 0, 0] = 1.0
    xa, xb = torch.tensor([[[2.0]]]), torch.tensor([[[3.0]]])
    onehot = torch.ones(1, 1, 1)
    # E(2) = 2, E(3) = 3, D(2, 1_b) = 2: (2 - 3)^2 + (2 - 3)^2
    loss = eq5_loss(grouped, xa, xb, onehot, torch.ones(1, 1, 1))
    assert loss.item() == pytest.approx(2.0)
    xa = torch.tensor([[[5.0]]])  # (5 - 3)^2 + (5 - 3)^2
    assert eq5_loss(grouped, xa, xb, onehot, torch.ones(1, 1, 1)).item() == pytest.approx(8.0)


def test_jitter_moves_keypoints_and_jacobians_consistently():
    a = np.array([[[0.0, -2.0], [2.0, 0.0]]], np.float32)  # 90 degrees, scale 2
    t = np.array([[0.1, -0.2]], np.float32)
    kp = np.array([[[1.0, 0.0], [0.5, 0.25]]], np.float32)
    jac = np.broadcast_to(np.eye(2, dtype=np.float32), (1, 2, 2, 2)).copy()
    jac[0, 1] = [[1.0, 2.0], [3.0, 4.0]]
    kp2, jac2 = apply_jitter(kp, jac, a, t)
    np.testing.assert_allclose(kp2[0, 0], [0.1, 1.8])  # (0, 2) + t
    np.testing.assert_allclose(kp2[0, 1], [-0.5 + 0.1, 1.0 - 0.2])
    np.testing.assert_allclose(jac2[0, 0], a[0])
    np.testing.assert_allclose(jac2[0, 1], a[0] @ jac[0, 1])
    # torch tensors go through the same code
    kp3, jac3 = apply_jitter(*(torch.from_numpy(v) for v in (kp, jac, a, t)))
    np.testing.assert_allclose(kp3.numpy(), kp2)
    np.testing.assert_allclose(jac3.numpy(), jac2)


def test_jitter_ranges_are_the_papers():
    a, t = jitter_params(np.random.default_rng(0), 4000)
    scale = np.sqrt(np.linalg.det(a))
    angle = np.degrees(np.arctan2(a[:, 1, 0], a[:, 0, 0]))
    assert 0.925 <= scale.min() and scale.max() <= 1.075
    assert np.abs(angle).max() <= 10.0 and np.abs(angle).max() > 9.5
    assert np.abs(t).max() <= 0.05 and np.abs(t).max() > 0.049  # 0.025 of the width 2
    np.testing.assert_allclose(a[:, 0, 0], a[:, 1, 1], atol=1e-6)  # a similarity


def test_grouped_training_network_equals_the_separate_models():
    torch.manual_seed(1)
    models = [enc.ExpressionEncoder(d, 4) for d in (30, 12)]
    grouped = _Grouped(models, 30)
    x = torch.randn(2, 5, 30)
    x[1, :, 12:] = 0
    ident = torch.tensor([0, 3, 1, 2, 2])
    onehot = torch.nn.functional.one_hot(ident, 4).float().expand(2, 5, 4)
    out = grouped(x, onehot)
    torch.testing.assert_close(out[0], models[0](x[0], ident))
    torch.testing.assert_close(out[1, :, :12], models[1](x[1, :, :12], ident))
    with torch.no_grad():
        for p in grouped.parameters():
            p.add_(0.01)
    grouped.export(models)
    out = grouped(x, onehot)
    torch.testing.assert_close(out[0], models[0](x[0], ident))
    torch.testing.assert_close(out[1, :, :12], models[1](x[1, :, :12], ident))


@pytest.fixture(scope="module")
def trained():
    torch.set_num_threads(1)
    poses, lms = toy_rig(identities=8, samples=240)
    feats = [features_from_landmarks(lm, 64) for lm in lms]
    bundle = train_expression_encoders(feats[:6], Schedule().scaled(0.05))
    return poses, lms, feats, bundle


def test_held_out_identities_match_far_below_chance(trained):
    _, lms, feats, bundle = trained
    for name in ("full", "upper", "lower"):
        codes = [bundle.encode(f, name) for f in feats]
        assert codes[0].shape == (240, 32)
        held_out = np.mean([matching_accuracy(codes[q], codes[0]) for q in (6, 7)])
        idx = [i for r in HALF_REGIONS[name] for i in REGION_LANDMARKS[r]]
        raw = [neutral_normalised(lm[:, idx], lm[0, idx]) for lm in lms]
        baseline = np.mean([matching_accuracy(raw[q], raw[0]) for q in (6, 7)])
        print(f"{name}: eq.11 held-out encoder {held_out:.3f}, raw-landmark NN {baseline:.3f}")
        assert held_out < 0.06  # chance is 0.5
    assert set(bundle.extra["final_loss"]) == {"full", "upper", "lower"}


def test_checkpoint_round_trip_and_refusals(trained, tmp_path):
    _, _, feats, bundle = trained
    path = bundle.save(tmp_path / "enc.pt")
    loaded = enc.EncoderBundle.load(path)
    assert loaded.config == bundle.config
    np.testing.assert_allclose(loaded.encode(feats[7], "lower"), bundle.encode(feats[7], "lower"))
    data = torch.load(path, weights_only=True)
    data["version"] = 99
    torch.save(integrity.with_checksum(data), tmp_path / "v99.pt")
    with pytest.raises(
        FormatError, match="v99.pt: fpc-expression-encoder version 99 is not supported"
    ):
        enc.EncoderBundle.load(tmp_path / "v99.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(FormatError, match="other.pt: not an FPC fpc-expression-encoder file"):
        enc.EncoderBundle.load(tmp_path / "other.pt")
    (tmp_path / "text.pt").write_text("hello")
    with pytest.raises(FormatError, match="text.pt: not an FPC fpc-expression-encoder file"):
        enc.EncoderBundle.load(tmp_path / "text.pt")
    data = torch.load(path, weights_only=True)
    del data["config"]
    torch.save(data, tmp_path / "edited.pt")  # its checksum no longer matches
    with pytest.raises(DamagedFileError, match=r"edited.pt: damaged \(its content does not"):
        enc.EncoderBundle.load(tmp_path / "edited.pt")
    torch.save(integrity.with_checksum(data), tmp_path / "noconfig.pt")
    with pytest.raises(FormatError, match="noconfig.pt: expression encoder has no config"):
        enc.EncoderBundle.load(tmp_path / "noconfig.pt")
    data = torch.load(path, weights_only=True)
    data["models"]["lower"]["encoder.0.weight"][0, 0] += 0.5  # one weight of one model
    torch.save(data, tmp_path / "weight.pt")
    with pytest.raises(DamagedFileError, match="weight.pt: damaged.*fpc train-expression"):
        enc.EncoderBundle.load(tmp_path / "weight.pt")
    with pytest.raises(FileNotFoundError, match="train one with `fpc train-expression`"):
        enc.EncoderBundle.load(tmp_path / "missing.pt")


def test_training_cancels_and_resumes_to_the_same_result(tmp_path):
    torch.set_num_threads(1)
    _, lms = toy_rig(identities=3, samples=40, seed=3)
    feats = [features_from_landmarks(lm, 64) for lm in lms]
    schedule = Schedule(stages=((600, 2e-3), (400, 5e-4)))
    names = ("lower",)
    full = train_expression_encoders(feats, schedule, names=names)
    partial = tmp_path / "enc.partial"
    with pytest.raises(Cancelled):
        train_expression_encoders(
            feats, schedule, names=names, partial_path=partial, should_cancel=lambda: True
        )
    assert partial.is_file()
    kept = partial.read_bytes()
    partial.write_bytes(kept[: len(kept) // 2])  # a damaged partial: set aside, started over
    with pytest.warns(integrity.DamagedFileWarning, match=r"enc.partial: damaged"):
        again = train_expression_encoders(feats, schedule, names=names, partial_path=partial)
    assert (tmp_path / "enc.partial.damaged").is_file() and not partial.exists()
    for a, b in zip(
        full.models["lower"].parameters(), again.models["lower"].parameters(), strict=True
    ):
        torch.testing.assert_close(a, b)
    partial.write_bytes(kept)
    seen = []
    resumed = train_expression_encoders(
        feats, schedule, names=names, partial_path=partial, progress=lambda d, t, m: seen.append(d)
    )
    assert seen == [1000]  # only the second chunk ran
    assert not partial.exists()
    for a, b in zip(
        full.models["lower"].parameters(), resumed.models["lower"].parameters(), strict=True
    ):
        torch.testing.assert_close(a, b)


def test_training_needs_two_identities():
    _, lms = toy_rig(identities=1, samples=10)
    with pytest.raises(ValueError, match="at least 2 identities"):
        train_expression_encoders([features_from_landmarks(lms[0], 64)], Schedule().scaled(0.001))


def test_half_regions_of_single_region_models_read_the_face():
    """No Seg / First Order models have one region: every half's encoder reads the face."""
    from fpc.core.common.regions import FACE, half_regions

    assert half_regions(REGION_LANDMARKS) == HALF_REGIONS
    assert half_regions([FACE]) == {half: (FACE,) for half in HALF_REGIONS}


def test_encoders_train_on_single_region_features():
    """An encoder of a single-region model (features with only the face) trains, stores
    the regions it read, and encodes every half from the face's keypoints."""
    _poses, lms = toy_rig(3, 40)
    feats = [{"face": features_from_landmarks(lm, 64)["face"]} for lm in lms]
    bundle = train_expression_encoders(feats, Schedule(stages=((50, 1e-3),)))
    assert bundle.config.regions == {half: ["face"] for half in HALF_REGIONS}
    codes = {half: bundle.encode(feats[0], half) for half in HALF_REGIONS}
    assert all(c.shape == (40, enc.CODE_DIM) for c in codes.values())
    assert not np.allclose(codes["upper"], codes["lower"])  # separate models
