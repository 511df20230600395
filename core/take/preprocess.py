"""A recorded take, preprocessed: face crop, landmarks and region masks per frame.

``preprocess_take(video, out)`` finds the face in the frames, fixes square crops and
region masks (Sec. 4.2-4.3) and caches them in a folder ``<name>.fpctake/``:

* ``take.json`` -- format ``"fpc-take"`` version 2: video path, fps, frame count, mode
  (``"helmet"``: the face is fixed to the camera, one crop and one set of masks for
  the whole take; ``"free"``: per-frame crops, temporally smoothed), detector,
  ``landmark_source`` ("mesh", "lbf", "dlib" or "estimated"; ``landmark_note`` says why
  when the face mesh was wanted but missing), margin, the user's overrides and a
  summary; ``video_fingerprint`` (what identifies the video when it moves) and, when the
  video decoded to fewer frames than its container claims, ``frames_claimed`` and
  ``video_note`` (:func:`.video.short_read_note`);
* ``take.npz`` -- the arrays (see :class:`Take`), written atomically, then take.json.
  Masks are stored only where they are fixed (helmet mode's one set, user polygons);
  free-mode masks are rebuilt per frame from the cached landmarks and the margin.

Reopening costs nothing (:meth:`Take.open`); the pixels are re-read from the video when
needed (:func:`iter_faces`), so a long take never sits in memory. The user's overrides
(a fixed crop box, region polygons) live in take.json; :func:`set_overrides` applies
them without re-detecting, and re-running preprocessing keeps them. A take folder of
*another* video is refused unless ``overwrite``, and then starts clean (no overrides of
the old video): :mod:`.take_folder`.

Per-frame status: ``DETECTED`` (the detector found the face in this frame),
``FILLED`` (not examined, or no face here: landmarks interpolated from the nearest
detections, at most ``max_gap`` seconds away; in helmet mode always), ``MISSING`` (no
detection near enough: the frame is skipped by :func:`iter_faces`).

Its length is the detection loop with resume, gap filling and the crop/mask layout,
which share the take's settings; reading a take is :mod:`.store`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..common import fileio, integrity
from ..common.frame_arrays import FrameArray, FrameSpool, MappedFrames, RawFrames
from ..common.memory import release_freed_memory
from ..common.outputs import check_writable
from ..common.progress import Cancelled, Progress
from ..common.regions import LANDMARK_COUNT
from ..common.smoothing import gaussian_smooth
from . import face_masks, face_mesh
from .face_choice import FaceChoiceError, crowd_note, parse_face
from .face_detect import FaceFinder, load_face_finder
from .store import (
    DETECTED,
    FILLED,
    FREE,
    HELMET,
    MASK_REGIONS,
    MISSING,
    SIZE,
    TAKE_ARRAYS_FORMAT,
    TAKE_FORMAT,
    TAKE_VERSION,
    Take,
    TakeError,
    take_dir,
)
from .take_folder import MESH_SPOOL_NAME as _MESH_SPOOL
from .take_folder import PARTIAL_NAME as _PARTIAL
from .take_folder import discard_partial, existing_overrides
from .video import VideoError, fingerprint, open_video, short_read_note

DETECTORS = ("auto", "mesh", "haar")
HELMET_SAMPLES = 48  # frames examined in helmet mode when --every is not given
_PARTIAL_FORMAT = "fpc-take-detections"
_PARTIAL_VERSION = 1
_SAVE_EVERY_S = 2.0
# The resume file holds every frame so far, so each save costs more as the take grows: it
# waits long enough that saving takes at most this share of the run. Uncompressed, since
# compressing the mesh took 6.3 s for 18,000 frames against 0.7 s (docs/benchmarks.md).
_SAVE_SHARE = 0.1
_MAX_PREALLOCATED = 1 << 20  # frames; a longer take grows its buffers
_MESH_FRAME = (face_mesh.NUM_POINTS, 3)


# ----------------------------------------------------------------------------- making


class FrameBuffer:
    """Per-frame arrays of one shape and dtype, appended one frame at a time into one
    preallocated block (grown by half when full), so a take's frames cost their bytes
    only: no Python object per frame, and :meth:`view` needs no copy."""

    def __init__(self, frame_shape: tuple[int, ...], dtype, capacity: int) -> None:
        self._data = np.empty((max(int(capacity), 16), *frame_shape), dtype)
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def _room_for(self, count: int) -> None:
        if count > len(self._data):
            size = max(count, len(self._data) * 3 // 2)
            grown = np.empty((size, *self._data.shape[1:]), self._data.dtype)
            grown[: self._count] = self._data[: self._count]
            self._data = grown

    def append(self, value) -> None:
        self._room_for(self._count + 1)
        self._data[self._count] = value
        self._count += 1

    def extend(self, values: np.ndarray) -> None:
        """Append ``values`` ``(n, *frame_shape)``, e.g. a resumed run's saved frames."""
        end = self._count + len(values)
        self._room_for(end)
        self._data[self._count : end] = values
        self._count = end

    def view(self) -> np.ndarray:
        """The frames so far, ``(count, *frame_shape)``: a view, valid until the next append."""
        return self._data[: self._count]


