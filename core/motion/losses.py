"""Losses of eq. 1: reconstruction, equivariance, L_bg (eq. 2), L_dist (eq. 3), L_reg (eq. 4).

The extra terms are the paper's equations; ``docs/motion_model.md`` lists them and the
additions (each off by default or measured).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from ..common.fileio import FormatError
from .blocks import coordinate_grid, inverse_2x2, resize

# ---------------------------------------------------------------- reconstruction losses

_VGG19_LAYOUT = (64, 64, "M", 128, 128, "M", 256, 256, 256, 256, "M", 512, 512, 512, 512, "M")
# Slice ends (exclusive indices into ``features``) after relu1_1, relu2_1, relu3_1, relu4_1, relu5_1.
_VGG19_SLICES = (2, 7, 12, 21, 30)
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


class VGG19Features(nn.Module):
    """VGG19 ``features`` (torchvision layer layout) returning relu1_1 ... relu5_1.

    Loads a local torchvision-style state dict (``features.N.weight`` keys, with or without
    the classifier); without a file the weights stay random (``random-vgg`` loss).
    """

    def __init__(self, weights: str | Path | None = None, seed: int = 0):
        super().__init__()
        layers: list[nn.Module] = []
        channels = 3
        for item in _VGG19_LAYOUT:
            if item == "M":
                layers.append(nn.MaxPool2d(2, 2))
            else:
                layers += [nn.Conv2d(channels, item, 3, padding=1), nn.ReLU(inplace=False)]
                channels = item
        self.features = nn.Sequential(*layers[: _VGG19_SLICES[-1]])
        self.register_buffer("mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1))
        if weights:
            self.load_weights(weights)
        else:
            gen = torch.Generator().manual_seed(seed)
            with torch.no_grad():
                for layer in self.features:
                    if isinstance(layer, nn.Conv2d):
                        fan_in = layer.in_channels * 9
                        layer.weight.copy_(
                            torch.randn(layer.weight.shape, generator=gen) * (2.0 / fan_in) ** 0.5
                        )
                        layer.bias.zero_()
        for p in self.parameters():
            p.requires_grad_(False)
        self.eval()

    def load_weights(self, path: str | Path) -> None:
        """Load ``features.*`` tensors from a torch state-dict file (``weights_only``)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(
                f"{path}: VGG19 weights file not found; give a torchvision vgg19 state dict"
            )
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises many kinds for damaged or foreign bytes
            raise FormatError(
                f"{path}: not a readable torch state dict ({type(exc).__name__}); save "
                "torchvision's vgg19().state_dict() again"
            ) from exc
        if not isinstance(state, dict):
            raise FormatError(f"{path}: not a VGG19 state dict; save vgg19().state_dict()")
        if "state_dict" in state:
            state = state["state_dict"]
        feats = {k[len("features.") :]: v for k, v in state.items() if k.startswith("features.")}
        wanted = self.features.state_dict()
        missing = [k for k in wanted if k not in feats]
        if missing:
            raise ValueError(
                f"{path}: not a VGG19 state dict (missing features.{missing[0]}); "
                "save torchvision's vgg19().state_dict()"
            )
        bad = [k for k in wanted if feats[k].shape != wanted[k].shape]
        if bad:
            raise ValueError(
                f"{path}: features.{bad[0]} has shape {tuple(feats[bad[0]].shape)}; not VGG19"
            )
        self.features.load_state_dict({k: feats[k] for k in wanted})

    def train(self, mode: bool = True):  # noqa: D401 - frozen network, always eval
        return super().train(False)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = (x - self.mean) / self.std
        outputs = []
        start = 0
        for end in _VGG19_SLICES:
            for layer in self.features[start:end]:
                x = layer(x)
            outputs.append(x)
            start = end
        return outputs


