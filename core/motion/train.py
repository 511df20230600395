"""Training loop of the motion model: resumable, cancellable, with progress.

Resuming restores network, optimizer, iteration and every RNG the loop draws from
(numpy for pair sampling, a torch generator for the equivariance warps), so a run that
stops and resumes ends in the same state as one that never stopped.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from ..common import integrity
from ..common.fileio import DamagedFileError, problem
from ..common.progress import Cancelled, Progress
from .checkpoint import MotionModelError, load_checkpoint, save_checkpoint
from .config import MotionConfig
from .data import Batch, TrainingData
from .losses import ReconstructionLoss
from .model import MotionNetwork, region_losses, total_loss

SUMMARY_KEYS = (
    "total",
    "reconstruction",
    "equivariance_value",
    "equivariance_jacobian",
    "bg",
    "dist",
    "reg",
)


def choose_device(name: str = "auto") -> torch.device:
    """``auto``: CUDA, then Apple MPS, then CPU; otherwise the named device."""
    if name != "auto":
        return torch.device(name)
    if torch.cuda.is_available():
        return torch.device("cuda")
    mps = getattr(torch.backends, "mps", None)
    if mps is not None and mps.is_available():
        return torch.device("mps")
    return torch.device("cpu")


def images_to_tensor(images: np.ndarray, device: torch.device) -> torch.Tensor:
    """``(B, H, W, 3)`` uint8 -> ``(B, 3, H, W)`` float32 in [0, 1] on ``device``."""
    return (
        torch.from_numpy(np.ascontiguousarray(images)).to(device).permute(0, 3, 1, 2).float()
        / 255.0
    )


class Trainer:
    """Network, optimizer and RNGs of one training run."""

    def __init__(self, cfg: MotionConfig, device: torch.device | str = "auto"):
        self.cfg = cfg
        self.device = choose_device(device) if isinstance(device, str) else device
        torch.manual_seed(cfg.seed)
        self.net = MotionNetwork(cfg).to(self.device)
        self.recon = ReconstructionLoss(
            cfg.perceptual, cfg.pyramid_scales, cfg.perceptual_weights, cfg.vgg_weights
        ).to(self.device)
        self.optimizer = torch.optim.Adam(
            self.net.parameters(), lr=cfg.lr, betas=tuple(cfg.adam_betas)
        )
        self.rng = np.random.default_rng(cfg.seed)
        self.warp_rng = torch.Generator().manual_seed(cfg.seed + 1)
        self.iteration = 0
        self.history: dict[str, list[float]] = {k: [] for k in SUMMARY_KEYS}

    def batch_losses(self, batch: Batch, iteration: int) -> tuple[torch.Tensor, dict[str, float]]:
        """Total loss (eq. 1, summed over regions) and per-term values summed over regions."""
        source = images_to_tensor(batch.source, self.device)
        driving = images_to_tensor(batch.driving, self.device)
        total = source.new_zeros(())
        logs = dict.fromkeys(SUMMARY_KEYS, 0.0)
        for region, model in self.net.models.items():
            if region in batch.masks:
                mask = torch.from_numpy(batch.masks[region]).to(self.device).float()
            else:
                mask = torch.ones(driving.shape[0], *driving.shape[-2:], device=self.device)
            losses, _ = region_losses(
                model, self.cfg, self.recon, source, driving, mask, region, iteration, self.warp_rng
            )
            total = total + total_loss(losses, self.cfg, iteration)
            for key, value in losses.items():
                logs[key] += float(value.detach())
        logs["total"] = float(total.detach())
        return total, logs

    def step(self, data: TrainingData) -> dict[str, float]:
        """One optimisation step on a fresh batch; returns the loss terms."""
        batch = data.sample(self.rng, self.cfg.batch_size)
        self.net.train()
        self.optimizer.zero_grad(set_to_none=True)
        total, logs = self.batch_losses(batch, self.iteration)
        if not torch.isfinite(total):
            raise FloatingPointError(
                f"motion-model loss became {float(total)} at iteration {self.iteration}; "
                "lower the learning rate (lr) or check the training images"
            )
        total.backward()
        self.optimizer.step()
        self.iteration += 1
        for key in SUMMARY_KEYS:
            self.history[key].append(logs[key])
        return logs

    # ------------------------------------------------------------ checkpoints

    def payload(self) -> dict:
        return {
            "config": self.cfg.to_dict(),
            "iteration": self.iteration,
            "model": self.net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "rng": {
                "numpy": self.rng.bit_generator.state,
                "warp": self.warp_rng.get_state(),
                "torch": torch.get_rng_state(),
            },
            "history": self.history,
        }

    def summary(self, iterations: int | None = None) -> dict:
        recent = {k: float(np.mean(v[-50:])) for k, v in self.history.items() if v}
        return {
            "preset": self.cfg.preset,
            "ablation": self.cfg.ablation,
            "regions": list(self.cfg.regions),
            "image_size": self.cfg.image_size,
            "iteration": self.iteration,
            "iterations": iterations if iterations is not None else self.iteration,
            "losses": recent,
            "device": str(self.device),
            "updated": time.strftime("%Y-%m-%d %H:%M:%S"),
        }

    def save(self, path: str | Path, iterations: int | None = None) -> Path:
        return save_checkpoint(path, self.payload(), self.summary(iterations))

    def load_state(self, data: dict, source: str = "checkpoint") -> None:
        """Restore everything from a checkpoint dict (same config required)."""
        stored = MotionConfig.from_dict(data["config"])
        diffs = stored.differences(self.cfg)
        if diffs:
            raise MotionModelError(
                f"{source}: was trained with another configuration ({', '.join(diffs)} differ); "
                "resume with the same options (preset, regions, ablation, --set) or write to a new --out"
            )
        self.net.load_state_dict(data["model"])
        self.optimizer.load_state_dict(data["optimizer"])
        self.iteration = int(data["iteration"])
        rng = data.get("rng", {})
        if "numpy" in rng:
            self.rng.bit_generator.state = rng["numpy"]
        if "warp" in rng:
            self.warp_rng.set_state(rng["warp"])
        if "torch" in rng:
            torch.set_rng_state(rng["torch"])
        self.history = {k: list(v) for k, v in data.get("history", {}).items()} or self.history


def _resume_from(out: Path, device) -> dict | None:
    """The checkpoint to resume from, or None: none there, or a damaged one, which is set
    aside (``MODEL.damaged``, with a warning) so that training starts over."""
    if not out.exists():
        return None
    try:
        return load_checkpoint(out, device)
    except DamagedFileError as exc:
        integrity.set_aside(out, f"{problem(exc)}; training starts from iteration 0")
        return None


def check_resumable(cfg: MotionConfig, out: str | Path) -> int:
    """Iteration of the checkpoint at ``out`` (0 when none); refuses another config."""
    out = Path(out)
    data = _resume_from(out, "cpu")
    if data is None:
        return 0
    diffs = MotionConfig.from_dict(data["config"]).differences(cfg)
    if diffs:
        raise MotionModelError(
            f"{out}: was trained with another configuration ({', '.join(diffs)} differ); "
            "resume with the same options (preset, regions, ablation, --set) or write to a new --out"
        )
    return int(data["iteration"])


def train_motion(
    cfg: MotionConfig,
    data: TrainingData,
    out: str | Path,
    iterations: int,
    on_update: Callable[[int, int, str], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
    device: torch.device | str = "auto",
    checkpoint_every: int = 100,
) -> Trainer:
    """Train (or resume training of) the model at ``out`` up to ``iterations`` steps.

    Writes the checkpoint every ``checkpoint_every`` steps, on cancel (Cancelled /
    KeyboardInterrupt, re-raised) and at the end.
    """
    if data.size != cfg.image_size:
        raise ValueError(
            f"training frames are {data.size} px but the model expects {cfg.image_size} px"
        )
    out = Path(out)
    trainer = Trainer(cfg, device)
    state = _resume_from(out, trainer.device)
    if state is not None:
        trainer.load_state(state, str(out))
    start = trainer.iteration
    progress = Progress(
        total=max(iterations - start, 0), on_update=on_update, should_cancel=should_cancel
    )
    try:
        while trainer.iteration < iterations:
            logs = trainer.step(data)
            if trainer.iteration % checkpoint_every == 0:
                trainer.save(out, iterations)
            progress.step(
                1,
                f"it {trainer.iteration}/{iterations} loss {logs['total']:.3f} "
                f"(rec {logs['reconstruction']:.3f}, bg {logs['bg']:.3f})",
            )
    except (Cancelled, KeyboardInterrupt):
        trainer.save(out, iterations)
        raise
    if trainer.iteration != start or not out.exists():
        trainer.save(out, iterations)
    return trainer