def save_due(since_save_s: float, save_cost_s: float) -> bool:
    """Whether the resume file is saved again, ``since_save_s`` seconds after the last
    save, which took ``save_cost_s``: every :data:`_SAVE_EVERY_S` at least, and no more
    often than keeps saving to :data:`_SAVE_SHARE` of the run."""
    return since_save_s > max(_SAVE_EVERY_S, save_cost_s / _SAVE_SHARE)


def _signature(
    video: Path, mode: str, every: int, finder: FaceFinder, models: Sequence[str], face
) -> str:
    st = video.stat() if video.is_file() else None
    key = {
        "video": str(video.resolve()),
        "size": st.st_size if st else None,
        "mtime": int(st.st_mtime) if st else None,
        "mode": mode,
        "every": every,
        "models": [str(Path(m).resolve()) for m in models],
        "detect_size": finder.detect_size,
        "detector": finder.detector_name,
        "face": str(face),
    }
    return hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()


def _detect(
    finder: FaceFinder,
    video: Path,
    fps: float | None,
    every: int,
    folder: Path,
    signature: str,
    on_update,
    should_cancel,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Run the detector on every ``every``-th frame, resuming from a partial file.

    Returns (frame count, examined (T,), detected (T,), raw landmarks (T, 68, 2), face-mesh
    points (T, 478, 3) float32 in the spool file (:class:`RawFrames`) or None when the
    detector gives no mesh, faces seen (T,)), NaN where not detected.
    """
    source = open_video(video, fps=fps)
    partial = folder / _PARTIAL
    with_mesh = finder.landmark_source == "mesh"
    # room for the frames the header claims (untouched pages cost no memory), within reason
    capacity = min(source.info.frame_count, _MAX_PREALLOCATED) + 16
    columns = {
        "examined": FrameBuffer((), bool, capacity),
        "detected": FrameBuffer((), bool, capacity),
        "landmarks": FrameBuffer((LANDMARK_COUNT, 2), np.float32, capacity),
        "boxes": FrameBuffer((4,), np.float32, capacity),
        "faces": FrameBuffer((), np.int16, capacity),
    }
    saved = _read_partial(partial) if partial.is_file() else None
    frames = len(saved["examined"]) if saved is not None else 0
    if saved is not None:
        if "faces" not in saved:  # saved before faces were counted: one where found
            saved["faces"] = saved["detected"].astype(np.int16)
        # the mesh frames are in the spool file, or (an older resume file) in the npz
        mesh_ok = not with_mesh or len(saved["mesh"]) in (0, frames)
        if str(saved["signature"]) != signature or len(saved["faces"]) != frames or not mesh_ok:
            saved, frames = None, 0
    # The face mesh (5.7 kB a frame) goes to a file as it comes, never held for the take.
    spool = None
    if with_mesh:
        in_spool = frames if saved is not None and not len(saved["mesh"]) else 0
        try:
            spool = FrameSpool(folder / _MESH_SPOOL, np.float32, _MESH_FRAME, keep=in_spool)
        except ValueError:  # fewer mesh frames than the resume file counts: start over
            saved, frames = None, 0
            spool = FrameSpool(folder / _MESH_SPOOL, np.float32, _MESH_FRAME)
        if saved is not None and len(saved["mesh"]):
            spool.extend(saved["mesh"])
    if saved is not None:
        for name, column in columns.items():
            column.extend(saved[name])
    examined, detected = columns["examined"], columns["detected"]
    resumed = len(examined)
    no_mesh = np.empty((0, *_MESH_FRAME), np.float32)

    def save() -> None:
        if spool is not None:
            spool.sync()  # the mesh frames first: the resume file never counts more
        # SIGTERM may land between one frame's appends: save the frames every column has
        count = min(len(column) for column in columns.values())
        if spool is not None:
            count = min(count, len(spool))
        arrays = {"signature": np.array(signature), "mesh": no_mesh}
        arrays.update({name: column.view()[:count] for name, column in columns.items()})
        fileio.save_npz(partial, arrays, _PARTIAL_FORMAT, _PARTIAL_VERSION, compress=False)

    progress = Progress(max(source.info.frame_count, 1), on_update, should_cancel)
    progress.done = resumed
    last_save, save_cost = time.monotonic(), 0.0
    # The detector searches near the last face first; restore it so that a resumed
    # run finds exactly what an uninterrupted one would.
    found_boxes = columns["boxes"].view()[detected.view()]
    prior = found_boxes[-1].copy() if len(found_boxes) else None
    if prior is not None:
        finder.chooser.resume(prior)  # the same actor as before the interruption
    nan = np.full((LANDMARK_COUNT, 2), np.nan, np.float32)
    nan_mesh = np.full((face_mesh.NUM_POINTS, 3), np.nan, np.float32)
    faces_found, frames_examined = int(detected.view().sum()), int(examined.view().sum())
    try:
        for index, frame in source.scan(every, skip_before=resumed):
            if index < resumed:
                continue
            found = None
            if frame is not None:
                found = finder.find(frame, prior)
            examined.append(frame is not None)
            detected.append(found is not None)
            columns["faces"].append(finder.chooser.last if frame is not None else 0)
            columns["landmarks"].append(found.landmarks if found is not None else nan)
            columns["boxes"].append(found.box if found is not None else nan[0].repeat(2))
            if spool is not None:
                spool.append(found.mesh if found is not None else nan_mesh)
            if found is not None:
                prior = found.box
                faces_found += 1
            frames_examined += frame is not None
            progress.total = max(progress.total, index + 1)
            progress.step(1, f"faces {faces_found}/{frames_examined}")
            if save_due(time.monotonic() - last_save, save_cost):
                started = time.monotonic()
                save()
                last_save = time.monotonic()
                save_cost = last_save - started
    except (Cancelled, KeyboardInterrupt):
        save()
        raise
    finally:
        if spool is not None:
            spool.close()
    mesh = spool.frames() if spool is not None else None
    if not len(examined):
        raise TakeError(f"{video}: the video has zero frames; check the file")
    return (
        len(examined),
        examined.view(),
        detected.view(),
        columns["landmarks"].view(),
        mesh,
        columns["faces"].view().astype(int),
    )


def _read_partial(partial: Path) -> dict[str, np.ndarray] | None:
    """The detections a cancelled run saved, or None when the file is damaged or of
    another version: then it is set aside (``detect.partial.npz.damaged``, with a
    :class:`~core.common.integrity.DamagedFileWarning`) and detection starts over."""
    spec = {
        "signature": ("U", ()),
        "examined": ("b", ("n",)),
        "detected": ("b", ("n",)),
        "landmarks": ("f", ("n", LANDMARK_COUNT, 2)),
        "boxes": ("f", ("n", 4)),
        "mesh": ("f", (None, face_mesh.NUM_POINTS, 3)),
    }
    try:
        saved = fileio.load_npz(partial, _PARTIAL_FORMAT, _PARTIAL_VERSION)
        fileio.check_arrays(partial, saved, spec)
    except fileio.FormatError as exc:
        integrity.set_aside(partial, f"{fileio.problem(exc)}; the saved detections are not used")
        return None
    return saved


def _fill_plan(
    detected: np.ndarray, max_gap: int | None
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Which undetected frames are filled, and from what: ``(status (T,), (frames, before,
    after, weight))``: frame ``frames[i]`` becomes ``(1 - w) * before + w * after`` of the
    detected frames ``before[i]`` and ``after[i]``; ``before == after`` where it is copied
    from one side only.

    A frame is filled when a detection lies within ``max_gap`` frames on each side
    (or on one side at the ends of the take); ``max_gap=None``: always."""
    count = len(detected)
    have = np.flatnonzero(detected)
    status = np.full(count, MISSING, np.int8)
    status[detected] = DETECTED
    frames = np.arange(count)
    after = np.searchsorted(have, frames)
    rows: list[tuple[int, int, int, float]] = []
    for t in np.flatnonzero(~detected):
        j = after[t]
        prev_t = have[j - 1] if j > 0 else None
        next_t = have[j] if j < len(have) else None
        near_prev = prev_t is not None and (max_gap is None or t - prev_t <= max_gap)
        near_next = next_t is not None and (max_gap is None or next_t - t <= max_gap)
        if prev_t is not None and next_t is not None and (near_prev and near_next):
            rows.append((t, prev_t, next_t, (t - prev_t) / (next_t - prev_t)))
        elif near_prev and next_t is None:
            rows.append((t, prev_t, prev_t, 0.0))
        elif near_next and prev_t is None:
            rows.append((t, next_t, next_t, 0.0))
        else:
            continue
        status[t] = FILLED
    columns = list(zip(*rows, strict=True)) or [(), (), (), ()]
    plan = tuple(
        np.asarray(c, dtype) for c, dtype in zip(columns, (int, int, int, float), strict=True)
    )
    return status, plan  # type: ignore[return-value]


def _filled(frame: Callable[[int], np.ndarray], before: int, after: int, weight: float):
    """One filled frame of :func:`_fill_plan`: copied, or interpolated between two."""
    if before == after:
        return frame(before)
    return (1 - weight) * frame(before) + weight * frame(after)


def _fill(
    raw: np.ndarray, detected: np.ndarray, max_gap: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate landmarks (T, 68, 2) of undetected frames from detected neighbours
    (:func:`_fill_plan`). Returns (landmarks with NaN where not filled, status (T,))."""
    status, plan = _fill_plan(detected, max_gap)
    out = raw.copy()
    for t, before, after, weight in zip(*plan, strict=True):
        out[t] = _filled(raw.__getitem__, before, after, weight)
    return out, status


def _filled_mesh(raw: RawFrames, status: np.ndarray, plan) -> FrameArray:
    """The detector's mesh frames with the plan's frames filled and NaN where MISSING, a
    block at a time (a filled frame reads only detected ones, which are never changed)."""
    targets, befores, afters, weights = plan
    # A helmet take fills most frames from two detections far apart: read each once.
    outside = functools.lru_cache(maxsize=8)(raw.frame)

    def fill_block(start: int, block: np.ndarray) -> np.ndarray:
        stop = start + len(block)
        out = block.copy()

        def frame(index: int) -> np.ndarray:
            return block[index - start] if start <= index < stop else outside(int(index))

        lo, hi = np.searchsorted(targets, [start, stop])
        for i in range(lo, hi):
            out[targets[i] - start] = _filled(frame, befores[i], afters[i], weights[i])
        out[status[start:stop] == MISSING] = np.nan
        return out

    return MappedFrames(raw, fill_block)


def _layout(
    meta: dict,
    raw: np.ndarray,
    detected: np.ndarray,
    examined: np.ndarray,
    raw_mesh: RawFrames | None = None,
) -> dict[str, np.ndarray | FrameArray]:
    """Crops, crop-px landmarks, status and packed masks from raw detections + settings.
    ``raw_mesh`` ``(T, 478, 3)`` float32 (the detector's spool) is filled like the 68
    points and becomes ``mesh_points``, read a block at a time when it is written."""
    count = len(detected)
    mode, margin, fps = meta["mode"], float(meta["margin"]), float(meta["fps"])
    overrides = meta.get("overrides") or {}
    max_gap = None
    if mode == HELMET:
        filled, status = _fill(raw, detected, max_gap)
        found = np.flatnonzero(detected)
        boxes = np.stack([face_masks.stable_crop_box(raw[t]) for t in found])
        centre = np.median((boxes[:, :2] + boxes[:, 2:]) / 2, axis=0)
        side = float(np.median(boxes[:, 2] - boxes[:, 0]))
        crops = np.repeat(face_masks.square_box(centre[0], centre[1], side)[None], count, 0)
    else:
        max_gap = max(int(round(meta.get("max_gap_s", 0.5) * fps)), 2 * int(meta.get("every", 1)))
        filled, status = _fill(raw, detected, max_gap)
        crops = np.full((count, 4), np.nan, np.float32)
        ok = np.flatnonzero(status != MISSING)
        boxes = np.stack([face_masks.stable_crop_box(filled[t]) for t in ok])
        geometry = np.column_stack([(boxes[:, :2] + boxes[:, 2:]) / 2, boxes[:, 2] - boxes[:, 0]])
        sigma = float(meta.get("smooth_s", 0.1)) * fps
        # Smooth each run of consecutive usable frames on its own (no bleeding across gaps).
        runs = np.split(np.arange(len(ok)), np.flatnonzero(np.diff(ok) > 1) + 1)
        for run in runs:
            g = gaussian_smooth(geometry[run], sigma)
            for i, (cx, cy, s) in zip(run, g, strict=True):
                crops[ok[i]] = face_masks.square_box(cx, cy, s)
    if overrides.get("crop") is not None:
        box = np.asarray(overrides["crop"], np.float32)
        crops[:] = face_masks.square_box(
            (box[0] + box[2]) / 2, (box[1] + box[3]) / 2, box[2] - box[0]
        )
    landmarks = np.full((count, LANDMARK_COUNT, 2), np.nan, np.float32)
    usable = np.flatnonzero(status != MISSING)
    for t in usable:
        landmarks[t] = face_masks.to_crop(filled[t], crops[t], SIZE)
    # Stored masks: helmet mode keeps one set, the union over the detected frames (it
    # covers the fixed face's whole range of motion); a user polygon replaces a region
    # in any mode. Free-mode masks are rebuilt per frame from landmarks (Take.masks_at).
    rows = 0 if mode == FREE else 1
    packed = {r: np.zeros((rows, SIZE * SIZE // 8), np.uint8) for r in MASK_REGIONS}
    if mode != FREE:
        union = {r: np.zeros((SIZE, SIZE), bool) for r in MASK_REGIONS}
        for t in np.flatnonzero(detected):
            for r, m in face_masks.region_masks(landmarks[t], SIZE, margin).items():
                union[r] |= m
        for r in MASK_REGIONS:
            packed[r] = np.packbits(union[r])[None]
    for r, points in (overrides.get("masks") or {}).items():
        packed[r] = np.packbits(face_masks.polygon_mask(np.asarray(points, np.float32), SIZE))[None]
    arrays = {
        "status": status,
        "detected": detected,
        "examined": examined,
        "raw_landmarks": raw.astype(np.float32),
        "crop_boxes": crops.astype(np.float32),
        "landmarks": landmarks,
    }
    arrays.update({f"mask_{r}": v for r, v in packed.items()})
    if raw_mesh is not None:  # filled like the 68 points (same status), NaN where MISSING
        arrays["mesh_points"] = _filled_mesh(raw_mesh, status, _fill_plan(detected, max_gap)[1])
    return arrays


def _summary(status: np.ndarray, detected: np.ndarray, examined: np.ndarray) -> dict:
    return {
        "examined": int(examined.sum()),
        "detected": int(detected.sum()),
        "filled": int((status == FILLED).sum()),
        "missing": int((status == MISSING).sum()),
        "missing_frames": np.flatnonzero(status == MISSING)[:200].tolist(),
    }


def _write(folder: Path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    # Arrays first: a take.json always points at a complete take.npz (whose checksum it
    # records, so that a take.json and a take.npz of different runs never pair up).
    checksum = fileio.save_npz(folder / "take.npz", arrays, TAKE_ARRAYS_FORMAT, TAKE_VERSION)
    fileio.write_json(folder / "take.json", {**meta, "arrays": checksum})


def preprocess_take(
    video: str | Path,
    out: str | Path,
    *,
    helmet: bool = False,
    face_models: Sequence[str | Path] = (),
    margin: float = face_masks.DEFAULT_MARGIN,
    every: int | None = None,
    fps: float | None = None,
    max_gap_s: float = 0.5,
    smooth_s: float = 0.1,
    on_update: Callable[[int, int, str], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
    detector: str = "auto",
    overwrite: bool = False,
    face: str | int = "largest",
) -> Take:
    """Detect, crop and mask a take; write ``out`` (a ``.fpctake`` folder); return it.

    ``detector``: "auto" (the face mesh, or the model files given; Haar with template
    landmarks only where the mesh is not installed), "mesh" or "haar".

    ``helmet``: one crop and mask set for the whole take from every ``every``-th frame
    (default: about 48 frames spread over the take); else per-frame detection on every
    ``every``-th frame (default 1) with crops smoothed over ``smooth_s`` seconds and
    gaps up to ``max_gap_s`` seconds filled. ``margin`` grows the region masks (crop
    px). Overrides already in ``out`` are kept when it is a take of the same video; a take
    of another video is refused unless ``overwrite`` (then it starts clean). Cancelling
    (``should_cancel`` or Ctrl-C / SIGTERM) keeps the detections so far; the next call
    resumes. A take folder that this call creates is removed again if it fails.
    """
    video = Path(video)
    folder = take_dir(out)
    if not (math.isfinite(margin) and 0 <= margin <= SIZE / 4):
        raise TakeError(f"margin {margin} px is out of range; use 0 to {SIZE // 4} crop pixels")
    if fps is not None and not (math.isfinite(fps) and 0 < fps <= 1000):
        raise TakeError(f"fps {fps} is out of range; give a frame rate above 0 and up to 1000")
    try:
        source = open_video(video, fps=fps)
        video_fingerprint = fingerprint(video)
    except VideoError as exc:
        raise TakeError(str(exc)) from exc
    overrides = existing_overrides(folder, video, video_fingerprint, overwrite)
    if detector not in DETECTORS:
        raise TakeError(f"detector {detector!r}: use one of {', '.join(DETECTORS)}")
    mode = HELMET if helmet else FREE
    if every is None:
        every = max(1, source.info.frame_count // HELMET_SAMPLES) if helmet else 1
    every = max(int(every), 1)
    mesh = {"auto": None, "mesh": True, "haar": False}[detector]
    try:
        face = parse_face(face)
        finder = load_face_finder(
            [str(m) for m in face_models], mesh=mesh, video_mode=every == 1, face=face
        )
    except (face_mesh.FaceMeshUnavailable, FaceChoiceError) as exc:
        raise TakeError(str(exc)) from exc
    # take.npz holds about 8 kB a frame with the face mesh, and the detector's mesh spool
    # (5.7 kB a frame) lies beside it until it is written: a full disk is met up front
    check_writable(folder, str(folder), source.info.frame_count * 14_000, folder=True)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    signature = _signature(video, mode, every, finder, [str(m) for m in face_models], face)
    started = time.monotonic()
    try:
        count, examined, detected, raw, raw_mesh, faces = _detect(
            finder, video, fps, every, folder, signature, on_update, should_cancel
        )
    except (Cancelled, KeyboardInterrupt):
        raise  # the detections so far are kept for the next run
    except BaseException:
        if created:  # no empty or half-made take folder left behind
            shutil.rmtree(folder, ignore_errors=True)
        raise
    finally:
        finder.close()
    if not detected.any():
        discard_partial(folder)
        if created:
            shutil.rmtree(folder, ignore_errors=True)
        raise TakeError(
            f"{video}: no face found in any of the {int(examined.sum())} frames examined; "
            "check that the face is frontal and visible, or give a better detector with "
            "--face-model (YuNet .onnx)"
        )
    meta = {
        "format": TAKE_FORMAT,
        "version": TAKE_VERSION,
        "video": str(video.resolve()),
        "video_relative": os.path.relpath(video.resolve(), folder.resolve()),
        "video_fingerprint": video_fingerprint,
        "fps": source.info.fps,
        "frame_count": count,
        "width": source.info.width,
        "height": source.info.height,
        "mode": mode,
        "every": every,
        "detector": finder.detector_name,
        "face_models": [str(Path(m).resolve()) for m in face_models],
        "landmark_source": finder.landmark_source,
        "landmark_note": finder.fallback_reason,
        "face": str(face),
        "faces_most": int(faces.max(initial=0)),
        "faces_crowded": int((faces > 1).sum()),
        "margin": float(margin),
        "max_gap_s": float(max_gap_s),
        "smooth_s": float(smooth_s),
        "crop_size": SIZE,
        "overrides": overrides,
    }
    if crowd_note(faces, face):
        meta["face_note"] = crowd_note(faces, face)
    note = short_read_note(source.info, count)
    if note:
        meta["frames_claimed"] = source.info.frame_count
        meta["video_note"] = note
    arrays = _layout(meta, raw, detected, examined, raw_mesh)
    meta["summary"] = _summary(arrays["status"], detected, examined)
    meta["summary"]["seconds"] = round(time.monotonic() - started, 3)
    _write(folder, meta, arrays)
    discard_partial(folder)  # the resume file and the mesh spool, now in take.npz
    del arrays, raw, raw_mesh  # the detections' buffers go before the take is read back
    release_freed_memory()
    return Take.open(folder)


MIN_CROP_PX = 16


def _checked_crop(crop: Sequence[float], width: int, height: int) -> list[float]:
    """The crop box ``[x0, y0, x1, y1]`` (video px) if it is finite, at least
    ``MIN_CROP_PX`` wide and tall and at least half inside the ``width`` x ``height``
    frame; else :class:`TakeError`."""
    box = [float(v) for v in crop]
    if len(box) != 4 or not all(math.isfinite(v) for v in box):
        raise TakeError(f"crop override {list(crop)}: give four finite numbers x0 y0 x1 y1")
    x0, y0, x1, y1 = box
    if x1 - x0 < MIN_CROP_PX or y1 - y0 < MIN_CROP_PX:
        raise TakeError(
            f"crop override {box}: give x0 y0 x1 y1 with x1 > x0 and y1 > y0, at least "
            f"{MIN_CROP_PX} px apart"
        )
    inside = max(0.0, min(x1, width) - max(x0, 0.0)) * max(0.0, min(y1, height) - max(y0, 0.0))
    if inside < 0.5 * (x1 - x0) * (y1 - y0):
        raise TakeError(
            f"crop override {box}: the box lies mostly outside the video frame "
            f"(0 0 {width} {height} px); give a box on the face in video pixels"
        )
    return box


def _checked_polygon(region: str, points: Sequence[Sequence[float]]) -> np.ndarray:
    """A region polygon ``(n, 2)`` in crop px if it has 3+ finite points inside the crop."""
    try:
        pts = np.asarray(points, np.float64)
    except (TypeError, ValueError):
        pts = np.zeros((0,))
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
        raise TakeError(f"mask override for {region}: give at least 3 x,y points in crop pixels")
    if not np.isfinite(pts).all() or pts.min() < 0 or pts.max() > SIZE:
        raise TakeError(
            f"mask override for {region}: every point must be a finite x,y in the crop "
            f"(0 to {SIZE} px)"
        )
    x, y = pts[:, 0], pts[:, 1]
    if abs(float(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))) / 2 < 1.0:
        raise TakeError(f"mask override for {region}: the points enclose no area")
    return pts.astype(np.float32)


def set_overrides(
    path: str | Path,
    crop: Sequence[float] | None = None,
    masks: dict[str, Sequence[Sequence[float]]] | None = None,
    clear_crop: bool = False,
    clear_masks: Sequence[str] = (),
    margin: float | None = None,
) -> Take:
    """Store the user's crop box (x0, y0, x1, y1 source px, made square) and/or region
    polygons ((n, 2) crop px per region) in a take, recompute its crops and masks from
    the cached detections (no video pass), and return it reopened. Everything is checked
    before anything is written: a box mostly inside the video frame, polygons of finite
    points inside the 256 px crop, known regions and a margin in range."""
    take = Take.open(path)
    meta = dict(take.meta)
    overrides = take.overrides
    for region in [*clear_masks, *(masks or {})]:
        if region not in MASK_REGIONS:
            raise TakeError(
                f"mask override: unknown region {region!r}; use one of {', '.join(MASK_REGIONS)}"
            )
    if margin is not None and not (math.isfinite(margin) and 0 <= margin <= SIZE / 4):
        raise TakeError(f"margin {margin} px is out of range; use 0 to {SIZE // 4} crop pixels")
    if clear_crop:
        overrides.pop("crop", None)
    if crop is not None:
        overrides["crop"] = _checked_crop(crop, int(meta["width"]), int(meta["height"]))
    poly = dict(overrides.get("masks") or {})
    for region in clear_masks:
        poly.pop(region, None)
    for region, points in (masks or {}).items():
        poly[region] = _checked_polygon(region, points).tolist()
    overrides["masks"] = poly
    meta["overrides"] = overrides
    if margin is not None:
        meta["margin"] = float(margin)
    arrays = _layout(meta, take.raw_landmarks, take.detected, take.examined)
    mesh = take.mesh_frames  # copied a block at a time; it does not depend on crops or masks
    if mesh is not None:
        arrays["mesh_points"] = mesh
    meta["summary"] = {**take.summary, **_summary(arrays["status"], take.detected, take.examined)}
    _write(take.folder, meta, arrays)
    return Take.open(take.folder)
