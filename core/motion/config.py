"""Configuration of the landmark (motion) model: presets, ablations, serialisation.

A config is stored inside every checkpoint; training resumes only into the same config.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from ..common import regions as R

PRESETS = ("cpu", "paper")
# The cpu preset's steps (constant learning rate): 3,000 steps at 64 px are about 28
# minutes on two free Xeon cores and beat 1,500 on actors and recordings
# (bench/bench_table1.py, docs/benchmarks.md).
CPU_ITERATIONS = 3000
ABLATIONS = ("none", "no-seg", "no-extra", "fomm")
REGION_CHOICES = ("all", "full")
PERCEPTUAL = ("pyramid", "random-vgg", "vgg19")
DIST_FORMS = ("exp", "hinge")
BG_FORMS = ("paper", "mass")

# Keypoints of the single-model ablations: "no-seg" keeps the paper's total (24+24+12+12),
# "fomm" is the original first-order model's 10.
# Overrides for a tiny model on the cpu preset: 32 px, 8-32 channels (about 0.1 s a step on
# one core), for tests and short benchmark trainings.
TINY_OVERRIDES = dict(
    image_size=32,
    kp_block_expansion=8,
    kp_max_features=32,
    dm_block_expansion=8,
    dm_max_features=32,
    dm_num_blocks=2,
    dm_scale_factor=0.5,
    gen_block_expansion=8,
    gen_max_features=32,
    gen_bottleneck_blocks=1,
)
NO_SEG_KEYPOINTS = sum(R.KEYPOINTS_PER_REGION.values())
FOMM_KEYPOINTS = 10


@dataclass
class MotionConfig:
    """Every hyper-parameter of the model and its training (sizes in pixels)."""

    preset: str = "cpu"
    ablation: str = "none"
    image_size: int = 64
    regions: tuple[str, ...] = R.REGIONS
    num_keypoints: dict[str, int] = field(default_factory=lambda: dict(R.KEYPOINTS_PER_REGION))
    # Keypoint detector (FOMM vox-256: 32, 1024, 5 blocks, scale 0.25, T 0.1).
    kp_block_expansion: int = 16
    kp_max_features: int = 128
    kp_num_blocks: int = 3
    kp_scale_factor: float = 0.5
    temperature: float = 0.1
    # Dense motion network (FOMM: 64, 1024, 5 blocks, scale 0.25).
    dm_block_expansion: int = 16
    dm_max_features: int = 128
    dm_num_blocks: int = 3
    dm_scale_factor: float = 0.25
    kp_variance: float = 0.01
    # Generator (FOMM: 64, 512, 2 down blocks, 6 residual blocks).
    gen_block_expansion: int = 16
    gen_max_features: int = 128
    gen_down_blocks: int = 2
    gen_bottleneck_blocks: int = 2
    # Losses (eq. 1).
    perceptual: str = "pyramid"
    vgg_weights: str = ""
    pyramid_scales: tuple[float, ...] = (1.0, 0.5, 0.25, 0.125)
    perceptual_weights: tuple[float, ...] = (10.0, 10.0, 10.0, 10.0, 10.0)
    equivariance_value: float = 10.0
    equivariance_jacobian: float = 10.0
    sigma_affine: float = 0.05
    sigma_tps: float = 0.005
    points_tps: int = 5
    # Sec. 4.3: lambda_bg = lambda_dist = lambda_reg = 5, T = 300 (eq. 2-4).
    lambda_bg: float = 5.0
    lambda_dist: float = 5.0
    lambda_reg: float = 5.0
    dist_temperature: float = 300.0
    # An addition, on by default: "mass" is eq. 2 without its 1/(h w), 1/k sum C M, the
    # heatmap mass on the background (h w times stronger); "paper" is eq. 2 as written.
    # bench/bench_motion.py, 90 s each: keypoints off their region 0.02 ("mass") against
    # 0.67 ("paper", as many as without L_bg at all), docs/motion_model.md.
    bg_form: str = "mass"
    # Additions, off by default: "hinge" replaces eq. 3 by max(0, threshold_r - |kp_i -
    # kp_j|) with these per-region thresholds; warmup > 0 ramps the extra terms in.
    dist_form: str = "exp"
    dist_threshold: dict[str, float] = field(
        default_factory=lambda: {R.FACE: 0.1, R.MOUTH: 0.05, R.LEFT_EYE: 0.04, R.RIGHT_EYE: 0.04}
    )
    warmup: int = 0
    masked_loss: bool = True
    # Sec. 4.2: region outputs blended into the face model's by the driving image's region
    # masks, softened by a Gaussian of this sigma (fraction of the image side).
    merge_feather: float = 0.02
    # Training (FOMM vox-256: Adam 2e-4, betas (0.5, 0.999), batch 40, 100 epochs of
    # 75 repeats of the groups, learning rate x0.1 at epochs 60 and 90). An empty
    # ``epoch_milestones`` keeps the learning rate constant (the cpu preset).
    batch_size: int = 4
    lr: float = 2e-4
    adam_betas: tuple[float, float] = (0.5, 0.999)
    epochs: int = 100
    num_repeats: int = 75
    epoch_milestones: tuple[int, ...] = ()
    lr_decay: float = 0.1
    p_render: float = 0.5
    # Pair-consistent augmentation: mirror half the pairs (FOMM vox), colour jitter 0.3
    # (FOMM uses 0.1; 0.3 matched unseen skin tones better, docs/motion_model.md).
    flip_probability: float = 0.5
    colour_jitter: float = 0.3
    max_frames_per_group: int = 400
    seed: int = 0

    def to_dict(self) -> dict:
        """Plain JSON-able dict (tuples become lists)."""
        data = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}

    @classmethod
    def from_dict(cls, data: dict) -> MotionConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = set(data) - set(names)
        if unknown:
            raise ValueError(f"unknown motion-model config keys: {sorted(unknown)}")
        values = {}
        for key, value in data.items():
            default = getattr(cls(), key)
            values[key] = tuple(value) if isinstance(default, tuple) else value
        return cls(**values)

    def differences(self, other: MotionConfig) -> list[str]:
        """Names of the fields that differ (``vgg_weights`` path excluded)."""
        a, b = self.to_dict(), other.to_dict()
        return [k for k in a if k != "vgg_weights" and a[k] != b[k]]

    def extra_weight(self, iteration: int) -> float:
        """Ramp factor of L_bg, L_dist, L_reg: 1 (the paper); with the ``warmup`` addition
        0 at iteration 0 and 1 from ``warmup`` on."""
        if self.warmup <= 0:
            return 1.0
        return min(1.0, iteration / self.warmup)

    def steps_per_epoch(self, groups: int) -> int:
        """FOMM's epoch in optimiser steps: ``num_repeats`` passes over the ``groups``
        (videos / identities), ``batch_size`` pairs a step."""
        return max(1, math.ceil(groups * self.num_repeats / self.batch_size))

    def learning_rate(self, iteration: int, steps_per_epoch: int) -> float:
        """FOMM's MultiStepLR: ``lr * lr_decay ** (milestones passed)`` at ``iteration``."""
        epoch = iteration // max(1, steps_per_epoch)
        passed = sum(1 for m in self.epoch_milestones if epoch >= m)
        return self.lr * self.lr_decay**passed


