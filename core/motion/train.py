"""Training loop of the motion model: resumable, cancellable, on one or several processes.

Every training pair has a number: step ``t`` trains on pairs ``t B .. t B + B - 1`` of the
global batch ``B``, and pair ``k`` (frames, augmentation and equivariance warp) is drawn
from its own generator seeded by ``(seed, k)`` (:meth:`TrainingData.pairs`). So a run
resumes from its step count alone, data loading can run in worker processes, and with
``torchrun`` each of N processes takes every N-th pair of each global batch (the
partition DistributedSampler makes, :class:`StepSampler`) and DDP averages the gradients:
the same steps as one process with the same global batch. GPU speed: mixed precision
(``amp``: bf16, or fp16 with a GradScaler), channels-last tensors, pinned memory.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..common import integrity
from ..common.fileio import DamagedFileError, problem
from ..common.progress import Cancelled, Progress
from . import distributed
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
AMP_CHOICES = ("auto", "off", "bf16", "fp16")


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


def resolve_amp(amp: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype for ``amp`` on ``device``: ``auto`` is bf16 on a CUDA GPU that
    has it (fp16 on older ones) and off elsewhere; None means full float32."""
    if amp not in AMP_CHOICES:
        raise ValueError(f"unknown amp {amp!r}; choose one of {', '.join(AMP_CHOICES)}")
    if amp == "auto":
        if device.type != "cuda":
            return None
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    return {"off": None, "bf16": torch.bfloat16, "fp16": torch.float16}[amp]


def images_to_tensor(images, device: torch.device) -> torch.Tensor:
    """``(B, H, W, 3)`` uint8 (numpy or tensor) -> ``(B, 3, H, W)`` float32 in [0, 1]."""
    if isinstance(images, np.ndarray):
        images = torch.from_numpy(np.ascontiguousarray(images))
    return images.to(device, non_blocking=True).permute(0, 3, 1, 2).float() / 255.0


def batch_tensors(batch: Batch) -> dict:
    """A :class:`Batch` as CPU tensors (what a DataLoader worker hands over)."""
    return {
        "source": torch.from_numpy(batch.source),
        "driving": torch.from_numpy(batch.driving),
        "masks": {r: torch.from_numpy(m) for r, m in batch.masks.items()},
        "warp_affine": torch.from_numpy(batch.warp_affine),
        "warp_tps": torch.from_numpy(batch.warp_tps),
    }


class PairDataset(torch.utils.data.Dataset):
    """Map-style dataset whose item is a whole (per-process) batch: ``dataset[indices]``
    -> :func:`batch_tensors` of the pairs ``indices`` (:meth:`TrainingData.pairs`)."""

    def __init__(self, data: TrainingData, seed: int, tps_points: int) -> None:
        self.data, self.seed, self.tps_points = data, seed, tps_points

    def __getitem__(self, indices: list[int]) -> dict:
        return batch_tensors(self.data.pairs(indices, self.seed, self.tps_points))


class StepSampler(torch.utils.data.Sampler):
    """Pair numbers of steps ``start .. stop - 1`` for process ``rank`` of ``world``: every
    ``world``-th pair of each global batch of ``batch`` pairs (DistributedSampler's
    partition, here resumable at any step)."""

    def __init__(self, start: int, stop: int, batch: int, rank: int = 0, world: int = 1):
        self.start, self.stop, self.batch, self.rank, self.world = start, stop, batch, rank, world

    def __len__(self) -> int:
        return max(0, self.stop - self.start)

    def __iter__(self) -> Iterator[list[int]]:
        for step in range(self.start, self.stop):
            yield list(range(step * self.batch + self.rank, (step + 1) * self.batch, self.world))


class TrainingObjective(nn.Module):
    """Eq. 1 summed over the region models, as one module (what DDP wraps)."""

    def __init__(self, net: MotionNetwork, recon: ReconstructionLoss, cfg: MotionConfig):
        super().__init__()
        self.net, self.recon, self.cfg = net, recon, cfg

    def forward(self, source, driving, masks: dict, warp_noise, iteration: int):
        """Images ``(B, 3, H, W)``, masks region -> ``(B, H, W)`` float -> the total loss and
        the unweighted terms summed over regions ``(len(SUMMARY_KEYS) - 1,)``."""
        total = source.new_zeros((), dtype=torch.float32)
        terms = source.new_zeros(len(SUMMARY_KEYS) - 1, dtype=torch.float32)
        for region, model in self.net.models.items():
            mask = masks.get(region)
            if mask is None:
                mask = torch.ones(driving.shape[0], *driving.shape[-2:], device=driving.device)
            losses, _ = region_losses(
                model, self.cfg, self.recon, source, driving, mask, region, warp_noise=warp_noise
            )
            losses = {k: v.float() for k, v in losses.items()}
            total = total + total_loss(losses, self.cfg, iteration)
            terms = terms + torch.stack([losses[k] for k in SUMMARY_KEYS[1:]])
        return total, terms


