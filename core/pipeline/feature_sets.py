"""Keypoint features of whole sequences: a take's landmarks, a dataset's identities, a
motion model's keypoints of rendered images, and Sec. 5.3's actor examples."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np

from ..expression import features as ft
from .errors import PipelineError

LANDMARK_CROP = 256  # face-crop side the landmark features are expressed in

Notify = Callable[[str], None]


def _silent(_message: str) -> None:
    pass


def landmark_features(landmarks: np.ndarray, rest_frame: int | None = None) -> ft.Features:
    """Features of one fixed-camera sequence of 68 landmarks ``(N, 68, 2)`` px (any size):
    one face crop for the sequence (:func:`core.expression.features.crop_landmarks`),
    :func:`core.expression.features.features_from_landmarks`, then relative to the rest
    face: frame ``rest_frame``, or the sequence's median when None."""
    feats = ft.features_from_landmarks(ft.crop_landmarks(landmarks, LANDMARK_CROP), LANDMARK_CROP)
    return ft.relative_to_rest(feats, rest_frame)


def motion_model_file(path: str | Path) -> Path:
    """``path`` as a Path, checked to be a file (a landmark model's checkpoint)."""
    if not Path(path).is_file():
        raise PipelineError(f"{path}: motion model not found; train one with `fpc train-motion`")
    return Path(path)


def load_motion_model(path: str | Path):
    """The trained landmark model at ``path`` (:class:`core.motion.inference.MotionModel`)."""
    from ..motion.inference import MotionModel

    return MotionModel.load(motion_model_file(path))


def image_features(
    model, images: np.ndarray, landmarks: np.ndarray, batch: int = 16
) -> ft.Features:
    """Motion-model features of one fixed-camera sequence of rendered images ``(N, H, W, 3)``
    with their landmarks ``(N, 68, 2)``: :func:`sequence_keypoints`, then relative to the
    sequence's median."""
    return ft.relative_to_median(sequence_keypoints(model, images, landmarks, batch))


def sequence_keypoints(
    model,
    images: Iterable[np.ndarray],
    landmarks: np.ndarray,
    batch: int = 16,
) -> ft.Features:
    """Absolute motion-model features of one fixed-camera sequence: ``images`` (any
    iterable of ``(H, W, 3)`` uint8, read one at a time) with their ``landmarks (N, 68,
    2)`` px, cropped with one box (that of the median landmarks, as a helmet take),
    background blacked out, ``model.keypoints`` ``batch`` frames at a time."""
    from ..take.face_masks import crop_box_from_landmarks, prepare_face

    landmarks = np.asarray(landmarks, np.float32)
    if not len(landmarks):
        raise PipelineError("an empty sequence has no crop box")
    if hasattr(images, "__len__") and len(images) != len(landmarks):
        raise PipelineError(f"{len(images)} images but {len(landmarks)} landmark sets")
    box = crop_box_from_landmarks(np.median(landmarks, axis=0))

    def batches() -> Iterator[np.ndarray]:
        crops: list[np.ndarray] = []
        for i, image in enumerate(images):
            crops.append(prepare_face(image, landmarks[i], crop_box=box).image)
            if len(crops) == batch:
                yield np.stack(crops)
                crops = []
        if crops:
            yield np.stack(crops)

    return ft.features_from_motion_model(model, batches())


def dataset_features(dataset, kind: str, model=None) -> list[ft.Features]:
    """One feature set per dataset identity (same samples, in order); ``kind`` is
    ``features.EXACT`` (projected landmarks) or ``features.MOTION`` (``model``'s keypoints)."""
    lms = dataset.landmarks()
    out = []
    for i in range(len(dataset.identities)):
        if kind == ft.EXACT:
            out.append(landmark_features(lms[i]))
        else:
            images = np.stack([dataset.load_image(i, s) for s in range(dataset.num_samples)])
            out.append(image_features(model, images, lms[i]))
    return out


def actor_take_images(
    dataset,
    model,
    take_path: str | Path,
    max_frames: int = 200,
    notify: Notify = _silent,
    identity: int = 0,
) -> np.ndarray:
    """Sec. 5.3: a recorded take's actor wearing the dataset's expressions (the renders of
    its identity ``identity``, by default the target), transferred by the motion model:
    ``(S, s, s, 3)`` uint8 at the model's size, one per dataset sample. The actor's frames
    are the landmark model's view of the take (each frame's own face hull and region
    masks, as in training); ``max_frames`` evenly spaced ones are searched for the source."""
    from ..expression.actor_examples import actor_wearing, neutral_sample
    from ..motion.data import iter_take_frames
    from ..take.face_masks import prepare_sequence
    from .takes import LandmarkTake, open_take

    take = open_take(take_path, fps=0.0)
    if isinstance(take, LandmarkTake):
        raise PipelineError(f"{take_path}: --actor-takes needs a preprocessed .fpctake folder")
    found = np.flatnonzero(take.face_found)
    if not len(found):
        raise PipelineError(f"{take_path}: no frame of the take has a face; check `fpc preprocess`")
    frames = found[
        np.unique(np.linspace(0, len(found) - 1, max(1, max_frames)).round().astype(int))
    ]
    images, masks = [], []
    for _idx, imgs, msk in iter_take_frames(take, batch=32, frames=frames):
        images.append(np.asarray(imgs))
        masks.append(msk)
    actor_masks = {r: np.concatenate([m[r] for m in masks]) for r in masks[0]}
    lms = dataset.landmarks()[identity]
    renders = np.stack([dataset.load_image(identity, s) for s in range(dataset.num_samples)])
    crops, _ = prepare_sequence(renders, lms)
    name = Path(take_path).name
    return actor_wearing(
        model,
        np.concatenate(images),
        actor_masks,
        crops,
        neutral_sample(dataset.poses),
        progress=lambda msg: notify(f"{name}: {msg}"),
    )


def actor_take_features(
    dataset,
    model,
    take_path: str | Path,
    max_frames: int = 200,
    notify: Notify = _silent,
    identity: int = 0,
) -> ft.Features:
    """Encoder features of :func:`actor_take_images` (same arguments), relative to their
    median: the actor as one more encoder identity (Sec. 5.3)."""
    from ..expression.actor_examples import wearing_features

    return wearing_features(
        model, actor_take_images(dataset, model, take_path, max_frames, notify, identity)
    )
