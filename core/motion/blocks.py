"""Building blocks shared by the keypoint detector, dense motion network and generator.

Coordinates follow FPC's convention (``core.regions``): ``[-1, 1]``, x right, y down,
pixel centres at ``(2 i + 1) / n - 1`` — the ``align_corners=False`` convention of
``torch.nn.functional.grid_sample``, so keypoints, heatmaps and warps all line up.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def coordinate_grid(height: int, width: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """Pixel-centre coordinates, shape ``(height, width, 2)`` with ``[..., 0] = x``."""
    xs = (2.0 * torch.arange(width, device=device, dtype=dtype) + 1.0) / width - 1.0
    ys = (2.0 * torch.arange(height, device=device, dtype=dtype) + 1.0) / height - 1.0
    yy, xx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([xx, yy], dim=-1)


def keypoint_gaussians(kp: torch.Tensor, height: int, width: int, variance: float) -> torch.Tensor:
    """Isotropic Gaussians around keypoints ``(B, K, 2)`` -> ``(B, K, height, width)``."""
    grid = coordinate_grid(height, width, kp.device, kp.dtype).view(1, 1, height, width, 2)
    diff = grid - kp.view(*kp.shape[:2], 1, 1, 2)
    return torch.exp(-0.5 * (diff**2).sum(-1) / variance)


def inverse_2x2(m: torch.Tensor) -> torch.Tensor:
    """Closed-form inverse of ``(..., 2, 2)`` matrices (cheaper than linalg on tiny blocks)."""
    a, b, c, d = m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1]
    det = a * d - b * c
    # Keep the sign, bound |det| away from 0 so a collapsed Jacobian cannot produce inf.
    sign = torch.where(det >= 0, torch.ones_like(det), -torch.ones_like(det))
    det = torch.where(det.abs() < 1e-6, 1e-6 * sign, det)
    row0 = torch.stack([d, -b], dim=-1)
    row1 = torch.stack([-c, a], dim=-1)
    return torch.stack([row0, row1], dim=-2) / det[..., None, None]


def resize(images: torch.Tensor, size: int | tuple[int, int]) -> torch.Tensor:
    """Anti-aliased bilinear resize of ``(B, C, H, W)``; a no-op at the same size."""
    if isinstance(size, int):
        size = (size, size)
    if tuple(images.shape[-2:]) == tuple(size):
        return images
    shrink = size[0] < images.shape[-2]
    if shrink and images.dtype == torch.bfloat16:
        images = images.float()  # the anti-aliased kernel has no bf16 (CPU autocast)
    return F.interpolate(images, size=size, mode="bilinear", align_corners=False, antialias=shrink)


class Downscale(nn.Module):
    """Anti-aliased downscale by ``scale`` (FOMM's AntiAliasInterpolation2d)."""

    def __init__(self, scale: float):
        super().__init__()
        self.scale = float(scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.scale == 1.0:
            return x
        h, w = x.shape[-2:]
        return resize(x, (max(1, round(h * self.scale)), max(1, round(w * self.scale))))


class ResBlock(nn.Module):
    """Pre-activation residual block (BN, ReLU, conv) x 2."""

    def __init__(self, features: int):
        super().__init__()
        self.norm1 = nn.BatchNorm2d(features)
        self.conv1 = nn.Conv2d(features, features, 3, padding=1)
        self.norm2 = nn.BatchNorm2d(features)
        self.conv2 = nn.Conv2d(features, features, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.conv1(F.relu(self.norm1(x)))
        out = self.conv2(F.relu(self.norm2(out)))
        return x + out


class DownBlock(nn.Module):
    """Conv, BN, ReLU, 2x average pool."""

    def __init__(self, in_features: int, out_features: int):
        super().__init__()
        self.conv = nn.Conv2d(in_features, out_features, 3, padding=1)
        self.norm = nn.BatchNorm2d(out_features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.avg_pool2d(F.relu(self.norm(self.conv(x))), 2)


class UpBlock(nn.Module):
    """2x nearest upsample, conv, BN, ReLU."""

    def __init__(self, in_features: int, out_features: int):
        super().__init__()
        self.conv = nn.Conv2d(in_features, out_features, 3, padding=1)
        self.norm = nn.BatchNorm2d(out_features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, scale_factor=2, mode="nearest")
        return F.relu(self.norm(self.conv(x)))


class SameBlock(nn.Module):
    """Conv, BN, ReLU at the same resolution."""

    def __init__(self, in_features: int, out_features: int, kernel_size: int = 3):
        super().__init__()
        self.conv = nn.Conv2d(in_features, out_features, kernel_size, padding=kernel_size // 2)
        self.norm = nn.BatchNorm2d(out_features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.norm(self.conv(x)))


class Hourglass(nn.Module):
    """U-Net encoder/decoder with skip connections; output has ``out_features`` channels.

    The input side must be divisible by ``2 ** num_blocks``.
    """

    def __init__(self, block_expansion: int, in_features: int, num_blocks: int, max_features: int):
        super().__init__()

        def width(i: int) -> int:
            return min(max_features, block_expansion * 2**i)

        self.down = nn.ModuleList(
            DownBlock(in_features if i == 0 else width(i), width(i + 1)) for i in range(num_blocks)
        )
        up = []
        for i in reversed(range(num_blocks)):
            factor = 1 if i == num_blocks - 1 else 2
            up.append(UpBlock(factor * width(i + 1), width(i)))
        self.up = nn.ModuleList(up)
        self.num_blocks = num_blocks
        self.out_features = block_expansion + in_features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        side = 2**self.num_blocks
        if x.shape[-1] % side or x.shape[-2] % side:
            raise ValueError(
                f"hourglass input {tuple(x.shape[-2:])} is not divisible by {side}; "
                "choose an image size / scale factor that is"
            )
        skips = [x]
        for block in self.down:
            skips.append(block(skips[-1]))
        out = skips.pop()
        for block in self.up:
            out = block(out)
            out = torch.cat([out, skips.pop()], dim=1)
        return out