class Trainer:
    """Network, optimizer and step count of one training run (one process of ``world``).

    ``amp`` (:func:`resolve_amp`) and ``channels_last`` are speed settings: they do not
    enter the checkpoint, so a run may resume with other ones or on another device.
    """

    def __init__(
        self,
        cfg: MotionConfig,
        device: torch.device | str = "auto",
        world: distributed.World = distributed.SINGLE,
        amp: str = "off",
        channels_last: bool = False,
    ):
        self.cfg = cfg
        self.world = world
        self.device = choose_device(device) if isinstance(device, str) else device
        if cfg.batch_size % world.size:
            raise ValueError(
                f"batch_size {cfg.batch_size} does not split over {world.size} processes; "
                "give a multiple of the process count (--set batch_size=N)"
            )
        self.local_batch = cfg.batch_size // world.size
        torch.manual_seed(cfg.seed)
        self.net = MotionNetwork(cfg).to(self.device)
        self.channels_last = channels_last
        if channels_last:
            self.net = self.net.to(memory_format=torch.channels_last)
        self.recon = ReconstructionLoss(
            cfg.perceptual, cfg.pyramid_scales, cfg.perceptual_weights, cfg.vgg_weights
        ).to(self.device)
        objective = TrainingObjective(self.net, self.recon, cfg)
        if world.size > 1:
            objective.net = self.net = distributed.sync_batchnorm(self.net, self.device)
            ids = [self.device.index] if self.device.type == "cuda" else None
            objective = nn.parallel.DistributedDataParallel(objective, device_ids=ids)
        self.objective = objective
        self.amp_dtype = resolve_amp(amp, self.device)
        self.scaler = (
            torch.amp.GradScaler(self.device.type) if self.amp_dtype == torch.float16 else None
        )
        self.optimizer = torch.optim.Adam(
            self.net.parameters(), lr=cfg.lr, betas=tuple(cfg.adam_betas)
        )
        self.pairs = PairDataset(None, cfg.seed, cfg.points_tps**2 if cfg.sigma_tps > 0 else 0)
        self.iteration = 0
        # FOMM's epoch in steps (the learning-rate milestones count epochs): set from the
        # training data's group count by train_motion / the first step().
        self.steps_per_epoch: int | None = None
        self.history: dict[str, list[float]] = {k: [] for k in SUMMARY_KEYS}

    def batch_indices(self, iteration: int) -> list[int]:
        """This process's pair numbers of step ``iteration``."""
        world = self.world
        sampler = StepSampler(iteration, iteration + 1, self.cfg.batch_size, world.rank, world.size)
        return next(iter(sampler))

    def step(self, data: TrainingData) -> dict[str, float]:
        """One optimisation step on this step's pairs drawn in-process; the loss terms."""
        self.pairs.data = data
        if self.steps_per_epoch is None:
            self.steps_per_epoch = self.cfg.steps_per_epoch(data.num_groups())
        return self.train_step(self.pairs[self.batch_indices(self.iteration)])

    def _images(self, images: torch.Tensor) -> torch.Tensor:
        x = images_to_tensor(images, self.device)
        return x.contiguous(memory_format=torch.channels_last) if self.channels_last else x

    def train_step(self, batch: dict) -> dict[str, float]:
        """One optimisation step on ``batch`` (:func:`batch_tensors`); the loss terms
        summed over regions and averaged over processes."""
        source, driving = self._images(batch["source"]), self._images(batch["driving"])
        masks = {r: m.to(self.device, non_blocking=True).float() for r, m in batch["masks"].items()}
        noise = (batch["warp_affine"].to(self.device), batch["warp_tps"].to(self.device))
        if self.steps_per_epoch is None:
            raise ValueError("Trainer.steps_per_epoch is not set (cfg.steps_per_epoch(groups))")
        lr = self.cfg.learning_rate(self.iteration, self.steps_per_epoch)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        self.net.train()
        self.optimizer.zero_grad(set_to_none=True)
        autocast = (
            torch.autocast(self.device.type, dtype=self.amp_dtype)
            if self.amp_dtype is not None
            else nullcontext()
        )
        with autocast:
            total, terms = self.objective(source, driving, masks, noise, self.iteration)
        if not torch.isfinite(total):
            raise FloatingPointError(
                f"motion-model loss became {float(total)} at iteration {self.iteration}; "
                "lower the learning rate (lr), turn mixed precision off (--amp off) or check "
                "the training images"
            )
        if self.scaler is not None:
            self.scaler.scale(total).backward()
            self.scaler.step(self.optimizer)
            self.scaler.update()
        else:
            total.backward()
            self.optimizer.step()
        self.iteration += 1
        values = distributed.mean_over_processes(torch.cat([total.detach()[None], terms.detach()]))
        logs = dict(zip(SUMMARY_KEYS, values.cpu().tolist(), strict=True))
        for key in SUMMARY_KEYS:
            self.history[key].append(logs[key])
        return logs

    # ------------------------------------------------------------ checkpoints

    def payload(self) -> dict:
        return {
            "config": self.cfg.to_dict(),
            "iteration": self.iteration,
            "steps_per_epoch": self.steps_per_epoch,
            "model": self.net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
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
            "processes": self.world.size,
            "updated": time.strftime("%Y-%m-%d %H:%M:%S"),
        }

    def save(self, path: str | Path, iterations: int | None = None) -> Path | None:
        """Write the checkpoint (the main process only; others return None)."""
        if not self.world.main:
            return None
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
        if data.get("steps_per_epoch"):
            self.steps_per_epoch = int(data["steps_per_epoch"])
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


