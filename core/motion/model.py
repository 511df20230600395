"""The four-region motion model (Sec. 4.2) and its training objective (eq. 1).

One FOMM (detector + dense motion + generator) per region; every region model sees the
whole (unmasked) face crop, and its reconstruction loss is computed on the region's
masked driving and reconstructed images.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .blocks import inverse_2x2
from .config import MotionConfig
from .losses import (
    RandomWarp,
    ReconstructionLoss,
    background_loss,
    distance_hinge,
    distance_loss,
    equivariance_losses,
    jacobian_regulariser,
)
from .networks import DenseMotionNetwork, Generator, KeypointDetector

LOSS_NAMES = ("reconstruction", "equivariance_value", "equivariance_jacobian", "bg", "dist", "reg")


class RegionModel(nn.Module):
    """A first-order motion model for one region: ``detector`` and ``generator``."""

    def __init__(self, cfg: MotionConfig, num_kp: int):
        super().__init__()
        self.detector = KeypointDetector(
            num_kp,
            cfg.kp_block_expansion,
            cfg.kp_max_features,
            cfg.kp_num_blocks,
            cfg.temperature,
            cfg.kp_scale_factor,
        )
        dense = DenseMotionNetwork(
            num_kp,
            cfg.dm_block_expansion,
            cfg.dm_max_features,
            cfg.dm_num_blocks,
            cfg.dm_scale_factor,
            cfg.kp_variance,
        )
        self.generator = Generator(
            num_kp,
            cfg.gen_block_expansion,
            cfg.gen_max_features,
            cfg.gen_down_blocks,
            cfg.gen_bottleneck_blocks,
            dense,
        )


class MotionNetwork(nn.Module):
    """All region models of a config, ``models[region]``."""

    def __init__(self, cfg: MotionConfig):
        super().__init__()
        self.config = cfg
        self.models = nn.ModuleDict(
            {r: RegionModel(cfg, cfg.num_keypoints[r]) for r in cfg.regions}
        )


def region_losses(
    model: RegionModel,
    cfg: MotionConfig,
    recon: ReconstructionLoss,
    source: torch.Tensor,
    driving: torch.Tensor,
    mask: torch.Tensor,
    region: str,
    generator: torch.Generator | None = None,
    warp_noise: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> tuple[dict[str, torch.Tensor], dict]:
    """Unweighted losses of one region model on a batch.

    ``source``, ``driving``: ``(B, 3, H, W)`` in [0, 1]; ``mask``: ``(B, H, W)`` float region
    mask of the driving image (1 inside); ``warp_noise``: the equivariance warps' normal
    draws (:class:`RandomWarp`), else drawn from ``generator``. Returns the losses and the
    detector output.
    """
    kp_s = model.detector(source)
    kp_d = model.detector(driving)
    out = model.generator(source, kp_d, kp_s)
    pred = out["prediction"]
    if cfg.masked_loss:
        m = mask.unsqueeze(1)
        rec = recon(pred * m, driving * m)
    else:
        rec = recon(pred, driving)
    warp = RandomWarp(
        driving.shape[0],
        cfg.sigma_affine,
        cfg.sigma_tps,
        cfg.points_tps,
        driving.device,
        generator,
        warp_noise,
    )
    kp_w = model.detector(warp.warp_image(driving))
    eq_value, eq_jac = equivariance_losses(kp_d, kp_w, warp)
    losses = {
        "reconstruction": rec,
        "equivariance_value": eq_value,
        "equivariance_jacobian": eq_jac,
        "bg": background_loss(kp_d["heatmap"], 1.0 - mask, per_pixel=cfg.bg_form == "paper"),
        "dist": (
            distance_hinge(kp_d["value"], cfg.dist_threshold.get(region, 0.0))
            if cfg.dist_form == "hinge"
            else distance_loss(kp_d["value"], cfg.dist_temperature)
        ),
        "reg": jacobian_regulariser(kp_d["jacobian"]),
    }
    return losses, {"kp_driving": kp_d, "prediction": pred}


def total_loss(losses: dict[str, torch.Tensor], cfg: MotionConfig, iteration: int) -> torch.Tensor:
    """Eq. 1: ``L_rec + w_eq (L_eq_value + L_eq_jac) + ramp(t) (λ_bg L_bg + λ_dist L_dist + λ_reg L_reg)``."""
    ramp = cfg.extra_weight(iteration)
    return (
        losses["reconstruction"]
        + cfg.equivariance_value * losses["equivariance_value"]
        + cfg.equivariance_jacobian * losses["equivariance_jacobian"]
        + ramp
        * (
            cfg.lambda_bg * losses["bg"]
            + cfg.lambda_dist * losses["dist"]
            + cfg.lambda_reg * losses["reg"]
        )
    )


def relative_keypoints(kp_source: dict, kp_driving: dict, kp_reference: dict) -> dict:
    """FOMM's relative motion for cross-identity transfer: the source's keypoints moved by
    the driving's change from its reference (neutral) frame."""
    value = kp_source["value"] + (kp_driving["value"] - kp_reference["value"])
    jac = kp_driving["jacobian"] @ inverse_2x2(kp_reference["jacobian"]) @ kp_source["jacobian"]
    return {"value": value, "jacobian": jac}


def soft_masks(masks: dict[str, torch.Tensor], feather: float) -> dict[str, torch.Tensor]:
    """Region masks ``(B, H, W)`` in {0, 1} -> weights in [0, 1]: each blurred by a
    Gaussian of sigma ``feather * W`` pixels (0: unchanged), so a region's output fades
    into the face model's over a few pixels instead of ending at a hard edge."""
    if feather <= 0:
        return {r: m.float() for r, m in masks.items()}
    out = {}
    for region, mask in masks.items():
        m = mask.float().unsqueeze(1)
        sigma = feather * m.shape[-1]
        radius = max(1, math.ceil(3 * sigma))
        x = torch.arange(-radius, radius + 1, device=m.device, dtype=m.dtype)
        kernel = torch.exp(-(x**2) / (2 * sigma**2))
        kernel = kernel / kernel.sum()
        m = F.conv2d(F.pad(m, (radius, radius, 0, 0), mode="replicate"), kernel.view(1, 1, 1, -1))
        m = F.conv2d(F.pad(m, (0, 0, radius, radius), mode="replicate"), kernel.view(1, 1, -1, 1))
        out[region] = m[:, 0].clamp(0, 1)
    return out


def merge_regions(
    predictions: dict[str, torch.Tensor],
    masks: dict[str, torch.Tensor] | None,
    feather: float = 0.0,
) -> torch.Tensor:
    """Sec. 4.2's merge of per-region outputs ``(B, 3, H, W)``: the face model's output,
    then each other region's blended in by its weight ``w`` (the driving image's region
    mask ``(B, H, W)``, softened by :func:`soft_masks`): ``out = out (1 - w) + pred w``;
    black outside the face mask when one is given (the inputs' background)."""
    order = [r for r in predictions if r == "face"] + [r for r in predictions if r != "face"]
    out = predictions[order[0]]
    if masks is None:
        return out
    weights = soft_masks({r: masks[r] for r in order[1:] if r in masks}, feather)
    for region in order[1:]:
        if region in weights:
            w = weights[region].to(out.dtype).unsqueeze(1)
            out = out * (1 - w) + predictions[region] * w
    if "face" in masks:
        # The losses leave the outside of the face free: give it the inputs' black background.
        out = out * masks["face"].to(out.dtype).unsqueeze(1)
    return out