def make_config(
    preset: str = "cpu",
    regions: str = "all",
    ablation: str = "none",
    **overrides,
) -> MotionConfig:
    """A config from a preset (``cpu``: 64 px, narrow nets; ``paper``: 256 px, FOMM vox-256),
    a region choice (``all`` four models or ``full`` face only) and an ablation
    (``none``, ``no-seg``, ``no-extra``, ``fomm``); ``overrides`` set any field."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    if regions not in REGION_CHOICES:
        raise ValueError(f"unknown regions {regions!r}; choose 'all' or 'full'")
    if ablation not in ABLATIONS:
        raise ValueError(f"unknown ablation {ablation!r}; choose one of {', '.join(ABLATIONS)}")
    cfg = MotionConfig(preset=preset, ablation=ablation)
    if preset == "paper":
        cfg = dataclasses.replace(
            cfg,
            image_size=256,
            kp_block_expansion=32,
            kp_max_features=1024,
            kp_num_blocks=5,
            kp_scale_factor=0.25,
            dm_block_expansion=64,
            dm_max_features=1024,
            dm_num_blocks=5,
            dm_scale_factor=0.25,
            gen_block_expansion=64,
            gen_max_features=512,
            gen_down_blocks=2,
            gen_bottleneck_blocks=6,
            batch_size=40,
            epoch_milestones=(60, 90),
            max_frames_per_group=2000,
        )
    if regions == "full" or ablation in ("no-seg", "fomm"):
        cfg.regions = (R.FACE,)
        cfg.num_keypoints = {R.FACE: R.KEYPOINTS_PER_REGION[R.FACE]}
    if ablation == "no-seg":
        cfg.num_keypoints = {R.FACE: NO_SEG_KEYPOINTS}
    if ablation in ("no-extra", "fomm"):
        cfg.lambda_bg = cfg.lambda_dist = cfg.lambda_reg = 0.0
    if ablation == "fomm":
        cfg.num_keypoints = {R.FACE: FOMM_KEYPOINTS}
        cfg.masked_loss = False
    cfg.dist_threshold = {r: cfg.dist_threshold[r] for r in cfg.regions}
    for key, value in overrides.items():
        if not hasattr(cfg, key):
            raise ValueError(f"unknown motion-model setting {key!r}")
        setattr(cfg, key, value)
    if cfg.bg_form not in BG_FORMS:
        raise ValueError(f"unknown bg_form {cfg.bg_form!r}; choose one of {BG_FORMS}")
    if cfg.dist_form not in DIST_FORMS:
        raise ValueError(f"unknown dist_form {cfg.dist_form!r}; choose one of {DIST_FORMS}")
    if cfg.perceptual not in PERCEPTUAL:
        raise ValueError(f"unknown perceptual loss {cfg.perceptual!r}; choose one of {PERCEPTUAL}")
    return cfg


def default_iterations(cfg: MotionConfig, groups: int) -> int:
    """Training steps when none are asked: :data:`CPU_ITERATIONS` for the cpu preset; with
    FOMM's learning-rate milestones (the paper preset), ``epochs`` of its epoch length over
    ``groups`` frame groups."""
    if cfg.epoch_milestones:
        return cfg.epochs * cfg.steps_per_epoch(groups)
    return CPU_ITERATIONS
