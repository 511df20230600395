"""Training frames of the motion model: rendered identities and recorded takes.

Every *group* is one rendered identity or one take: source and driving frames of a
training pair always come from the same group, and each pair is a render with
probability ``p_render`` (when both kinds exist). Frames are held in memory at the
model's size (``max_frames_per_group`` evenly spaced frames per group bounds memory).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..common import regions as R
from ..common.optional import cv2
from .augment import apply_colour, colour_params, flip_pair

RENDER = "render"
RECORDING = "recording"


@dataclass
class FrameGroup:
    """Frames of one identity or take: ``images (N, S, S, 3)`` uint8 RGB with black
    background, ``masks`` region -> ``(N, S, S)`` bool."""

    kind: str
    name: str
    images: np.ndarray
    masks: dict[str, np.ndarray]

    def __post_init__(self) -> None:
        if self.images.ndim != 4 or self.images.shape[-1] != 3 or self.images.dtype != np.uint8:
            raise ValueError(
                f"{self.name}: images must be (N, S, S, 3) uint8, got {self.images.dtype} {self.images.shape}"
            )
        for region, mask in self.masks.items():
            if mask.shape != self.images.shape[:3]:
                raise ValueError(
                    f"{self.name}: mask {region!r} has shape {mask.shape}, images {self.images.shape[:3]}"
                )

    def __len__(self) -> int:
        return len(self.images)


@dataclass
class Batch:
    """A training batch: ``source``/``driving`` ``(B, S, S, 3)`` uint8, ``masks`` region ->
    ``(B, S, S)`` bool of the driving frames, ``kinds`` per sample."""

    source: np.ndarray
    driving: np.ndarray
    masks: dict[str, np.ndarray]
    kinds: list[str]
    # Standard-normal draws of each pair's equivariance warp: (B, 2, 3) affine and
    # (B, 1, P) thin-plate spline (``core.motion.losses.RandomWarp``); None: not drawn.
    warp_affine: np.ndarray | None = None
    warp_tps: np.ndarray | None = None


class TrainingData:
    """Draws (source, driving) pairs from render and recording groups.

    ``flip`` (probability of a left-right mirror) and ``colour`` (strength of a colour
    change) augment each pair consistently (``core.motion.augment``); 0 turns them off.
    """

    def __init__(
        self,
        groups: Iterable[FrameGroup],
        p_render: float = 0.5,
        flip: float = 0.0,
        colour: float = 0.0,
    ):
        groups = [g for g in groups if len(g) > 0]
        if not groups:
            raise ValueError(
                "no training frames: give a rendered dataset (--data) and/or takes (--takes)"
            )
        self.by_kind = {
            RENDER: [g for g in groups if g.kind == RENDER],
            RECORDING: [g for g in groups if g.kind == RECORDING],
        }
        sizes = {g.images.shape[1:3] for g in groups}
        if len(sizes) != 1:
            raise ValueError(f"training frames have different sizes {sorted(sizes)}")
        self.size = groups[0].images.shape[1]
        self.regions = set.intersection(*(set(g.masks) for g in groups))
        self.p_render = p_render
        self.flip = flip
        self.colour = colour

    def num_groups(self) -> int:
        """Rendered identities plus takes (FOMM's "videos" of an epoch)."""
        return sum(len(v) for v in self.by_kind.values())

    def num_frames(self, kind: str | None = None) -> int:
        kinds = [kind] if kind else list(self.by_kind)
        return sum(len(g) for k in kinds for g in self.by_kind[k])

    def draw_pair(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, dict, str]:
        """One augmented pair of distinct frames of one group: source, driving ``(S, S, 3)``,
        the driving's masks region -> ``(S, S)`` and the group's kind."""
        if self.by_kind[RENDER] and self.by_kind[RECORDING]:
            kind = RENDER if rng.random() < self.p_render else RECORDING
        else:
            kind = RENDER if self.by_kind[RENDER] else RECORDING
        groups = self.by_kind[kind]
        group = groups[int(rng.integers(len(groups)))]
        if len(group) > 1:
            i, j = (int(v) for v in rng.choice(len(group), size=2, replace=False))
        else:
            i = j = 0
        s_img, d_img = group.images[i], group.images[j]
        d_masks = {r: group.masks[r][j] for r in self.regions}
        if self.flip > 0 and rng.random() < self.flip:
            s_img, d_img, d_masks = flip_pair(s_img, d_img, d_masks)
        if self.colour > 0:
            params = colour_params(rng, self.colour)
            s_img, d_img = apply_colour(s_img, params), apply_colour(d_img, params)
        return s_img, d_img, d_masks, kind

    def sample(self, rng: np.random.Generator, batch_size: int) -> Batch:
        """``batch_size`` random pairs of distinct frames of one group each."""
        return _stack([self.draw_pair(rng) for _ in range(batch_size)], self.regions)

    def pairs(self, indices, seed: int, tps_points: int = 0) -> Batch:
        """The training pairs numbered ``indices``: pair k is drawn from its own generator
        ``default_rng([seed, k])``, with its warp's normal draws (``tps_points`` spline
        weights), so a pair is the same whichever process or worker draws it, and a run
        resumes from its step count alone."""
        drawn, affine, tps = [], [], []
        for k in indices:
            rng = np.random.default_rng([seed, int(k)])
            drawn.append(self.draw_pair(rng))
            affine.append(rng.standard_normal((2, 3)))
            tps.append(rng.standard_normal((1, tps_points)))
        batch = _stack(drawn, self.regions)
        batch.warp_affine = np.asarray(affine, np.float32)
        batch.warp_tps = np.asarray(tps, np.float32).reshape(len(drawn), 1, tps_points)
        return batch


def _stack(drawn: list[tuple], regions) -> Batch:
    return Batch(
        np.stack([d[0] for d in drawn]),
        np.stack([d[1] for d in drawn]),
        {r: np.stack([d[2][r] for d in drawn]) for r in regions},
        [d[3] for d in drawn],
    )


def _resize_frames(images: np.ndarray, masks: dict[str, np.ndarray], size: int):
    if images.shape[1] == size and images.shape[2] == size:
        return images, masks
    out = np.stack([cv2.resize(im, (size, size), interpolation=cv2.INTER_AREA) for im in images])
    out_masks = {
        r: np.stack(
            [
                cv2.resize(m.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST)
                for m in ms
            ]
        ).astype(bool)
        for r, ms in masks.items()
    }
    if R.FACE in out_masks:
        out[~out_masks[R.FACE]] = 0  # area resampling bleeds the face over the mask's edge
    return out, out_masks


def _even_subset(n: int, most: int) -> np.ndarray:
    if n <= most:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, most).round().astype(int))


