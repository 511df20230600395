"""A take as the solve sees it, and its latent codes: a preprocessed ``.fpctake`` folder
(:class:`core.take.preprocess.Take`) or a ``.npy`` of fixed-camera landmark pixels."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..common.regions import HALVES, LANDMARK_COUNT, LOWER
from ..expression import features as ft
from ..take.landmark_geometry import LandmarkGeometryError, align_to_reference, auto_rest_frames
from .errors import PipelineError
from .feature_sets import LANDMARK_CROP, Notify, _silent, load_motion_model


class LandmarkTake:
    """A performance given as landmark pixels ``(T, 68, 2)`` of a fixed camera (.npy)."""

    landmark_source = "file"

    def __init__(self, path: str | Path, fps: float) -> None:
        path = Path(path)
        if not path.is_file():
            raise PipelineError(f"{path}: landmarks file not found")
        try:
            self.landmarks = np.load(path, allow_pickle=False).astype(np.float32)
        except ValueError as exc:
            raise PipelineError(f"{path}: not a numpy landmarks file ({exc})") from exc
        if self.landmarks.ndim != 3 or self.landmarks.shape[1:] != (LANDMARK_COUNT, 2):
            raise PipelineError(
                f"{path}: landmarks have shape {self.landmarks.shape}; expected (T, 68, 2) pixels"
            )
        if not fps > 0:
            raise PipelineError(f"--fps must be positive, not {fps}")
        self.folder = path
        self.fps = float(fps)
        self.frame_count = len(self.landmarks)


def open_take(path: str | Path, fps: float):
    """A :class:`core.take.preprocess.Take` folder, or a :class:`LandmarkTake` for a ``.npy``
    (``fps`` is used for the latter only)."""
    from ..take.preprocess import Take

    if str(path).endswith(".npy"):
        return LandmarkTake(path, fps)
    return Take.open(path)


def rest_frames(landmarks: np.ndarray, rest_frame: int | None = None) -> dict[str, int]:
    """Half -> the take frame used as the actor's rest face: ``rest_frame`` for both when
    given, else :func:`core.take.landmark_geometry.auto_rest_frames` (lower: a closed mouth
    of median width; upper: open eyes at median brow height). A talking take's median face
    has the mouth half open, so the median is no rest face."""
    if rest_frame is not None:
        return {h: int(rest_frame) for h in HALVES}
    try:
        return auto_rest_frames(landmarks)
    except LandmarkGeometryError as exc:
        raise PipelineError(f"cannot choose a rest frame: {exc}; give --rest-frame") from exc


def take_codes(
    take, bundle, rest_frame: int | None = None, notify: Notify = _silent
) -> tuple[dict[str, np.ndarray], int]:
    """Upper/lower codes ``(T, c)`` of a take under encoder ``bundle``, and the number of
    frames filled in (no face there: interpolated from the nearest frames).

    ``rest_frame``: take frame (0-based) where the actor holds a neutral face; None picks
    one per half (:func:`rest_frames`). Landmark takes are first aligned frame by frame to
    the rest face on the eye corners and nose (head roll, scale and position removed).
    Warnings go to ``notify``.
    """
    if rest_frame is not None and not 0 <= rest_frame < take.frame_count:
        raise PipelineError(
            f"--rest-frame {rest_frame} is outside the take's frames 0..{take.frame_count - 1}"
        )
    kind = bundle.config.features
    if isinstance(take, LandmarkTake) and kind != ft.EXACT:
        raise PipelineError(
            f"{take.folder}: a landmarks take needs an encoder trained on exact landmarks "
            "(this one uses motion-model keypoints); give a preprocessed .fpctake"
        )
    if kind == ft.EXACT:
        if getattr(take, "landmark_source", "") == "estimated":
            notify(
                f"warning: {take.folder}: the take's landmarks were estimated from the face "
                "box (no 68-point model), so they follow little of the expression; preprocess "
                "with --face-model (LBF or dlib 68 points) or use a landmark-model encoder"
            )
        landmarks, filled = ft.fill_missing(take.landmarks)
        rest = rest_frames(landmarks, rest_frame)
        aligned = align_to_reference(landmarks, landmarks[rest[LOWER]])
        crop = ft.crop_landmarks(aligned, LANDMARK_CROP)
        feats = ft.features_from_landmarks(crop, LANDMARK_CROP)
        codes = {h: bundle.encode(ft.relative_to_rest(feats, rest[h]), h) for h in HALVES}
        return codes, filled
    from ..take.preprocess import iter_faces

    model = load_motion_model(bundle.config.motion_model)
    frames, parts = [], []
    for idx, images, _masks in iter_faces(take, batch=16):
        frames.append(idx)
        parts.append(ft.features_from_motion_model(model, [images]))
    if not parts:
        raise PipelineError(f"{take.folder}: no frame of the take has a face")
    frames = np.concatenate(frames)
    rest = None
    if rest_frame is not None:
        rest = int(np.argmin(np.abs(frames - rest_frame)))  # nearest frame with a face
    feats = ft.relative_to_rest(ft.concatenate(parts), rest)
    codes = {}
    t = np.arange(take.frame_count)
    for half in HALVES:
        c = bundle.encode(feats, half)
        codes[half] = np.stack([np.interp(t, frames, c[:, j]) for j in range(c.shape[1])], 1)
    return codes, take.frame_count - len(frames)
