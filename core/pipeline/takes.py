"""A take as the solve sees it, and its latent codes: a preprocessed ``.fpctake`` folder
(:class:`core.take.store.Take`) or a ``.npy`` of fixed-camera landmark pixels."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..common.fileio import FormatError
from ..common.frame_arrays import as_frames
from ..common.regions import HALVES, LANDMARK_COUNT
from ..expression import features as ft
from ..solve.blinks import blink_weights
from ..solve.dense import DenseSolveError, filter_weights
from ..solve.keypoint_motion import keypoint_offsets, keypoint_spread
from .calibration import (
    Calibration,
    FrameReadings,
    calibrate,
    check_rest_frame,
    face_calibration,
    face_codes,
    face_features,
)
from .calibration import fit_offsets as calibrated_offsets
from .errors import PipelineError
from .feature_sets import Notify, _silent, load_motion_model


@dataclass
class TakeMotion:
    """What a take's landmarks say before any encoder: the 68 points the encoder reads,
    and what is measured directly from the face mesh.

    ``landmarks`` (T, 68, 2) px: frontalised face-mesh points (head rotation, scale and
    position removed, :mod:`core.take.head_pose`) where the take has a mesh, else the
    take's own landmarks; NaN where no face. ``head_euler`` (T, 3) degrees (yaw, pitch,
    roll) relative to the take's median head, ``gaze`` ARKit eyeLook name -> (T,) weights
    in [0, 1] (:mod:`core.solve.gaze`), ``blinks`` ARKit eyeBlink name -> (T,) least
    weights of the fast lid closures (:mod:`core.solve.blinks`); all None without a mesh.
    ``calibration``: what the frames were read against (:mod:`core.pipeline.calibration`),
    None until known."""

    landmarks: np.ndarray
    head_euler: np.ndarray | None = None
    gaze: dict[str, np.ndarray] | None = None
    calibration: Calibration | None = None
    blinks: dict[str, np.ndarray] | None = None


def take_motion(
    take, rest_frame: int | None = None, calibration_frames: int | None = None
) -> TakeMotion:
    """:class:`TakeMotion` of ``take``, calibrated on the whole take or on its first
    ``calibration_frames`` (:func:`core.pipeline.calibration.calibrate`; gaze zero-phase
    filtered)."""
    mesh = getattr(take, "mesh_frames", None)  # a stored take's mesh, a block at a time
    if mesh is None:
        mesh = getattr(take, "mesh_points", None)
    if mesh is None or not as_frames(mesh).any_finite():
        if calibration_frames is not None:
            raise PipelineError(f"{take.folder}: a calibration window needs a face-mesh take")
        return TakeMotion(np.asarray(take.landmarks, np.float32))
    cal, readings = calibrate(mesh, rest_frame, calibration_frames)
    gaze = frame_gaze(readings, cal, take.fps)
    blinks = blink_weights(readings.openness, cal.rest_openness, take.fps)
    return TakeMotion(readings.landmarks, readings.head_euler, gaze, cal, blinks)


def frame_gaze(
    readings: FrameReadings, cal: Calibration, fps: float, filtered: bool = True
) -> dict[str, np.ndarray] | None:
    """ARKit eyeLook name -> ``(T,)`` weights in [0, 1] of ``readings`` against the
    calibration's straight-ahead gaze (:func:`core.solve.gaze.gaze_weights`), One-Euro
    filtered forward and back when ``filtered``; None when the rest face has no iris."""
    from ..solve import gaze

    if cal.gaze_zero is None:
        return None  # no iris at the rest frame: leave the eyes to the solve
    try:
        h, v = gaze.gaze_angles(readings.iris, cal.gaze_zero, readings.openness, cal.rest_openness)
        weights = gaze.gaze_ramps(h, v)
        if not filtered:
            return weights
        names = list(weights)
        smooth = filter_weights(np.stack([weights[k] for k in names], 1), fps)
        return {k: np.clip(smooth[:, j], 0.0, 1.0) for j, k in enumerate(names)}
    except (gaze.GazeError, DenseSolveError):
        return None


class LandmarkTake:
    """A performance given as landmark pixels ``(T, 68, 2)`` of a fixed camera (.npy)."""

    landmark_source = "file"

    def __init__(self, path: str | Path, fps: float) -> None:
        path = Path(path)
        if not path.is_file():
            raise PipelineError(f"{path}: landmarks file not found")
        try:
            with open(path, "rb") as handle:
                loaded = np.load(handle, allow_pickle=False)
        except Exception as exc:  # npy-header, size and zip errors of damaged bytes
            raise FormatError(
                f"{path}: not a readable numpy landmarks file ({type(exc).__name__}); write "
                "it again with numpy.save, (T, 68, 2) pixels"
            ) from exc
        if not isinstance(loaded, np.ndarray) or loaded.dtype.kind not in "fiu":
            raise FormatError(f"{path}: not one numeric array of (T, 68, 2) landmark pixels")
        self.landmarks = loaded.astype(np.float32)
        if np.isinf(self.landmarks).any():
            raise FormatError(f"{path}: landmarks hold infinite values; NaN marks a missing point")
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
    """A :class:`core.take.store.Take` folder, or a :class:`LandmarkTake` for a ``.npy``
    (``fps`` is used for the latter only)."""
    from ..take.store import Take

    if str(path).endswith(".npy"):
        return LandmarkTake(path, fps)
    return Take.open(path)


def _calibrated_landmarks(
    take, rest_frame: int | None, motion: TakeMotion | None, notify: Notify
) -> tuple[np.ndarray, Calibration, int]:
    """The take's landmarks (:func:`take_motion`) with frames without a face filled in,
    their calibration and the number of frames filled; warns through ``notify`` of
    estimated landmarks and a damaged video."""
    if getattr(take, "landmark_source", "") == "estimated":
        notify(
            f"warning: {take.folder}: the take's landmarks were estimated from the face "
            "box (no face mesh or 68-point model), so they follow little of the expression; "
            "re-run `fpc preprocess` where MediaPipe is installed (`make venv`), give "
            "--face-model, or use a landmark-model encoder"
        )
    video_note = (getattr(take, "meta", None) or {}).get("video_note")
    if video_note:  # a truncated or damaged video: the take is shorter than the file claims
        notify(f"note: {take.folder}: {video_note}")
    motion = motion or take_motion(take, rest_frame)
    landmarks, filled = ft.fill_missing(motion.landmarks)
    if motion.calibration is None:
        motion.calibration = face_calibration(landmarks, rest_frame)
    return landmarks, motion.calibration, filled


def take_features(
    take,
    rest_frame: int | None = None,
    motion: TakeMotion | None = None,
    notify: Notify = _silent,
) -> tuple[dict[str, ft.Features], int]:
    """Half -> landmark features of every frame relative to that half's rest frame, and the
    number of frames filled in. The landmarks (:func:`take_motion`) are aligned frame by
    frame to the rest face on the eye corners and nose, then cropped with one box. A take
    whose landmarks were only estimated gets a warning through ``notify``."""
    landmarks, cal, filled = _calibrated_landmarks(take, rest_frame, motion, notify)
    return face_features(landmarks, cal), filled


def take_landmark_codes(
    take,
    bundle,
    rest_frame: int | None = None,
    motion: TakeMotion | None = None,
    notify: Notify = _silent,
) -> tuple[dict[str, np.ndarray], int]:
    """Half -> ``(T, c)`` codes of :func:`take_features` under the landmark encoder
    ``bundle``, and the number of frames filled in; encoded a block of frames at a time
    (:func:`core.pipeline.calibration.face_codes`), so a long take's features are never
    all held."""
    landmarks, cal, filled = _calibrated_landmarks(take, rest_frame, motion, notify)
    return face_codes(landmarks, cal, bundle.encode), filled


def fit_offsets(motion: TakeMotion, rest_frame: int | None = None) -> dict[str, np.ndarray]:
    """Half -> ``(T, D)`` the take's landmark motion from that half's rest face
    (:func:`core.pipeline.calibration.fit_offsets`, frames without a face interpolated),
    the input of :mod:`core.solve.landmark_fit`."""
    landmarks, _ = ft.fill_missing(motion.landmarks)
    if motion.calibration is None:
        motion.calibration = face_calibration(landmarks, rest_frame)
    return calibrated_offsets(landmarks, motion.calibration)


def take_codes(
    take,
    bundle,
    rest_frame: int | None = None,
    notify: Notify = _silent,
    motion: TakeMotion | None = None,
    shifted: bool = True,
) -> tuple[dict[str, np.ndarray], int]:
    """Upper/lower codes ``(T, c)`` of a take under encoder ``bundle``, and the number of
    frames filled in (no face there: interpolated from the nearest frames).

    ``rest_frame``: take frame (0-based) where the actor holds a neutral face; None picks
    one per half (:func:`rest_frames`). Landmark takes are first aligned frame by frame to
    the rest face on the eye corners and nose (head roll, scale and position removed).
    Warnings go to ``notify``; ``motion``: the take's :func:`take_motion` if already known.
    A landmark-model encoder reads the take's keypoints through the shifted detector
    (Sec. 5.4, ``shifted``): the take transferred onto itself by the merged model (each
    frame's own region masks, :func:`take_motion_features`), then detected.
    """
    check_rest_frame(rest_frame, take.frame_count)
    kind = bundle.config.features
    if kind == ft.EXACT:
        return take_landmark_codes(take, bundle, rest_frame, motion, notify)
    codes, filled, _offsets = take_keypoint_codes(take, bundle, rest_frame, shifted)
    return codes, filled


def take_keypoint_codes(
    take, bundle, rest_frame: int | None = None, shifted: bool = True
) -> tuple[dict[str, np.ndarray], int, dict[str, np.ndarray]]:
    """A landmark-model encoder's view of a take: upper/lower codes ``(T, c)``, the number
    of frames filled in, and the keypoint motion the direct fit explains, half ->
    ``(T, 2 K)`` (:func:`core.solve.keypoint_motion.keypoint_offsets`). Frames without a
    face are interpolated from their neighbours; the rest is ``rest_frame`` (the nearest
    frame with a face) or the take's median face. See :func:`take_codes`."""
    check_rest_frame(rest_frame, take.frame_count)
    if isinstance(take, LandmarkTake):
        raise PipelineError(
            f"{take.folder}: a landmarks take needs an encoder trained on exact landmarks "
            "(this one uses motion-model keypoints); give a preprocessed .fpctake"
        )
    model = load_motion_model(bundle.config.motion_model)
    frames, raw = take_motion_features(take, model, shifted)
    rest = None
    if rest_frame is not None:
        rest = int(np.argmin(np.abs(frames - rest_frame)))  # nearest frame with a face
    feats = ft.relative_to_rest(raw, rest)
    regions = {h: list(bundle.config.regions[h]) for h in HALVES}
    offsets = keypoint_offsets(feats, regions, keypoint_spread(raw))
    count = take.frame_count
    codes = {h: ft.at_frames(frames, bundle.encode(feats, h), count) for h in HALVES}
    offsets = {h: ft.at_frames(frames, v, count) for h, v in offsets.items()}
    return codes, take.frame_count - len(frames), offsets


def take_motion_features(
    take, model, shifted: bool = True, batch: int = 16, streams: int | None = None
):
    """Landmark-model keypoints of every take frame with a face: ``(frames (N,), features)``.

    Frames are cropped as the take is, with each frame's background hull and region
    masks from its own landmarks (:func:`core.motion.data.iter_take_frames`). ``shifted``
    (Sec. 5.4): the frames are first transferred onto themselves from the take's first
    face frame by the merged model, so the keypoints are read in the generator's output
    domain, where the encoder's training features come from. On a CPU the batches run in
    ``streams`` parallel streams (default one per torch thread;
    :func:`core.motion.inference.map_in_streams`).
    """
    from ..motion.data import iter_take_frames
    from ..motion.inference import map_in_streams

    batches = iter_take_frames(take, batch=batch)
    first = next(batches, None)
    if first is None:
        raise PipelineError(f"{take.folder}: no frame of the take has a face")
    reference = first[1][0]

    def features(part: tuple) -> tuple[np.ndarray, ft.Features]:
        idx, images, masks = part
        pairs = [(images, masks)]
        return idx, ft.features_from_motion_model(
            model, pairs, shifted=shifted, reference=reference
        )

    if getattr(getattr(model, "device", None), "type", "cpu") != "cpu":
        streams = 1  # a GPU runs one stream
    parts = list(map_in_streams(features, itertools.chain([first], batches), streams))
    return np.concatenate([p[0] for p in parts]), ft.concatenate([p[1] for p in parts])