def groups_from_dataset(path: str | Path, size: int, max_frames: int) -> list[FrameGroup]:
    """One render group per identity of a rendered dataset (``core.dataset``), cropped and
    masked from its exact landmarks with one box per identity
    (``core.face_masks.prepare_sequence``), as a helmet take and the encoder's features
    are cropped."""
    from ..rig.dataset import Dataset
    from ..take.face_masks import prepare_sequence

    ds = Dataset.open(path)
    landmarks = ds.landmarks()
    groups = []
    for i, name in enumerate(ds.identities):
        done = [s for s in range(landmarks.shape[1]) if np.isfinite(landmarks[i, s]).all()]
        done = [done[k] for k in _even_subset(len(done), max_frames)]
        if done:
            images = np.stack([ds.load_image(i, s) for s in done])
            crops, masks = prepare_sequence(images, landmarks[i, done], size)
            groups.append(FrameGroup(RENDER, f"{path}:{name}", crops, masks))
    if not groups:
        raise ValueError(
            f"{path}: the dataset has no finished images with landmarks; render it first "
            "(fpc render-dataset) so that every image has its landmark sidecar"
        )
    return groups


def take_frame_masks(take, frame: int) -> dict[str, np.ndarray]:
    """Region masks ``(256, 256)`` bool of one take frame from that frame's own 68
    landmarks (``take.landmarks``: the face mesh's points where the take has a mesh,
    detected by the 68-point model otherwise, interpolated on filled frames): the convex
    hull of each region grown by the take's margin, the face hull unchanged (the
    background mask of eq. 2). A user's region polygon (``fpc take-override --mask``) stays."""
    from ..take import face_masks, store

    masks = face_masks.region_masks(take.landmarks[frame], store.SIZE, take.margin)
    fixed = take.overrides.get("masks") or {}
    if fixed:
        stored = take.masks_at(frame)
        masks.update({r: stored[r] for r in fixed if r in stored})
    return masks


def iter_take_frames(take, batch: int = 32, frames=None):
    """The landmark model's view of a take: the take's crops (as
    ``core.take.store.iter_faces``), but every frame black outside its own face hull and
    with its own region masks (:func:`take_frame_masks`, Sec. 4.2-4.3), where the take
    may store one set for all frames (helmet mode: the union over the take, so the mouth
    mask of a closed mouth covered every jaw position). Yields ``(frames (B,), images (B,
    256, 256, 3) uint8, masks region -> (B, 256, 256) bool)`` for frames with a face."""
    from ..take import store

    return store.iter_faces(take, batch, frames, lambda index: take_frame_masks(take, index))


def take_training_frames(take) -> np.ndarray:
    """Frames of a take the landmark model trains on: those where the landmarks were
    detected (real per-frame landmarks; a helmet take examines 48 frames unless
    preprocessed with ``--every``), or every frame with a face when fewer than two were."""
    from ..take import store

    detected = np.flatnonzero(take.status == store.DETECTED)
    return detected if len(detected) >= 2 else np.flatnonzero(take.face_found)


def group_from_take(
    path: str | Path, size: int, max_frames: int, batch: int = 32, notify=None
) -> FrameGroup:
    """One recording group from a preprocessed take (``core.take``): up to ``max_frames``
    evenly spaced frames of :func:`take_training_frames`, cropped as the take is, black
    outside each frame's face hull, with each frame's region masks
    (:func:`iter_take_frames`), resized to ``size``. ``notify(message)`` hears a warning
    when the take's landmarks were only estimated (the masks then follow little)."""
    from ..take import store as take_module

    take = take_module.Take.open(path)
    if not take.face_found.any():
        raise ValueError(
            f"{path}: the take has no frames with a detected face; check `fpc preprocess`"
        )
    if take.landmark_source == "estimated" and notify is not None:
        notify(
            f"warning: {path}: the take's landmarks were estimated from the face box, so its "
            "background hull and region masks follow little of the face; re-run `fpc "
            "preprocess` where MediaPipe is installed (`make venv`)"
        )
    usable = take_training_frames(take)
    frames = usable[_even_subset(len(usable), max_frames)]
    images, masks = [], {r: [] for r in R.REGIONS}
    for _, imgs, msk in iter_take_frames(take, batch, frames=frames):
        imgs, msk = _resize_frames(imgs, msk, size)
        images.append(imgs)
        for r in R.REGIONS:
            masks[r].append(msk[r])
    return FrameGroup(
        RECORDING,
        str(path),
        np.concatenate(images),
        {r: np.concatenate(m) for r, m in masks.items()},
    )
