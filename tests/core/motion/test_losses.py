"""The motion model's losses against hand-computed values (eq. 2, 3, 4) and equivariance."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fpc.core.motion.losses import (
    RandomWarp,
    ReconstructionLoss,
    VGG19Features,
    background_loss,
    distance_hinge,
    distance_loss,
    equivariance_losses,
    jacobian_regulariser,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_background_loss_is_eq2_mean_over_keypoints_and_pixels():
    heat = torch.tensor(
        [[[[0.5, 0.5], [0.0, 0.0]], [[0.25, 0.25], [0.25, 0.25]]]]
    )  # (1, 2, 2, 2): k = 2, h = w = 2, each map sums to 1
    background = torch.tensor([[[0.0, 1.0], [1.0, 1.0]]])
    # eq. 2 without lambda: sum_i sum_xy C_i M / (k h w) = (0.5 + 0.75) / (2 * 2 * 2)
    assert background_loss(heat, background).item() == pytest.approx(1.25 / 8)
    # A 4x4 mask is area-averaged onto the 2x2 heatmap grid.
    big = torch.zeros(1, 4, 4)
    big[0, :2, 2:] = 1.0  # the top-right heatmap cell is fully background
    assert background_loss(heat, big).item() == pytest.approx((0.5 + 0.25) / 8)
    # Batch: the mean of the samples' eq. 2.
    flipped = torch.tensor([[[1.0, 0.0], [0.0, 0.0]]])  # keypoint 0: 0.5, keypoint 1: 0.25
    both = background_loss(heat.repeat(2, 1, 1, 1), torch.cat([background, flipped]))
    assert both.item() == pytest.approx((1.25 / 8 + 0.75 / 8) / 2)
    # The "mass" addition leaves out 1/(h w): the mean over keypoints of the mass on M.
    assert background_loss(heat, background, per_pixel=False).item() == pytest.approx(1.25 / 2)


def test_distance_loss_is_eq3_mean_of_exp_minus_squared_distance_times_t():
    kp = torch.tensor([[[0.0, 0.0], [0.1, 0.0], [0.0, 0.2]]])
    # d_01 = 0.01, d_02 = 0.04, d_12 = 0.05; T = 300: mean of exp(-3), exp(-12), exp(-15)
    expected = (np.exp(-3.0) + np.exp(-12.0) + np.exp(-15.0)) / 3
    assert distance_loss(kp, 300.0).item() == pytest.approx(expected, rel=1e-5)
    assert distance_loss(kp, 0.0).item() == pytest.approx(1.0)  # T = 0: every pair counts 1
    assert distance_loss(kp[:, :1], 300.0).item() == 0.0
    # Its gradient pushes the close pair apart.
    kp = kp.clone().requires_grad_(True)
    distance_loss(kp, 300.0).backward()
    assert kp.grad[0, 0, 0] > 0 and kp.grad[0, 1, 0] < 0


def test_distance_hinge_addition_on_close_pairs():
    kp = torch.tensor([[[0.0, 0.0], [0.05, 0.0], [1.0, 1.0]]])
    # only pair (0, 1) is closer than 0.1: hinge 0.05, averaged over 3 pairs
    assert distance_hinge(kp, 0.1).item() == pytest.approx(0.05 / 3, abs=1e-6)
    assert distance_hinge(kp, 0.01).item() == 0.0


def test_jacobian_regulariser_is_squared_distance_to_identity():
    jac = torch.stack([torch.tensor([[1.5, 0.0], [0.0, 1.0]]), torch.eye(2)]).unsqueeze(0)
    assert jacobian_regulariser(jac).item() == pytest.approx(0.125)


def _warp(batch=2, seed=0):
    return RandomWarp(batch, 0.1, 0.02, 5, generator=torch.Generator().manual_seed(seed))


def test_equivariance_loss_is_zero_for_an_exactly_equivariant_detector():
    warp = _warp()
    # An exactly equivariant detector: in the warped frame it finds x and local frame A,
    # in the original frame the same features sit at W(x) with frame dW(x) A.
    x = (torch.rand(2, 6, 2) * 1.6 - 0.8).requires_grad_(True)
    a = torch.eye(2) + 0.2 * torch.randn(2, 6, 2, 2)
    kp_warped = {"value": x, "jacobian": a}
    kp = {"value": warp.warp_coordinates(x).detach(), "jacobian": (warp.jacobian(x) @ a).detach()}
    value, jac = equivariance_losses(kp, kp_warped, warp)
    assert value.item() == pytest.approx(0.0, abs=1e-6)
    assert jac.item() == pytest.approx(0.0, abs=1e-5)
    # A detector that ignores the warp is penalised.
    value, jac = equivariance_losses({"value": x.detach(), "jacobian": a}, kp_warped, warp)
    assert value.item() > 1e-3 and jac.item() > 1e-3


def test_random_warp_from_given_noise_equals_the_generator_draw():
    gen = RandomWarp(3, 0.05, 0.005, 5, generator=torch.Generator().manual_seed(4))
    g = torch.Generator().manual_seed(4)
    noise = (torch.randn(3, 2, 3, generator=g), torch.randn(3, 1, 25, generator=g))
    given = RandomWarp(3, 0.05, 0.005, 5, noise=noise)
    pts = torch.rand(3, 7, 2) * 2 - 1
    torch.testing.assert_close(given.warp_coordinates(pts), gen.warp_coordinates(pts))
    # One pair's warp does not depend on the rest of the batch.
    alone = RandomWarp(1, 0.05, 0.005, 5, noise=(noise[0][1:2], noise[1][1:2]))
    torch.testing.assert_close(alone.warp_coordinates(pts[1:2]), gen.warp_coordinates(pts)[1:2])


def test_random_warp_identity_and_jacobian():
    ident = RandomWarp(1, 0.0, 0.0, 5)
    img = torch.rand(1, 3, 8, 8)
    np.testing.assert_allclose(ident.warp_image(img).numpy(), img.numpy(), atol=1e-5)
    warp = RandomWarp(1, 0.1, 0.0, 0, generator=torch.Generator().manual_seed(3))
    pts = torch.rand(1, 4, 2)
    # An affine warp's Jacobian is its linear part everywhere.
    np.testing.assert_allclose(
        warp.jacobian(pts).detach().numpy()[0],
        warp.theta[0, :, :2].expand(4, 2, 2).numpy(),
        atol=1e-6,
    )


def test_reconstruction_losses_zero_on_equal_images_and_positive_otherwise():
    a, b = torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 32)
    for kind in ("pyramid", "random-vgg"):
        loss = ReconstructionLoss(kind, (1.0, 0.5), (1.0,) * 5)
        assert loss(a, a).item() == pytest.approx(0.0, abs=1e-7)
        assert loss(a, b).item() > 0
    pyr = ReconstructionLoss("pyramid", (1.0,), (1.0, 0.0))
    assert pyr(torch.zeros(1, 3, 4, 4), torch.full((1, 3, 4, 4), 0.5)).item() == pytest.approx(0.5)
    with pytest.raises(ValueError, match="needs a weights file"):
        ReconstructionLoss("vgg19", (1.0,), (1.0,))


def test_vgg19_loads_a_local_torchvision_state_dict(tmp_path):
    ref = VGG19Features(seed=7)
    state = {f"features.{k}": v for k, v in ref.features.state_dict().items()}
    state["classifier.0.weight"] = torch.zeros(2, 2)  # a full vgg19 file also has these
    path = tmp_path / "vgg19.pth"
    torch.save(state, path)
    loaded = VGG19Features(path)
    x = torch.rand(1, 3, 32, 32)
    for fa, fb in zip(ref(x), loaded(x), strict=True):
        torch.testing.assert_close(fa, fb)
    assert [f.shape[1] for f in loaded(x)] == [64, 128, 256, 512, 512]
    bad = tmp_path / "bad.pth"
    torch.save({"features.0.weight": torch.zeros(1)}, bad)
    with pytest.raises(ValueError, match="bad.pth: not a VGG19 state dict"):
        VGG19Features(bad)
    with pytest.raises(FileNotFoundError, match="missing.pth: VGG19 weights file not found"):
        VGG19Features(tmp_path / "missing.pth")
