"""Capture without a render: the expression encoder trained on a rig's landmarks projected
through the camera (one shape-key evaluation per pose), cached per rig, for ``fpc capture``.

The landmark features need no images, so the encoder of a rig comes from its identities'
68 landmark vertices in Sec. 4.3's augmented poses. A rig with a single identity gets
extra, warped identities in landmark space (:func:`synthetic_identities`): eq. 5 needs an
expression seen on two faces.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..common.outputs import check_writable
from ..common.progress import ProgressCallback
from ..expression import features as ft
from .errors import PipelineError
from .feature_sets import LANDMARK_CROP, Notify, _silent, landmark_features

CAPTURE_ENCODER_VERSION = 2  # bump when the recipe below or the encoder file changes
TRAINING_POSES = 1000  # augmented poses per identity
SCHEDULE_SCALE = 0.2  # fraction of the paper's 30k/15k/15k iterations (measured in docs)
SYNTHETIC_IDENTITIES = 4  # added when the rig has a single identity


def synthetic_identities(landmarks: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """``count`` other faces wearing the same expressions: ``landmarks (N, 68, 2)`` px of one
    identity, each copy warped by one smooth map of the image plane (a random affine map
    about the face centre, up to 12 % scale and 6 % shear, plus a quadratic bulge that
    widens or narrows the jaw). Returns ``(count, N, 68, 2)`` float32."""
    lm = np.asarray(landmarks, np.float64)
    if lm.ndim != 3 or lm.shape[1:] != (68, 2):
        raise PipelineError(f"landmarks must be (N, 68, 2), got {lm.shape}")
    rng = np.random.default_rng(seed)
    centre = np.nanmedian(lm.reshape(-1, 2), axis=0)
    size = float(np.nanmax(np.ptp(lm[0], axis=0))) or 1.0
    out = np.empty((count, *lm.shape), np.float32)
    for i in range(count):
        a = np.eye(2) + np.diag(rng.uniform(-0.12, 0.12, 2))
        a[0, 1], a[1, 0] = rng.uniform(-0.06, 0.06, 2)
        bulge = rng.uniform(-0.08, 0.08)
        p = (lm - centre) / size
        q = p @ a.T
        q[..., 0] *= 1.0 + bulge * q[..., 1]  # wider or narrower towards the chin
        out[i] = (q * size + centre).astype(np.float32)
    return out


def training_features(landmarks: np.ndarray, rest_index: int = 0) -> list[ft.Features]:
    """One feature set per identity from ``landmarks (I, N, 68, 2)`` px, each relative to its
    own rest pose ``rest_index`` (the neutral), as takes are relative to the actor's."""
    lm = np.asarray(landmarks, np.float32)
    if lm.ndim != 4 or lm.shape[2:] != (68, 2):
        raise PipelineError(f"landmarks must be (I, N, 68, 2), got {lm.shape}")
    if not np.isfinite(lm).all():
        raise PipelineError(
            "some identities have no 68 landmarks (attribute fpc_landmark); assign them in the "
            "Rig panel or leave those meshes out"
        )
    return [landmark_features(lm[i], rest_frame=rest_index) for i in range(len(lm))]


def cache_key(
    key_names: list[str],
    identity_names: list[str],
    neutral_landmarks: np.ndarray,
    library_weights: np.ndarray,
    poses: int = TRAINING_POSES,
    schedule_scale: float = SCHEDULE_SCALE,
    seed: int = 0,
) -> str:
    """A short hash of everything the cached encoder depends on: the rig's keys, its
    identities and their rest landmarks (to 0.01 px), the pose library and the recipe."""
    meta = {
        "version": CAPTURE_ENCODER_VERSION,
        "keys": list(key_names),
        "identities": list(identity_names),
        "poses": int(poses),
        "schedule_scale": float(schedule_scale),
        "seed": int(seed),
    }
    return rig_cache_key(meta, neutral_landmarks, library_weights)


def rig_cache_key(meta: dict, landmarks: np.ndarray, weights: np.ndarray) -> str:
    """12 hex digits of SHA-1 over ``meta`` (JSON, sorted keys), ``landmarks`` rounded to
    0.01 px and ``weights`` to 1e-4: the name of a file cached per rig (its encoder, its
    landmark-model keypoints), which a change to any of them replaces."""
    h = hashlib.sha1()
    h.update(json.dumps(meta, sort_keys=True).encode())
    h.update(np.round(np.asarray(landmarks, np.float64), 2).tobytes())
    h.update(np.round(np.asarray(weights, np.float64), 4).tobytes())
    return h.hexdigest()[:12]


def train_landmark_encoder(
    landmarks: np.ndarray,
    out: str | Path,
    key_names: list[str],
    identity_names: list[str],
    schedule_scale: float = SCHEDULE_SCALE,
    seed: int = 0,
    progress: ProgressCallback | None = None,
    should_cancel: Callable[[], bool] | None = None,
    notify: Notify = _silent,
):
    """Train the full/upper/lower encoders on projected ``landmarks (I, N, 68, 2)`` (pose 0
    of every identity is its neutral) and save them to ``out`` (resumable through
    ``<out>.partial``). Returns the :class:`core.expression.encoder.EncoderBundle`."""
    from ..expression.training import Schedule, train_expression_encoders

    check_writable(out, f"the rig's encoder cache {out}")  # before the training
    lm = np.asarray(landmarks, np.float32)
    names = list(identity_names)
    if len(lm) < 2:
        lm = np.concatenate([lm, synthetic_identities(lm[0], SYNTHETIC_IDENTITIES, seed)])
        names += [f"warped:{names[0]}:{i}" for i in range(SYNTHETIC_IDENTITIES)]
        notify(f"one identity: {SYNTHETIC_IDENTITIES} warped copies of its landmarks join training")
    feats = training_features(lm)
    schedule = Schedule(seed=seed).scaled(schedule_scale)
    out = Path(out)
    notify(
        f"training the expression encoder: {len(lm)} identities x {lm.shape[1]} poses, "
        f"{schedule.iterations} iterations (once per rig; cached as {out.name})"
    )
    bundle = train_expression_encoders(
        feats,
        schedule,
        progress=progress,
        should_cancel=should_cancel,
        partial_path=out.with_name(out.name + ".partial"),
        config_extra={"features": ft.EXACT, "image_size": LANDMARK_CROP, "motion_model": ""},
    )
    bundle.extra["key_names"] = list(key_names)
    bundle.extra["train_identities"] = names
    bundle.extra["capture_encoder_version"] = CAPTURE_ENCODER_VERSION
    out.parent.mkdir(parents=True, exist_ok=True)
    bundle.save(out)
    return bundle
