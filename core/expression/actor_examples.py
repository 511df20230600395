"""Sec. 5.3's extra encoder examples: rendered expressions carried onto a recorded actor.

The expression encoder learns to factor identity out from the identities it is trained
on. A recorded actor is not one of them, so its keypoints come from a face the encoder
has never seen. The paper closes the gap by style-transferring the training expressions
onto the actor with the motion model: the actor "wears" each of the dataset's S
expressions, and those S images become one more identity of the encoder's training set
(same samples, same order as the rendered identities).

Here the actor's source frame is the take frame whose keypoints lie nearest the take's
median keypoints (its typical face), and the motion is FOMM's relative motion from the
dataset's most neutral render of the target identity.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .features import Features, features_from_motion_model, relative_to_median


def neutral_sample(poses: np.ndarray) -> int:
    """Index of the most neutral sample of a dataset: smallest total |weight|.

    ``poses`` (S, K) shape-key weights of the dataset's samples.
    """
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 2 or not len(poses):
        raise ValueError(f"poses must be a non-empty (S, K) array, got shape {poses.shape}")
    return int(np.abs(poses).sum(1).argmin())


def representative_frame(features: Features) -> int:
    """Frame whose keypoints (every region) lie nearest to their per-point median over
    the sequence: the actor's typical face. ``features`` region -> (kp (N, k, 2), jac)."""
    distance = None
    for kp, _jac in features.values():
        kp = np.asarray(kp, np.float64)
        d = ((kp - np.median(kp, axis=0, keepdims=True)) ** 2).sum(axis=(1, 2))
        distance = d if distance is None else distance + d
    if distance is None or not len(distance):
        raise ValueError("no keypoints to choose a representative frame from")
    return int(np.argmin(distance))


def _batches(images: np.ndarray, size: int):
    for start in range(0, len(images), size):
        yield images[start : start + size]


def actor_wearing(
    model,
    actor_images: np.ndarray,
    actor_masks: dict[str, np.ndarray],
    render_images: np.ndarray,
    render_neutral: int,
    batch: int = 16,
    progress: Callable[[str], None] | None = None,
) -> np.ndarray:
    """The actor wearing each rendered expression (Sec. 5.3): ``(N, s, s, 3)`` uint8 images
    at the model's size, image i the actor's source frame moved by render i's motion.

    Args:
        model: a loaded ``core.motion.inference.MotionModel``.
        actor_images: (T, S, S, 3) uint8 face crops of the actor (a take's frames, black
            background), ``actor_masks`` region -> (T, S, S) bool their region masks.
        render_images: (N, S', S', 3) uint8 crops of the dataset's N samples on one
            identity, ``render_neutral`` the index of its most neutral sample.
    """
    actor_images = np.asarray(actor_images)
    if actor_images.ndim != 4 or not len(actor_images):
        raise ValueError(f"actor images must be (T, S, S, 3), got shape {actor_images.shape}")
    if not 0 <= render_neutral < len(render_images):
        raise ValueError(f"neutral sample {render_neutral} outside 0..{len(render_images) - 1}")
    own = features_from_motion_model(model, _batches(actor_images, batch))
    frame = representative_frame(own)
    if progress is not None:
        progress(f"actor frame {frame} of {len(actor_images)} as the transfer source")
    from ..motion.inference import style_transfer_expressions  # torch only when used

    masks = {r: np.asarray(m)[frame] for r, m in actor_masks.items()}
    return style_transfer_expressions(
        model, actor_images[frame], render_images, render_images[render_neutral], masks, batch
    )


def wearing_features(model, worn: np.ndarray, batch: int = 16) -> Features:
    """Features of transferred images ``worn (N, s, s, 3)`` (:func:`actor_wearing`),
    relative to their median: one more encoder identity."""
    return relative_to_median(features_from_motion_model(model, _batches(worn, batch)))
