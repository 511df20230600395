"""Using a trained motion model: keypoints, style transfer, the shifted detector (Sec. 5.4).

>>> model = MotionModel.load("face.fpcmotion")
>>> feats = model.keypoints(images)            # region -> (kp (B,k,2), jac (B,k,2,2))
>>> feats = model.keypoints(images, shifted=True)
>>> out = model.transfer(actor_frame, renders, driving_reference=neutral_render)
>>> same = model.self_transfer(take_frames, masks=take_masks)   # Sec. 5.4

Every call works in chunks of ``batch_size`` images, so memory stays bounded however
long the input; outputs are numpy arrays (float32 keypoints, uint8 images).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .blocks import resize
from .checkpoint import load_checkpoint
from .config import MotionConfig
from .model import MotionNetwork, merge_regions, relative_keypoints
from .train import choose_device

Features = dict[str, tuple[np.ndarray, np.ndarray]]

PRECISIONS = ("auto", "fp32", "bf16")
PRECISION_ENV = "FPC_MOTION_PRECISION"  # fp32 / bf16: what ``auto`` means (default fp32)


def native_bf16() -> bool:
    """Whether this CPU has bf16 instructions (AVX-512 BF16 or AMX): emulated bf16 is
    slower than float32."""
    probes = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in probes)


def inference_precision(precision: str = "auto") -> str:
    """``fp32`` or ``bf16``: what the model's convolutions compute in. ``auto``:
    :data:`PRECISION_ENV` when set, else fp32. bf16 (autocast; keypoints, Jacobians and
    flows stay float32) reads a take about 1.3x faster on a CPU with native bf16, but it
    moves a trained model's keypoints of real takes by 4-16 % of their spread, five times
    what a change of one grey level in the input does (docs/benchmarks.md, "Equal
    footing"): it is for those who ask for it."""
    if precision == "auto":
        precision = os.environ.get(PRECISION_ENV, "").strip().lower() or "fp32"
    if precision not in PRECISIONS or precision == "auto":
        raise ValueError(
            f"unknown motion model precision {precision!r} ({PRECISION_ENV}?); choose fp32 "
            "or bf16"
        )
    return precision


def map_in_streams(fn: Callable, items: Iterable, streams: int | None = None) -> Iterator:
    """``fn(item)`` for each of ``items``, in order, computed on ``streams`` threads
    (default: torch's thread count) with one torch thread each, then restored. On a few
    CPU cores the small convolutions of the cpu preset use two 1-thread streams better
    than one 2-thread stream (1.2x on 2 cores, the same numbers: docs/benchmarks.md).
    Items are read ahead by at most ``streams`` (bounded memory)."""
    threads = torch.get_num_threads()
    streams = threads if streams is None else streams
    if streams <= 1:
        yield from map(fn, items)
        return
    pending: list[Future] = []
    torch.set_num_threads(1)
    pool = ThreadPoolExecutor(streams, thread_name_prefix="fpc-keypoints")
    try:
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) > streams:
                yield pending.pop(0).result()
        while pending:
            yield pending.pop(0).result()
    finally:
        for future in pending:
            future.cancel()
        pool.shutdown(wait=True)
        torch.set_num_threads(threads)