def training_batches(trainer: Trainer, data: TrainingData, start: int, stop: int, workers: int):
    """Batches of steps ``start .. stop - 1`` for the trainer's process: drawn inline, or
    by ``workers`` DataLoader processes (pinned memory on CUDA)."""
    trainer.pairs.data = data
    sampler = StepSampler(
        start, stop, trainer.cfg.batch_size, trainer.world.rank, trainer.world.size
    )
    if workers <= 0:
        return (trainer.pairs[indices] for indices in sampler)
    return torch.utils.data.DataLoader(
        trainer.pairs,
        batch_size=None,
        sampler=sampler,
        num_workers=workers,
        pin_memory=trainer.device.type == "cuda",
        persistent_workers=True,
    )


def train_motion(
    cfg: MotionConfig,
    data: TrainingData,
    out: str | Path,
    iterations: int,
    on_update: Callable[[int, int, str], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
    device: torch.device | str = "auto",
    checkpoint_every: int = 100,
    num_workers: int = 0,
    amp: str = "off",
    channels_last: bool = False,
    world: distributed.World | None = None,
) -> Trainer:
    """Train (or resume training of) the model at ``out`` up to ``iterations`` steps.

    Writes the checkpoint every ``checkpoint_every`` steps, on cancel (Cancelled /
    KeyboardInterrupt, re-raised) and at the end. ``num_workers`` > 0 draws the pairs in
    that many DataLoader processes. ``world`` (default: what ``torchrun`` set in the
    environment): one process of several, each on its GPU ``cuda:LOCAL_RANK``; the main
    process writes the checkpoint, which any process count can resume.
    """
    if data.size != cfg.image_size:
        raise ValueError(
            f"training frames are {data.size} px but the model expects {cfg.image_size} px"
        )
    world = world or distributed.world_from_env()
    device = choose_device(device) if isinstance(device, str) else device
    if world.size > 1 and device.type == "cuda" and device.index is None:
        device = torch.device("cuda", world.local_rank)
        torch.cuda.set_device(device)
    started_group = world.size > 1 and not torch.distributed.is_initialized()
    distributed.init(world, device)
    try:
        out = Path(out)
        trainer = Trainer(cfg, device, world, amp, channels_last)
        trainer.steps_per_epoch = cfg.steps_per_epoch(data.num_groups())
        state = _resume_from(out, trainer.device)
        if state is not None:
            trainer.load_state(state, str(out))
        start = trainer.iteration
        progress = Progress(
            total=max(iterations - start, 0),
            on_update=on_update if world.main else None,
            should_cancel=should_cancel,
        )
        try:
            for batch in training_batches(trainer, data, start, iterations, num_workers):
                logs = trainer.train_step(batch)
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
        distributed.barrier()
        return trainer
    finally:
        if started_group:
            distributed.shutdown()
