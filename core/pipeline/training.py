"""Encoder training as one call: a dataset folder (and optionally a motion model and actor
takes) to a saved :class:`core.expression.encoder.EncoderBundle`, with eq. 11 on held-out
identities."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..common.outputs import check_writable
from ..common.progress import ProgressCallback
from ..expression import features as ft
from .errors import PipelineError
from .feature_sets import (
    LANDMARK_CROP,
    Notify,
    _silent,
    actor_take_features,
    dataset_features,
    load_motion_model,
)


@dataclass
class EncoderTraining:
    """What to train: dataset folder, feature kind, options (the CLI's flags, as values).

    ``jitter``: "auto" (Sec. 5.3's input jitter on for exact landmarks, off for motion
    features: measured better there, docs/motion_model.md), "on" or "off".
    """

    data: str | Path
    features: str = ft.EXACT
    motion_model: str | Path | None = None
    jitter: str = "auto"
    schedule_scale: float = 1.0
    seed: int = 0
    hold_out: int = 0
    actor_takes: list[str] = field(default_factory=list)
    actor_frames: int = 200

    def check(self) -> None:
        """Raise :class:`PipelineError` for inconsistent options, before any work."""
        if self.features not in ft.FEATURE_KINDS:
            raise PipelineError("--features must be 'exact' or 'motion MODEL.pt'")
        if (self.features == ft.MOTION) != bool(self.motion_model):
            raise PipelineError("--features must be 'exact' or 'motion MODEL.pt'")
        if not self.schedule_scale > 0:
            raise PipelineError("--schedule-scale must be positive")
        if self.jitter not in ("auto", "on", "off"):
            raise PipelineError("--jitter must be auto, on or off")
        if self.actor_takes and self.features != ft.MOTION:
            raise PipelineError(
                "--actor-takes needs motion features (--features motion MODEL.pt): the actors "
                "are carried into the dataset's expressions by the motion model"
            )


def train_encoder(
    job: EncoderTraining,
    out: str | Path,
    progress: ProgressCallback | None = None,
    should_cancel: Callable[[], bool] | None = None,
    notify: Notify = _silent,
):
    """Train the full/upper/lower encoders of ``job`` and save them to ``out`` (a resumable
    ``<out>.partial`` is kept while training; Cancelled leaves it). Returns the bundle;
    ``bundle.extra["held_out_eq11"]`` has eq. 11 per half when ``hold_out`` > 0."""
    from ..expression.matching import matching_accuracy
    from ..expression.training import Schedule, train_expression_encoders
    from ..rig.dataset import Dataset

    job.check()
    check_writable(out, f"the encoder {out}")  # before the training, not after it
    dataset = Dataset.open(job.data)
    if not dataset.is_complete():
        raise PipelineError(
            f"{job.data}: the dataset is not complete ({len(dataset.missing())} images missing); "
            "finish it with `fpc render-dataset` (it resumes)"
        )
    model = load_motion_model(job.motion_model) if job.features == ft.MOTION else None
    try:
        feats = dataset_features(dataset, job.features, model)
    except ft.FeatureError as exc:
        raise PipelineError(f"{job.data}: {exc}") from exc
    n_train = len(feats) - job.hold_out
    if n_train < 2 or job.hold_out < 0:
        raise PipelineError(
            f"{job.data}: {len(feats)} identities, --hold-out {job.hold_out} leaves "
            f"{n_train} for training; at least 2 are needed"
        )
    actors = []
    for take_path in job.actor_takes:
        try:
            actors.append(actor_take_features(dataset, model, take_path, job.actor_frames, notify))
        except ft.FeatureError as exc:
            raise PipelineError(f"{take_path}: {exc}") from exc
    jitter = job.jitter == "on" or (job.jitter == "auto" and job.features == ft.EXACT)
    schedule = Schedule(jitter=jitter, seed=job.seed)
    if job.schedule_scale != 1.0:
        schedule = schedule.scaled(job.schedule_scale)
    out = Path(out)
    notify(
        f"{n_train} identities"
        + (f" + {len(actors)} actor take(s)" if actors else "")
        + f" x {dataset.num_samples} samples, features {job.features}, "
        + f"{schedule.iterations} iterations"
        + ("" if schedule.jitter else ", no jitter")
    )
    bundle = train_expression_encoders(
        feats[:n_train] + actors,
        schedule,
        progress=progress,
        should_cancel=should_cancel,
        partial_path=out.with_name(out.name + ".partial"),
        config_extra={
            "features": job.features,
            "image_size": LANDMARK_CROP,
            "motion_model": str(Path(job.motion_model).resolve()) if model else "",
        },
    )
    bundle.extra["dataset"] = str(Path(job.data).resolve())
    bundle.extra["key_names"] = list(dataset.rig.key_names)
    bundle.extra["train_identities"] = dataset.identities[:n_train] + [
        f"actor:{Path(t).name}" for t in job.actor_takes
    ]
    if job.hold_out:
        report = {}
        for half in ("full", "upper", "lower"):
            codes = [bundle.encode(f, half) for f in feats]
            report[half] = float(
                np.mean([matching_accuracy(codes[q], codes[0]) for q in range(n_train, len(feats))])
            )
        bundle.extra["held_out_eq11"] = report
    bundle.save(out)
    return bundle
