"""The three FOMM networks: keypoint detector, dense motion network, generator (Sec. 4.1).

Shapes: images ``(B, 3, H, W)`` float in [0, 1]; keypoints ``(B, K, 2)`` in [-1, 1];
Jacobians ``(B, K, 2, 2)``; heatmaps ``(B, K, h, w)`` summing to 1 per keypoint.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .blocks import (
    DownBlock,
    Downscale,
    Hourglass,
    ResBlock,
    SameBlock,
    UpBlock,
    coordinate_grid,
    inverse_2x2,
    keypoint_gaussians,
)


class KeypointDetector(nn.Module):
    """Hourglass on a downscaled image -> one heatmap per keypoint (softmax with
    temperature), keypoint = expected coordinate; a second head gives a 2x2 Jacobian
    per keypoint, initialised to identity."""

    def __init__(
        self,
        num_kp: int,
        block_expansion: int,
        max_features: int,
        num_blocks: int,
        temperature: float,
        scale_factor: float,
        num_channels: int = 3,
    ):
        super().__init__()
        self.down = Downscale(scale_factor)
        self.predictor = Hourglass(block_expansion, num_channels, num_blocks, max_features)
        # padding 3 (FOMM uses 0) keeps the heatmap grid aligned with the image grid, which
        # L_bg relies on to compare heatmaps with the background mask.
        self.kp = nn.Conv2d(self.predictor.out_features, num_kp, 7, padding=3)
        self.jacobian = nn.Conv2d(self.predictor.out_features, 4 * num_kp, 7, padding=3)
        with torch.no_grad():
            self.jacobian.weight.zero_()
            self.jacobian.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 1.0]).repeat(num_kp))
        self.num_kp = num_kp
        self.temperature = float(temperature)

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        """``image (B, 3, H, W)`` -> ``{"value": (B,K,2), "jacobian": (B,K,2,2), "heatmap": (B,K,h,w)}``."""
        features = self.predictor(self.down(image))
        logits = self.kp(features).float()  # keypoints in float32 under autocast too
        b, k, h, w = logits.shape
        heatmap = F.softmax(logits.view(b, k, -1) / self.temperature, dim=2).view(b, k, h, w)
        grid = coordinate_grid(h, w, image.device, heatmap.dtype)
        value = (heatmap.unsqueeze(-1) * grid).sum(dim=(2, 3))
        jac_map = self.jacobian(features).float().view(b, k, 4, h, w)
        jacobian = (heatmap.unsqueeze(2) * jac_map).sum(dim=(3, 4)).view(b, k, 2, 2)
        return {"value": value, "jacobian": jacobian, "heatmap": heatmap}


class DenseMotionNetwork(nn.Module):
    """Sparse first-order motions from keypoints + Jacobians, blended by a predicted soft
    mask into a dense backward flow (driving -> source), plus an occlusion map."""

    def __init__(
        self,
        num_kp: int,
        block_expansion: int,
        max_features: int,
        num_blocks: int,
        scale_factor: float,
        kp_variance: float = 0.01,
        num_channels: int = 3,
    ):
        super().__init__()
        self.down = Downscale(scale_factor)
        self.hourglass = Hourglass(
            block_expansion, (num_kp + 1) * (num_channels + 1), num_blocks, max_features
        )
        self.mask = nn.Conv2d(self.hourglass.out_features, num_kp + 1, 7, padding=3)
        self.occlusion = nn.Conv2d(self.hourglass.out_features, 1, 7, padding=3)
        self.num_kp = num_kp
        self.kp_variance = kp_variance

    def sparse_motions(self, h: int, w: int, kp_driving: dict, kp_source: dict) -> torch.Tensor:
        """``(B, K+1, h, w, 2)``: identity plus one local affine motion per keypoint."""
        value_d, value_s = kp_driving["value"], kp_source["value"]
        b, k = value_d.shape[:2]
        identity = coordinate_grid(h, w, value_d.device, value_d.dtype).view(1, 1, h, w, 2)
        local = identity - value_d.view(b, k, 1, 1, 2)
        jac = kp_source["jacobian"] @ inverse_2x2(kp_driving["jacobian"])  # (B, K, 2, 2)
        local = torch.einsum("bkij,bkhwj->bkhwi", jac, local)
        driving_to_source = local + value_s.view(b, k, 1, 1, 2)
        return torch.cat([identity.expand(b, 1, h, w, 2), driving_to_source], dim=1)

    def forward(self, source: torch.Tensor, kp_driving: dict, kp_source: dict) -> dict:
        """-> ``{"deformation": (B,h,w,2), "occlusion": (B,1,h,w), "mask": (B,K+1,h,w)}``."""
        source = self.down(source)
        b, c, h, w = source.shape
        k = self.num_kp
        heat = keypoint_gaussians(kp_driving["value"], h, w, self.kp_variance) - keypoint_gaussians(
            kp_source["value"], h, w, self.kp_variance
        )
        heat = torch.cat([heat.new_zeros(b, 1, h, w), heat], dim=1).unsqueeze(2)
        motions = self.sparse_motions(h, w, kp_driving, kp_source)
        repeated = source.unsqueeze(1).expand(b, k + 1, c, h, w).reshape(b * (k + 1), c, h, w)
        deformed = F.grid_sample(
            repeated, motions.reshape(b * (k + 1), h, w, 2), align_corners=False
        ).view(b, k + 1, c, h, w)
        features = self.hourglass(torch.cat([heat, deformed], dim=2).view(b, -1, h, w))
        mask = F.softmax(self.mask(features).float(), dim=1)  # the flow in float32 always
        deformation = (motions * mask.unsqueeze(-1)).sum(dim=1)
        occlusion = torch.sigmoid(self.occlusion(features).float())
        return {"deformation": deformation, "occlusion": occlusion, "mask": mask}


def _warp(features: torch.Tensor, deformation: torch.Tensor) -> torch.Tensor:
    """Backward-warp ``features`` by a ``(B, h, w, 2)`` sampling grid of any resolution."""
    h, w = features.shape[-2:]
    if deformation.shape[1:3] != (h, w):
        # Resize the displacement, not the grid: bilinear resizing clamps at the borders,
        # which would bend an identity grid there.
        dh, dw = deformation.shape[1:3]
        disp = deformation - coordinate_grid(dh, dw, deformation.device, deformation.dtype)
        disp = F.interpolate(
            disp.permute(0, 3, 1, 2), size=(h, w), mode="bilinear", align_corners=False
        )
        deformation = disp.permute(0, 2, 3, 1) + coordinate_grid(h, w, disp.device, disp.dtype)
    return F.grid_sample(features, deformation, align_corners=False)


class Generator(nn.Module):
    """Occlusion-aware generator: encode the source, warp its features by the dense
    motion, mask by occlusion, residual bottleneck, decode to an image in [0, 1]."""

    def __init__(
        self,
        num_kp: int,
        block_expansion: int,
        max_features: int,
        num_down_blocks: int,
        num_bottleneck_blocks: int,
        dense_motion: DenseMotionNetwork,
        num_channels: int = 3,
    ):
        super().__init__()

        def width(i: int) -> int:
            return min(max_features, block_expansion * 2**i)

        self.dense_motion = dense_motion
        self.first = SameBlock(num_channels, block_expansion, kernel_size=7)
        self.down = nn.ModuleList(DownBlock(width(i), width(i + 1)) for i in range(num_down_blocks))
        self.bottleneck = nn.Sequential(
            *(ResBlock(width(num_down_blocks)) for _ in range(num_bottleneck_blocks))
        )
        self.up = nn.ModuleList(
            UpBlock(width(num_down_blocks - i), width(num_down_blocks - i - 1))
            for i in range(num_down_blocks)
        )
        self.final = nn.Conv2d(block_expansion, num_channels, 7, padding=3)

    def forward(self, source: torch.Tensor, kp_driving: dict, kp_source: dict) -> dict:
        """-> ``{"prediction": (B,3,H,W), "deformed": (B,3,H,W), "occlusion", "deformation"}``.

        ``source`` is ``(B, 3, H, W)``, or one image ``(1, 3, H, W)`` for all ``B`` driving
        keypoints (the shifted detector's one reference frame): it is then encoded once."""
        out = self.first(source)
        for block in self.down:
            out = block(out)
        batch = len(kp_driving["value"])
        if len(source) == 1 and batch > 1:
            source = source.expand(batch, -1, -1, -1)
            out = out.expand(batch, -1, -1, -1)
        motion = self.dense_motion(source, kp_driving, kp_source)
        out = _warp(out, motion["deformation"])
        occlusion = motion["occlusion"]
        if occlusion.shape[-2:] != out.shape[-2:]:
            occlusion = F.interpolate(
                occlusion, size=out.shape[-2:], mode="bilinear", align_corners=False
            )
        out = self.bottleneck(out * occlusion)
        for block in self.up:
            out = block(out)
        return {
            "prediction": torch.sigmoid(self.final(out)),
            "deformed": _warp(source, motion["deformation"]),
            "occlusion": motion["occlusion"],
            "deformation": motion["deformation"],
        }