class MotionModel:
    """A trained multi-region motion model in eval mode."""

    def __init__(
        self,
        net: MotionNetwork,
        iteration: int = 0,
        path: str | Path | None = None,
        precision: str = "auto",
    ):
        # Channels-last convolutions: the shifted detector took 15-20 % less time a frame
        # on 2 CPU cores (docs/benchmarks.md, "Equal footing"), with the same keypoints
        # to 3e-6.
        self.net = net.eval().to(memory_format=torch.channels_last)
        self.config: MotionConfig = net.config
        self.iteration = iteration
        self.path = Path(path) if path else None
        self.device = next(net.parameters()).device
        self.precision = inference_precision(precision)

    @classmethod
    def load(
        cls, path: str | Path, device: str | torch.device = "auto", precision: str = "auto"
    ) -> MotionModel:
        """Load a checkpoint written by ``fpc train-motion``; ``precision``: see
        :func:`inference_precision`."""
        device = choose_device(device) if isinstance(device, str) else device
        data = load_checkpoint(path, device)
        cfg = MotionConfig.from_dict(data["config"])
        net = MotionNetwork(cfg).to(device)
        net.load_state_dict(data["model"])
        return cls(net, int(data["iteration"]), path, precision)

    def _computing(self) -> contextlib.AbstractContextManager:
        """Autocast to bf16 where :attr:`precision` says so (the convolutions; keypoints,
        Jacobians and warps stay float32)."""
        if self.precision == "bf16":
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    @property
    def regions(self) -> tuple[str, ...]:
        return tuple(self.config.regions)

    @property
    def image_size(self) -> int:
        return self.config.image_size

    # ------------------------------------------------------------ input handling

    def prepare(self, images) -> torch.Tensor:
        """Images -> ``(B, 3, S, S)`` float in [0, 1] on the model's device.

        Accepts ``(B, H, W, 3)`` or ``(H, W, 3)`` uint8 / float (0-1) arrays or tensors, or
        ``(B, 3, H, W)`` float tensors; square inputs of any size are resized to S.
        """
        if isinstance(images, np.ndarray):
            x = torch.from_numpy(np.ascontiguousarray(images))
        elif isinstance(images, torch.Tensor):
            x = images
        else:
            raise TypeError(
                f"images must be a numpy array or torch tensor, got {type(images).__name__}"
            )
        if x.ndim == 3:
            x = x.unsqueeze(0)
        if x.ndim != 4:
            raise ValueError(
                f"images must be (B, H, W, 3) or (B, 3, H, W), got shape {tuple(x.shape)}"
            )
        channels_last = isinstance(images, np.ndarray) or x.shape[1] != 3
        if channels_last:
            if x.shape[-1] != 3:
                raise ValueError(f"images must be RGB (B, H, W, 3), got shape {tuple(x.shape)}")
            x = x.permute(0, 3, 1, 2)
        x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
        return resize(x.to(self.device), self.image_size)

    def _masks(self, masks: dict | None, count: int) -> dict[str, torch.Tensor] | None:
        if masks is None:
            return None
        out = {}
        for region, mask in masks.items():
            m = torch.as_tensor(np.asarray(mask), device=self.device).float()
            if m.ndim == 2:
                m = m.unsqueeze(0)
            m = F.interpolate(m.unsqueeze(1), size=(self.image_size,) * 2, mode="nearest")[:, 0]
            out[region] = m.expand(count, -1, -1) if m.shape[0] == 1 else m
        return out

    @staticmethod
    def _chunks(n: int, size: int) -> Iterator[slice]:
        for start in range(0, n, size):
            yield slice(start, min(n, start + size))

    # ------------------------------------------------------------ keypoints

    @torch.no_grad()
    def keypoints(
        self,
        images,
        shifted: bool = False,
        reference=None,
        batch_size: int = 32,
        masks: dict | None = None,
    ) -> Features:
        """Keypoints and Jacobians of every region model.

        ``images``: see :meth:`prepare`. ``shifted``: the shifted detector of Sec. 5.4
        (:meth:`self_transfer`: each frame re-synthesised from ``reference``, default the
        first image, by the merged model with the frames' region ``masks``), then detected.
        Returns region -> ``(kp (B, k, 2), jac (B, k, 2, 2))`` float32 numpy.
        """
        images = _batched(images)
        ref = self.prepare(reference if reference is not None else images[:1])[:1]
        out: dict[str, tuple[list, list]] = {r: ([], []) for r in self.regions}
        for part in self._chunks(len(images), batch_size):
            x = self.prepare(images[part])  # one chunk at a time: bounded memory
            with self._computing():
                if shifted:
                    x = self._transfer_chunk(ref, x, None, self._chunk_masks(masks, part, len(x)))
                kps = {region: model.detector(x) for region, model in self.net.models.items()}
            for region, kp in kps.items():
                out[region][0].append(kp["value"].float().cpu().numpy())
                out[region][1].append(kp["jacobian"].float().cpu().numpy())
        return {r: (np.concatenate(v[0]), np.concatenate(v[1])) for r, v in out.items()}

    def iter_keypoints(
        self, batches: Iterable, shifted: bool = False, reference=None
    ) -> Iterator[Features]:
        """:meth:`keypoints` over an iterable of image batches (e.g. a long take)."""
        for images in batches:
            yield self.keypoints(images, shifted=shifted, reference=reference)

    def self_transfer(self, images, reference=None, masks: dict | None = None) -> np.ndarray:
        """Sec. 5.4's shifted frames: ``images`` of one recording re-synthesised from its
        ``reference`` frame (default the first) by the merged model, with the frames' own
        region ``masks`` (region -> (B, H, W) bool; None: the face model's output alone).
        -> ``(B, S, S, 3)`` uint8, nearly the input, in the generator's output domain."""
        images = _batched(images)
        ref = images[:1] if reference is None else reference
        return self.transfer(ref, images, None, masks)

    # ------------------------------------------------------------ style transfer

    def _chunk_masks(self, masks: dict | None, part: slice, count: int):
        if masks is None:
            return None
        return self._masks({r: m if np.ndim(m) == 2 else m[part] for r, m in masks.items()}, count)

    def _transfer_chunk(self, src, drv, ref, masks) -> torch.Tensor:
        """Merged output ``(B, 3, S, S)`` in [0, 1] for prepared tensors (``ref``: the
        driving's reference for relative motion, or None for absolute motion). ``src`` is
        one source per driving frame, or one for all, detected and encoded once."""
        preds = {}
        count = len(drv)
        for region, model in self.net.models.items():
            kp_s, kp_d = model.detector(src), model.detector(drv)
            if len(src) == 1:
                kp_s = {k: v.expand(count, *v.shape[1:]) for k, v in kp_s.items()}
            if ref is not None:
                kp_r = model.detector(ref)
                kp_r = {k: v.expand(len(drv), *v.shape[1:]) for k, v in kp_r.items()}
                kp_d = relative_keypoints(kp_s, kp_d, kp_r)
            preds[region] = model.generator(src, kp_d, kp_s)["prediction"]
        return merge_regions(preds, masks, self.config.merge_feather).clamp(0, 1)

    @torch.no_grad()
    def transfer(
        self,
        source,
        driving,
        driving_reference=None,
        masks: dict | None = None,
        batch_size: int = 16,
    ) -> np.ndarray:
        """Animate ``source`` (one image or one per driving frame) with the expression of
        each ``driving`` image -> ``(B, S, S, 3)`` uint8.

        With ``driving_reference`` (e.g. the driving identity's neutral frame) motion is
        relative (FOMM): the source moves as the driving moved away from its reference,
        which transfers expression across identities. Region outputs are merged
        (Sec. 4.2, :func:`merge_regions`) by ``masks`` region -> (H, W) or (B, H, W) bool:
        the driving frames' masks (the paper; the output has the driving's layout when
        source and driving are one face), or, across identities, the source's (the
        output keeps the source's layout). Without masks the face model's output.
        """
        driving, source = _batched(driving), _batched(source)
        one_source = len(source) == 1
        if not one_source and len(source) != len(driving):
            raise ValueError(f"{len(source)} source images for {len(driving)} driving images")
        ref = self.prepare(driving_reference)[:1] if driving_reference is not None else None
        single = self.prepare(source) if one_source else None
        results = []
        for part in self._chunks(len(driving), batch_size):
            drv = self.prepare(driving[part])
            src = single if one_source else self.prepare(source[part])
            with self._computing():
                merged = self._transfer_chunk(
                    src, drv, ref, self._chunk_masks(masks, part, len(drv))
                ).float()
            results.append((merged * 255 + 0.5).byte().permute(0, 2, 3, 1).cpu().numpy())
        return np.concatenate(results)

    def reconstruct(self, source, driving, masks: dict | None = None) -> np.ndarray:
        """Same-identity reconstruction of ``driving`` from ``source`` (absolute motion),
        merged by the driving frames' ``masks``."""
        return self.transfer(source, driving, None, masks)


def _batched(images):
    """Add the batch axis to one ``(H, W, 3)`` image; batches pass through unchanged."""
    if isinstance(images, np.ndarray | torch.Tensor) and images.ndim == 3:
        return images[None]
    return images


def style_transfer_expressions(
    model: MotionModel,
    actor_image: np.ndarray,
    render_images: np.ndarray,
    render_neutral: np.ndarray,
    actor_masks: dict | None = None,
    batch_size: int = 16,
) -> np.ndarray:
    """Sec. 5.3's extra encoder examples: rendered expressions ``(N, H, W, 3)`` carried onto
    a recorded actor's neutral-ish frame ``(H, W, 3)``, relative to the render identity's
    neutral image. Across identities the output keeps the actor's layout, so the regions
    are merged by the actor frame's masks. Returns ``(N, S, S, 3)`` uint8 images."""
    return model.transfer(actor_image, render_images, render_neutral, actor_masks, batch_size)