def _image_gradients(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return x[..., :, 1:] - x[..., :, :-1], x[..., 1:, :] - x[..., :-1, :]


class ReconstructionLoss(nn.Module):
    """Multi-scale reconstruction loss over an image pyramid (FOMM's perceptual loss).

    ``kind``: ``"vgg19"`` (VGG19 features, weights from a local file), ``"random-vgg"``
    (the same net, fixed random weights) or ``"pyramid"`` (L1 on pixels and on image
    gradients at every scale; the default, needs no weights and is cheapest).
    """

    def __init__(
        self,
        kind: str,
        scales: tuple[float, ...],
        weights: tuple[float, ...],
        vgg_weights: str = "",
    ):
        super().__init__()
        if kind == "vgg19" and not vgg_weights:
            raise ValueError("the vgg19 perceptual loss needs a weights file (--vgg-weights)")
        self.kind = kind
        self.scales = tuple(scales)
        self.weights = tuple(weights)
        self.vgg = (
            VGG19Features(vgg_weights if kind == "vgg19" else None) if kind != "pyramid" else None
        )

    def forward(self, prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Images ``(B, 3, H, W)`` in [0, 1] -> scalar loss."""
        total = prediction.new_zeros(())
        h = prediction.shape[-1]
        target = target.detach()
        for scale in self.scales:
            size = max(1, round(h * scale))
            if self.vgg is not None and size < 16:
                continue  # relu5_1 sits behind four 2x poolings
            p, t = resize(prediction, size), resize(target, size)
            if self.vgg is None:
                gp, gt = _image_gradients(p), _image_gradients(t)
                terms = [
                    (p - t).abs().mean(),
                    (gp[0] - gt[0]).abs().mean() + (gp[1] - gt[1]).abs().mean(),
                ]
                total = total + self.weights[0] * terms[0] + self.weights[1] * terms[1]
            else:
                for w, fp, ft in zip(self.weights, self.vgg(p), self.vgg(t), strict=False):
                    total = total + w * (fp - ft).abs().mean()
        return total


# ---------------------------------------------------------------- equivariance


class RandomWarp:
    """Random affine + thin-plate-spline warp (FOMM's equivariance transform).

    ``warp_coordinates`` maps points of the *warped* frame to the original frame, so a
    warped image is ``original(warp_coordinates(x))``.
    """

    def __init__(
        self,
        batch: int,
        sigma_affine: float,
        sigma_tps: float,
        points_tps: int,
        device=None,
        generator: torch.Generator | None = None,
        noise: tuple[torch.Tensor, torch.Tensor] | None = None,
    ):
        """``noise``: standard-normal draws ``(B, 2, 3)`` and ``(B, 1, points_tps**2)``
        given by the caller (one per training pair, so a pair's warp does not depend on
        how a batch is split over processes); without it they come from ``generator``."""

        def normal(*shape):
            return torch.randn(*shape, generator=generator).to(device)

        self.use_tps = sigma_tps > 0 and points_tps > 0
        if noise is None:
            theta_noise = normal(batch, 2, 3)
            tps_noise = normal(batch, 1, points_tps**2) if self.use_tps else None
        else:
            theta_noise = noise[0].to(device)
            tps_noise = noise[1].to(device)
        self.theta = theta_noise * sigma_affine + torch.eye(2, 3, device=device)
        if self.use_tps:
            self.control_points = coordinate_grid(points_tps, points_tps, device).view(1, -1, 2)
            self.control_params = tps_noise * sigma_tps
        self.batch = batch

    def warp_coordinates(self, points: torch.Tensor) -> torch.Tensor:
        """``(B, N, 2)`` points of the warped frame -> where they come from in the original."""
        theta = self.theta.to(points.dtype).unsqueeze(1)
        out = (theta[..., :2] @ points.unsqueeze(-1)).squeeze(-1) + theta[..., 2]
        if self.use_tps:
            dist = (
                (points.unsqueeze(2) - self.control_points.unsqueeze(1).to(points.dtype))
                .abs()
                .sum(-1)
            )
            radial = dist**2 * torch.log(dist + 1e-6)
            out = out + (radial * self.control_params.to(points.dtype)).sum(-1, keepdim=True)
        return out

    def warp_image(self, image: torch.Tensor) -> torch.Tensor:
        """``(B, C, H, W)`` -> the image seen through the warp (reflection padding)."""
        b, _, h, w = image.shape
        grid = coordinate_grid(h, w, image.device, image.dtype).view(1, -1, 2).expand(b, -1, -1)
        grid = self.warp_coordinates(grid).view(b, h, w, 2)
        return F.grid_sample(image, grid, padding_mode="reflection", align_corners=False)

    def jacobian(self, points: torch.Tensor) -> torch.Tensor:
        """``d warp / d x`` at ``points (B, N, 2)`` -> ``(B, N, 2, 2)`` (differentiable)."""
        if not points.requires_grad:
            points = points.detach().requires_grad_(True)
        warped = self.warp_coordinates(points)
        gx = torch.autograd.grad(warped[..., 0].sum(), points, create_graph=True)[0]
        gy = torch.autograd.grad(warped[..., 1].sum(), points, create_graph=True)[0]
        return torch.stack([gx, gy], dim=-2)


def equivariance_losses(
    kp: dict[str, torch.Tensor], kp_warped: dict[str, torch.Tensor], warp: RandomWarp
) -> tuple[torch.Tensor, torch.Tensor]:
    """FOMM's keypoint and Jacobian equivariance: ``mean |kp - W(kp_w)|`` and
    ``mean |I - J^-1 (dW(kp_w) J_w)|`` where ``kp_w`` is detected on the warped image."""
    value = (kp["value"] - warp.warp_coordinates(kp_warped["value"])).abs().mean()
    jac_w = warp.jacobian(kp_warped["value"]) @ kp_warped["jacobian"]
    product = inverse_2x2(kp["jacobian"]) @ jac_w
    eye = torch.eye(2, device=product.device, dtype=product.dtype)
    jacobian = (eye - product).abs().mean()
    return value, jacobian


# ---------------------------------------------------------------- the paper's extra losses


def background_loss(
    heatmap: torch.Tensor, background: torch.Tensor, per_pixel: bool = True
) -> torch.Tensor:
    """L_bg (eq. 2) without its weight: ``1/(k h w) sum_i sum_{x,y} C_i[x, y] M[x, y]``,
    averaged over the batch; ``per_pixel=False`` leaves out the ``1/(h w)`` (the heatmap
    mass on the background, FPC's ``bg_form="mass"``).

    ``heatmap (B, K, h, w)`` the confidence maps C (softmax over the pixels, each map sums
    to 1); ``background (B, H, W)`` the mask M in {0, 1} (1 = background of the
    black-masked driving image), area-resampled to ``(h, w)``.
    """
    bg = background.to(heatmap.dtype).unsqueeze(1)
    if bg.shape[-2:] != heatmap.shape[-2:]:
        bg = F.interpolate(bg, size=heatmap.shape[-2:], mode="area")
    mass = (heatmap * bg).sum(dim=(2, 3)).mean()
    return mass / (heatmap.shape[-1] * heatmap.shape[-2]) if per_pixel else mass


def distance_loss(kp: torch.Tensor, temperature: float) -> torch.Tensor:
    """L_dist (eq. 3) without its weight: the mean over keypoint pairs ``i < j`` (and the
    batch) of ``exp(-d_ij T)``, ``d_ij = ||kp_i - kp_j||^2`` the squared distance in the
    keypoints' [-1, 1] units; ``kp (B, K, 2)``, ``temperature`` T."""
    k = kp.shape[1]
    if k < 2:
        return kp.new_zeros(())
    i, j = torch.triu_indices(k, k, offset=1, device=kp.device)
    squared = ((kp[:, i] - kp[:, j]) ** 2).sum(-1)
    return torch.exp(-squared * temperature).mean()


def distance_hinge(kp: torch.Tensor, threshold: float) -> torch.Tensor:
    """FPC's earlier L_dist (an addition, off by default, ``dist_form="hinge"``): the mean
    over pairs of ``max(0, threshold - |kp_i - kp_j|)``, threshold in [-1, 1] units."""
    k = kp.shape[1]
    if k < 2:
        return kp.new_zeros(())
    i, j = torch.triu_indices(k, k, offset=1, device=kp.device)
    dist = torch.sqrt(((kp[:, i] - kp[:, j]) ** 2).sum(-1) + 1e-12)
    return F.relu(threshold - dist).mean()


def jacobian_regulariser(jacobian: torch.Tensor) -> torch.Tensor:
    """L_reg (eq. 4): mean over batch and keypoints of ``||J - I||_F^2``; ``(B, K, 2, 2)``."""
    eye = torch.eye(2, device=jacobian.device, dtype=jacobian.dtype)
    return ((jacobian - eye) ** 2).sum(dim=(-2, -1)).mean()
