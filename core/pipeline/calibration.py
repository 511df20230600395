"""The actor's rest face, measured once, and every frame read against it (numpy only).

One implementation serves the offline capture and the live one. A :class:`Calibration`
holds what a take's frames are measured from: the head's reference shape (its pose is
removed), each half's rest face (the encoder's features and the landmark fit are taken
relative to it), the face crop, and the eyes' straight-ahead gaze and open lids.
:func:`calibrate` measures it on a sequence of face-mesh frames: the whole take offline,
a second of the actor's neutral face live. :func:`read_frames` then reads any frames,
one or a thousand, against it: frontalised 68 points, head angles, iris offsets and lid
openness; :func:`face_features` and :func:`fit_offsets` give the encoder's input and the
landmark fit's.

Units: pixels of the source frames (landmarks, reference), degrees (head angles), eye
widths (gaze), inter-ocular distances of the rest face (fit offsets).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..common.frame_arrays import as_frames
from ..common.regions import HALVES, LANDMARK_COUNT, LOWER, UPPER
from ..expression import features as ft
from ..take.face_masks import crop_box_from_landmarks, to_crop
from ..take.landmark_geometry import LandmarkGeometryError, align_to_reference, auto_rest_frames
from .errors import PipelineError
from .feature_sets import LANDMARK_CROP

# Frames whose features or fit offsets are computed at once: a long take's per-frame
# temporaries (several kB a frame) stay bounded, and the results do not depend on it.
BLOCK_FRAMES = 4096


@dataclass
class Calibration:
    """What every frame is measured from.

    ``rest_landmarks``: half -> ``(68, 2)`` frontalised px, that half's rest face (the
    lower half's also aligns every frame); ``crop_box`` ``(4,)`` px, the face crop of the
    encoder's features; ``reference`` ``(478, 3)`` px, the head's reference shape (None
    for a take without a face mesh); ``gaze_zero`` ``(2, 2)`` iris offsets of the
    straight-ahead gaze and ``rest_openness`` ``(2,)`` the open lids' gap, in eye widths
    (None without irises); ``fit_zero``: half -> ``(D,)`` the landmark fit's offsets of the
    face taken as neutral (:func:`core.pipeline.solving.fit_rest_offsets`; None: the solve
    chooses it over the take); ``rest_frames``: half -> the frame the rest face is, among
    those calibrated on."""

    rest_landmarks: dict[str, np.ndarray]
    crop_box: np.ndarray
    rest_frames: dict[str, int] = field(default_factory=dict)
    reference: np.ndarray | None = None
    gaze_zero: np.ndarray | None = None
    rest_openness: np.ndarray | None = None
    fit_zero: dict[str, np.ndarray] | None = None

    @property
    def frontal(self) -> bool:
        """The frames were read against a head reference, so their landmarks are
        frontalised (a face-mesh take; a landmark file's are not)."""
        return self.reference is not None


@dataclass
class FrameReadings:
    """Frames read against a reference head: ``landmarks`` ``(T, 68, 2)`` frontalised px
    (NaN where no face), ``head_euler`` ``(T, 3)`` degrees (yaw, pitch, roll) from the
    reference, ``iris`` ``(T, 2, 2)`` iris offsets and ``openness`` ``(T, 2)`` lid gaps in
    eye widths (:mod:`core.solve.gaze`)."""

    landmarks: np.ndarray
    head_euler: np.ndarray
    iris: np.ndarray
    openness: np.ndarray


def head_reference(mesh) -> np.ndarray:
    """The head's reference shape ``(478, 3)`` px of face-mesh frames ``(T, 478, 3)`` (an
    array or a :class:`~core.common.frame_arrays.FrameArray`): their median face in their
    median pose (:func:`core.take.head_pose.median_reference`)."""
    from ..take.head_pose import HeadPoseError, take_reference

    try:
        return take_reference(mesh)
    except HeadPoseError as exc:
        raise PipelineError(f"head pose: {exc}") from exc


def read_frames(mesh, reference: np.ndarray) -> FrameReadings:
    """:class:`FrameReadings` of face-mesh frames ``(T, 478, 3)`` px against ``reference``.
    ``mesh``: an array or a :class:`~core.common.frame_arrays.FrameArray`, read a block of
    frames at a time (each frame's pose depends on that frame alone), so the float64
    frontalised mesh (11.5 kB a frame) never exists for the whole take."""
    from ..solve import gaze
    from ..take.face_mesh import to_ibug68
    from ..take.head_pose import HeadPoseError, estimate_head_pose, frontalise

    frames = as_frames(mesh)
    count = len(frames)
    out = FrameReadings(
        landmarks=np.empty((count, LANDMARK_COUNT, 2), np.float32),
        head_euler=np.empty((count, 3), np.float32),
        iris=np.empty((count, 2, 2)),
        openness=np.empty((count, 2)),
    )
    try:
        for a, block in frames.blocks():
            b = a + len(block)
            pose = estimate_head_pose(block, reference=reference)
            front = frontalise(block, pose)
            out.head_euler[a:b] = pose.euler
            out.landmarks[a:b] = to_ibug68(front)
            out.iris[a:b] = gaze.iris_offsets(front, pose.reference)
            out.openness[a:b] = gaze.eye_openness(front)
    except HeadPoseError as exc:
        raise PipelineError(f"head pose: {exc}") from exc
    return out


def window_frames(seconds: float, fps: float) -> int:
    """Frames in a calibration window of ``seconds`` at ``fps`` (at least 3): the same
    count offline (the take's first frames) and live (the first frames with a face), so
    both choose the actor's neutral among the same frames."""
    return max(3, int(round(seconds * fps)))


def check_rest_frame(rest_frame: int | None, frame_count: int) -> None:
    """Raise :class:`PipelineError` when a user's rest frame is outside the take."""
    if rest_frame is not None and not 0 <= rest_frame < frame_count:
        raise PipelineError(
            f"--rest-frame {rest_frame} is outside the take's frames 0..{frame_count - 1}"
        )


def rest_frames(landmarks: np.ndarray, rest_frame: int | None = None) -> dict[str, int]:
    """Half -> the frame of ``landmarks (T, 68, 2)`` used as the actor's rest face:
    ``rest_frame`` for both when given, else
    :func:`core.take.landmark_geometry.auto_rest_frames` (lower: a closed mouth of median
    width; upper: open eyes at median brow height). A talking take's median face has the
    mouth half open, so the median is no rest face."""
    if rest_frame is not None:
        check_rest_frame(rest_frame, len(landmarks))
        return {h: int(rest_frame) for h in HALVES}
    try:
        return auto_rest_frames(landmarks)
    except LandmarkGeometryError as exc:
        raise PipelineError(f"cannot choose a rest frame: {exc}; give --rest-frame") from exc


def face_calibration(landmarks: np.ndarray, rest_frame: int | None = None) -> Calibration:
    """The rest faces and the crop of landmark frames ``(T, 68, 2)`` (frames without a face
    filled in first): :func:`rest_frames`, and one crop around the frames' median face
    once aligned to the lower rest face (:func:`core.expression.features.crop_landmarks`)."""
    filled, _ = ft.fill_missing(landmarks)
    rest = rest_frames(filled, rest_frame)
    aligned = np.empty(filled.shape, np.float64)
    for a in range(0, len(filled), BLOCK_FRAMES):  # each frame alone: bounded temporaries
        aligned[a : a + BLOCK_FRAMES] = align_to_reference(
            filled[a : a + BLOCK_FRAMES], filled[rest[LOWER]]
        )
    reference = np.nanmedian(aligned, axis=0)
    if not np.isfinite(reference).all():
        raise PipelineError("the rest face has no landmarks; choose another --rest-frame")
    return Calibration(
        rest_landmarks={h: filled[rest[h]].astype(np.float32) for h in HALVES},
        crop_box=crop_box_from_landmarks(reference),
        rest_frames=rest,
    )


def calibrate(
    mesh: np.ndarray, rest_frame: int | None = None, frames: int | None = None
) -> tuple[Calibration, FrameReadings]:
    """The :class:`Calibration` of face-mesh frames ``(T, 478, 3)`` px (NaN where no face;
    an array or a :class:`~core.common.frame_arrays.FrameArray`),
    and all frames read against it: the head's reference, the rest faces and crop of the
    frontalised landmarks, and the gaze's zero: the median iris offsets over frames with
    both eyes open, with the lids of the upper rest face (None where that face has no
    iris). ``frames``: measured on the first ``frames`` only (the actor's neutral second,
    as live), else on all; ``rest_frame``: that frame is the rest face of both halves."""
    if frames is not None and rest_frame is not None:
        raise PipelineError("give a rest frame or a calibration window, not both")
    window = slice(0, frames)
    mesh = as_frames(mesh)
    reference = head_reference(mesh if frames is None else mesh.read(0, frames))
    readings = read_frames(mesh, reference)
    cal = face_calibration(readings.landmarks[window], rest_frame)
    cal.reference = reference
    upper = cal.rest_frames[UPPER]
    iris, openness = readings.iris[window], readings.openness[window]
    rest_open = openness[upper]
    if np.isfinite(iris[upper]).all() and np.isfinite(rest_open).all():
        if (rest_open > 0).all():
            cal.gaze_zero = straight_ahead(iris, openness)
            cal.rest_openness = rest_open.astype(np.float64)
    return cal, readings


def straight_ahead(offsets: np.ndarray, openness: np.ndarray) -> np.ndarray:
    """``(2, 2)``: the median iris offsets over frames with both eyes open (at least 60 %
    of their median opening): the actor's straight-ahead gaze. One rest frame's reading is
    noisy, and on real takes it biased a whole clip's gaze by up to a full eyeLookDown."""
    with np.errstate(invalid="ignore"):
        open_eyes = (openness >= 0.6 * np.nanmedian(openness, axis=0)).all(axis=1)
    ok = open_eyes & np.isfinite(offsets).all(axis=(1, 2))
    return np.nanmedian(offsets[ok] if ok.any() else offsets, axis=0)


def face_features(landmarks: np.ndarray, cal: Calibration) -> dict[str, ft.Features]:
    """Half -> the encoder's features of landmark frames ``(T, 68, 2)`` (finite): each frame
    aligned to the lower rest face on the eye corners and nose, in the calibration's crop,
    relative to that half's rest face."""
    rest = np.stack([cal.rest_landmarks[h] for h in HALVES])
    frames = np.concatenate([np.asarray(landmarks, np.float32), rest])
    aligned = align_to_reference(frames, cal.rest_landmarks[LOWER])
    crop = to_crop(aligned, cal.crop_box, LANDMARK_CROP)
    feats = ft.features_from_landmarks(crop, LANDMARK_CROP)
    t = len(landmarks)
    out = {}
    for i, half in enumerate(HALVES):
        rel = ft.relative_to_rest(feats, t + i)
        out[half] = ft.select(rel, slice(0, t))
    return out


def face_codes(
    landmarks: np.ndarray, cal: Calibration, encode, block: int | None = None
) -> dict[str, np.ndarray]:
    """Half -> ``(T, c)`` codes ``encode(features, half)`` of :func:`face_features` of
    landmark frames ``(T, 68, 2)`` (finite), ``block`` frames at a time: the features (2.6
    kB a frame and half) are never held for a whole take, and each frame's depend on that
    frame alone. ``block``: default :data:`BLOCK_FRAMES`."""
    block = block or BLOCK_FRAMES
    parts: dict[str, list[np.ndarray]] = {h: [] for h in HALVES}
    for a in range(0, max(len(landmarks), 1), block):
        feats = face_features(landmarks[a : a + block], cal)
        for half in HALVES:
            parts[half].append(np.asarray(encode(feats[half], half)))
    return {h: np.concatenate(v) for h, v in parts.items()}


def fit_offsets(landmarks: np.ndarray, cal: Calibration) -> dict[str, np.ndarray]:
    """Half -> ``(T, D)`` the landmark motion of frames ``(T, 68, 2)`` from that half's rest
    face (:func:`core.solve.landmark_motion.motion_offsets`), the input of
    :mod:`core.solve.landmark_fit`; :data:`BLOCK_FRAMES` frames at a time (each frame's
    offsets depend on that frame alone), read as frontal where ``cal`` is
    (:attr:`Calibration.frontal`)."""
    from ..solve.landmark_motion import LandmarkMotionError, motion_offsets

    count = len(landmarks)
    out: dict[str, np.ndarray] = {}
    try:
        for a in range(0, max(count, 1), BLOCK_FRAMES):
            for h in HALVES:
                block = landmarks[a : a + BLOCK_FRAMES]
                part = motion_offsets(block, cal.rest_landmarks[h], cal.frontal, halves=(h,))[h]
                if h not in out:
                    out[h] = np.empty((count, part.shape[1]), part.dtype)
                out[h][a : a + len(part)] = part
    except LandmarkMotionError as exc:
        raise PipelineError(f"rest face: {exc}; give another --rest-frame") from exc
    return out
