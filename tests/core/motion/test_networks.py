"""Shapes and exact behaviour of the motion model's networks (core.motion)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fpc.core.common import regions as R
from fpc.core.motion.blocks import Hourglass, coordinate_grid, inverse_2x2, keypoint_gaussians
from fpc.core.motion.config import MotionConfig, make_config
from fpc.core.motion.model import (
    MotionNetwork,
    merge_regions,
    relative_keypoints,
    soft_masks,
)
from fpc.core.motion.networks import DenseMotionNetwork, Generator, KeypointDetector

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_coordinate_grid_matches_pixel_centre_convention():
    grid = coordinate_grid(4, 8)
    assert grid.shape == (4, 8, 2)
    px = np.array([[2.5, 1.5]])  # pixel (x=2, y=1) centre
    expected = R.pixels_to_normalised(px, 8)[0]
    assert grid[1, 2, 0].item() == pytest.approx(float(expected[0]))
    assert grid[1, 2, 1].item() == pytest.approx((2 * 1 + 1) / 4 - 1)


def test_inverse_2x2_and_gaussians():
    m = torch.tensor([[[2.0, 1.0], [1.0, 3.0]]])
    np.testing.assert_allclose((inverse_2x2(m) @ m)[0].numpy(), np.eye(2), atol=1e-6)
    g = keypoint_gaussians(torch.tensor([[[0.0, 0.0]]]), 5, 5, 0.01)
    assert g.shape == (1, 1, 5, 5)
    assert g[0, 0, 2, 2].item() == pytest.approx(1.0)


def test_hourglass_shapes_and_bad_size():
    hg = Hourglass(4, 3, 2, 16)
    out = hg(torch.rand(2, 3, 16, 16))
    assert out.shape == (2, hg.out_features, 16, 16) and hg.out_features == 7
    with pytest.raises(ValueError, match="not divisible by 4"):
        hg(torch.rand(1, 3, 10, 10))


def test_keypoint_detector_shapes_and_identity_jacobian():
    det = KeypointDetector(5, 4, 16, 2, 0.1, 0.5)
    out = det(torch.rand(2, 3, 32, 32))
    assert out["value"].shape == (2, 5, 2)
    assert out["jacobian"].shape == (2, 5, 2, 2)
    assert out["heatmap"].shape == (2, 5, 16, 16)
    np.testing.assert_allclose(out["heatmap"].sum(dim=(2, 3)).detach().numpy(), 1.0, atol=1e-5)
    assert out["value"].abs().max() <= 1.0
    # The Jacobian head starts at the identity (zero weights, identity bias).
    np.testing.assert_allclose(
        out["jacobian"].detach().numpy(), np.broadcast_to(np.eye(2), (2, 5, 2, 2)), atol=1e-6
    )


def test_keypoint_is_expected_coordinate_of_heatmap():
    det = KeypointDetector(1, 4, 16, 2, 0.01, 1.0)
    with torch.no_grad():
        det.kp.weight.zero_()
        det.kp.bias.zero_()
    # Uniform logits -> uniform heatmap -> keypoint at the image centre.
    out = det(torch.rand(1, 3, 8, 8))
    np.testing.assert_allclose(out["value"].detach().numpy(), 0.0, atol=1e-6)


def _kp(b, k, value=None):
    value = torch.zeros(b, k, 2) if value is None else value
    return {"value": value, "jacobian": torch.eye(2).expand(b, k, 2, 2).clone()}


def test_dense_motion_identity_when_keypoints_agree():
    dm = DenseMotionNetwork(3, 4, 16, 2, 1.0)
    src = torch.rand(2, 3, 16, 16)
    kp = _kp(2, 3, torch.rand(2, 3, 2) * 2 - 1)
    out = dm(src, kp, kp)
    assert out["deformation"].shape == (2, 16, 16, 2)
    assert out["occlusion"].shape == (2, 1, 16, 16)
    assert out["mask"].shape == (2, 4, 16, 16)
    identity = coordinate_grid(16, 16).expand(2, 16, 16, 2)
    np.testing.assert_allclose(out["deformation"].detach().numpy(), identity.numpy(), atol=1e-5)


def test_sparse_motion_is_first_order_map():
    dm = DenseMotionNetwork(1, 4, 16, 2, 1.0)
    kp_d = {"value": torch.tensor([[[0.2, 0.0]]]), "jacobian": torch.eye(2).view(1, 1, 2, 2)}
    kp_s = {"value": torch.tensor([[[-0.1, 0.3]]]), "jacobian": 2 * torch.eye(2).view(1, 1, 2, 2)}
    motions = dm.sparse_motions(4, 4, kp_d, kp_s)
    grid = coordinate_grid(4, 4)
    # T(z) = kp_s + J_s J_d^-1 (z - kp_d)
    expected = torch.tensor([-0.1, 0.3]) + 2 * (grid - torch.tensor([0.2, 0.0]))
    np.testing.assert_allclose(motions[0, 1].numpy(), expected.numpy(), atol=1e-6)
    np.testing.assert_allclose(motions[0, 0].numpy(), grid.numpy(), atol=1e-6)


def test_generator_shapes_and_deformed_source_is_source_for_identity_motion():
    dm = DenseMotionNetwork(3, 4, 16, 2, 0.5)
    gen = Generator(3, 4, 16, 2, 1, dm)
    src = torch.rand(2, 3, 32, 32)
    kp = _kp(2, 3, torch.rand(2, 3, 2) - 0.5)
    out = gen(src, kp, kp)
    assert out["prediction"].shape == (2, 3, 32, 32)
    assert 0 <= out["prediction"].min() and out["prediction"].max() <= 1
    np.testing.assert_allclose(out["deformed"].detach().numpy(), src.numpy(), atol=1e-4)


def test_one_source_for_a_batch_is_encoded_once_with_the_same_output():
    """The shifted detector's single reference frame: one source for all driving keypoints
    gives what the source repeated per frame gives."""
    torch.manual_seed(0)
    gen = Generator(3, 4, 16, 2, 1, DenseMotionNetwork(3, 4, 16, 2, 0.5)).eval()
    src = torch.rand(1, 3, 32, 32)
    kp_s = _kp(3, 3, (torch.rand(1, 3, 2) - 0.5).expand(3, -1, -1))
    kp_d = _kp(3, 3, torch.rand(3, 3, 2) - 0.5)
    with torch.no_grad():
        once = gen(src, kp_d, kp_s)["prediction"]
        repeated = gen(src.expand(3, -1, -1, -1).contiguous(), kp_d, kp_s)["prediction"]
    assert once.shape == (3, 3, 32, 32)
    np.testing.assert_allclose(once.numpy(), repeated.numpy(), atol=1e-5)


def test_motion_network_has_four_region_models_with_paper_keypoints():
    cfg = make_config(
        "cpu", image_size=32, kp_block_expansion=4, dm_block_expansion=4, gen_block_expansion=4
    )
    net = MotionNetwork(cfg)
    assert tuple(net.models) == R.REGIONS
    x = torch.rand(1, 3, 32, 32)
    for region, model in net.models.items():
        assert model.detector(x)["value"].shape == (1, R.KEYPOINTS_PER_REGION[region], 2)


def test_merge_regions_blends_region_outputs_by_the_masks_weights():
    preds = {r: torch.full((1, 3, 2, 2), float(i)) for i, r in enumerate(R.REGIONS)}
    masks = {
        R.MOUTH: torch.tensor([[[1.0, 0.0], [0.0, 0.0]]]),
        R.LEFT_EYE: torch.tensor([[[0.0, 1.0], [0.0, 0.0]]]),
    }
    out = merge_regions(preds, masks)  # hard masks: each region inside its mask
    np.testing.assert_array_equal(out[0, 0].numpy(), [[1.0, 2.0], [0.0, 0.0]])
    assert merge_regions(preds, None) is preds[R.FACE]
    masks[R.FACE] = torch.tensor([[[1.0, 1.0], [1.0, 0.0]]])
    preds[R.FACE] = torch.full((1, 3, 2, 2), 7.0)
    np.testing.assert_array_equal(
        merge_regions(preds, masks)[0, 0].numpy(), [[1.0, 2.0], [7.0, 0.0]]
    )
    # Weights blend: out = face (1 - w) + region w.
    soft = {R.FACE: torch.ones(1, 2, 2), R.MOUTH: torch.tensor([[[0.25, 0.0], [0.0, 0.0]]])}
    got = merge_regions({R.FACE: preds[R.FACE], R.MOUTH: preds[R.MOUTH]}, soft)
    np.testing.assert_allclose(got[0, 0].numpy(), [[7 * 0.75 + 1 * 0.25, 7], [7, 7]])


def test_soft_masks_are_the_gaussian_blurred_masks():
    mask = torch.zeros(1, 1, 9)
    mask[0, 0, 4:] = 1.0  # a step along x, 9 px wide
    soft = soft_masks({R.MOUTH: mask.expand(1, 9, 9)}, feather=1 / 9)[R.MOUTH]  # sigma 1 px
    x = np.arange(-3, 4)
    kernel = np.exp(-(x**2) / 2.0)
    kernel /= kernel.sum()
    padded = np.concatenate([[0.0] * 3, np.r_[np.zeros(4), np.ones(5)], [1.0] * 3])
    expected = np.convolve(padded, kernel[::-1], mode="valid")
    np.testing.assert_allclose(soft[0, 4].numpy(), expected, atol=1e-6)
    torch.testing.assert_close(soft_masks({R.MOUTH: mask}, 0.0)[R.MOUTH], mask)


def test_relative_keypoints_moves_source_by_driving_change():
    src = {"value": torch.tensor([[[0.1, 0.1]]]), "jacobian": torch.eye(2).view(1, 1, 2, 2)}
    ref = {"value": torch.tensor([[[0.0, 0.0]]]), "jacobian": torch.eye(2).view(1, 1, 2, 2)}
    drv = {"value": torch.tensor([[[0.0, 0.2]]]), "jacobian": 1.5 * torch.eye(2).view(1, 1, 2, 2)}
    out = relative_keypoints(src, drv, ref)
    np.testing.assert_allclose(out["value"].numpy(), [[[0.1, 0.3]]], atol=1e-6)
    np.testing.assert_allclose(out["jacobian"].numpy(), 1.5 * np.eye(2)[None, None], atol=1e-6)


def test_presets_and_ablations():
    cpu, paper = make_config("cpu"), make_config("paper")
    assert cpu.image_size <= 128 and paper.image_size == 256
    assert (
        paper.kp_scale_factor == 0.25
        and paper.temperature == 0.1
        and paper.gen_bottleneck_blocks == 6
    )
    # Sec. 4.3: lambda_bg = lambda_dist = lambda_reg = 5, T = 300, no warm-up, eq. 3's form.
    assert cpu.lambda_bg == cpu.lambda_dist == cpu.lambda_reg == 5.0 and cpu.warmup == 0
    assert cpu.dist_temperature == 300.0 and cpu.dist_form == "exp"
    assert cpu.bg_form == "mass"  # the one measured addition: eq. 2 without 1/(h w)
    with pytest.raises(ValueError, match="unknown bg_form 'x'"):
        make_config(bg_form="x")
    # FOMM vox-256's training: Adam 2e-4 (0.5, 0.999), batch 40, 100 epochs of 75 repeats,
    # x0.1 at epochs 60 and 90; the cpu preset keeps a constant rate.
    assert paper.batch_size == 40 and paper.lr == 2e-4 and paper.adam_betas == (0.5, 0.999)
    assert paper.epochs == 100 and paper.num_repeats == 75 and paper.epoch_milestones == (60, 90)
    assert paper.steps_per_epoch(groups=16) == 30  # ceil(16 * 75 / 40)
    assert paper.learning_rate(30 * 59 + 29, 30) == pytest.approx(2e-4)
    assert paper.learning_rate(30 * 60, 30) == pytest.approx(2e-5)
    assert paper.learning_rate(30 * 90, 30) == pytest.approx(2e-6)
    assert cpu.learning_rate(10**6, 1) == cpu.lr
    assert cpu.num_keypoints == {"face": 24, "mouth": 24, "left_eye": 12, "right_eye": 12}
    assert make_config(regions="full").regions == (R.FACE,)
    noseg = make_config(ablation="no-seg")
    assert (
        noseg.regions == (R.FACE,) and noseg.num_keypoints == {R.FACE: 72} and noseg.lambda_bg == 5
    )
    noextra = make_config(ablation="no-extra")
    assert (
        noextra.regions == R.REGIONS
        and noextra.lambda_bg == noextra.lambda_dist == noextra.lambda_reg == 0
    )
    fomm = make_config(ablation="fomm")
    assert fomm.num_keypoints == {R.FACE: 10} and not fomm.masked_loss and fomm.lambda_reg == 0
    with pytest.raises(ValueError, match="unknown ablation 'x'"):
        make_config(ablation="x")
    with pytest.raises(ValueError, match="unknown motion-model setting 'bogus'"):
        make_config(bogus=1)
    assert MotionConfig.from_dict(paper.to_dict()) == paper
    assert paper.differences(cpu)[:2] == ["preset", "image_size"]
    assert cpu.extra_weight(0) == 1
    ramp = make_config(warmup=300)
    assert (
        ramp.extra_weight(0) == 0 and ramp.extra_weight(150) == 0.5 and ramp.extra_weight(900) == 1
    )
    with pytest.raises(ValueError, match="unknown dist_form 'x'"):
        make_config(dist_form="x")
