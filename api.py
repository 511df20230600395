"""FPC's Python API: the capture workflow for scripts, in Blender or with the ``bpy`` module.

Every function works on the open Blender file (``blend=`` opens one first), takes
objects or paths, reports through ``progress(done, total, message)`` and ``notify(text)``
callbacks, stops when ``should_cancel()`` turns True (raising
:class:`core.common.progress.Cancelled`; finished work is kept and a rerun resumes) and
raises :class:`FPCError` with a message for the user when an input is wrong. The
``fpc`` command line, the panel's operators and the demo are thin adapters over it.

From the ``bpy`` module (``pip install bpy``, FPC installed)::

    from fpc import api
    result = api.capture("actor.mp4", blend="rig.blend", cache="rig_fpc")
    api.export_weights(result, "actor.csv")

Inside Blender, where the extension is ``bl_ext.<repository>.fpc``::

    import importlib
    api = importlib.import_module(api_module_name())  # or: from bl_ext.user_default.fpc import api

``docs/scripting.md`` has three complete scripts.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .core.common.memory import release_freed_memory
from .core.common.progress import Cancelled, ProgressCallback
from .core.pipeline import capture as _capture
from .core.pipeline import solving as _solving
from .core.pipeline.errors import PipelineError as FPCError
from .core.rig.poses import PoseLibrary
from .core.solve import dense as _dense
from .core.solve import export as _export
from .core.solve import keyframes as _keyframes
from .core.solve.inputs import THUMBNAIL_SIZE, SolveInputs
from .core.take.store import Take

__all__ = [
    "FPCError",
    "Cancelled",
    "CaptureResult",
    "SolveInputs",
    "Take",
    "open_blend",
    "target_rig",
    "find_landmarks",
    "preprocess",
    "rig_encoder",
    "prepare",
    "solve",
    "apply",
    "check_rotation_targets",
    "capture",
    "render_dataset",
    "train_expression",
    "train_motion",
    "keypoints",
    "export_weights",
    "read_weights",
    "action_weights",
    "proposals",
    "keyframe",
    "load_keyframes",
    "api_module_name",
]

Notify = Callable[[str], None]


def _silent(_message: str) -> None:
    pass


def api_module_name() -> str:
    """This module's import name (``fpc.api``, or ``bl_ext.<repository>.fpc.api`` inside
    Blender)."""
    return __name__


@dataclass
class CaptureResult:
    """Shape-key weights of a take, from :func:`capture`, :func:`solve` or
    :func:`read_weights`.

    ``weights``: ``(T, m)`` in ``key_names`` order, one row per take frame, shown from
    scene frame ``frame_start`` at ``fps``; ``head_euler``: ``(T, 3)`` head rotation in
    degrees (X pitch, Y yaw, Z roll) or None; ``inputs``: the solve's inputs (for
    re-solving with keyframes; None for weights read from a file or captured in the
    worker); ``action``: the new shape-key action on ``target`` once applied;
    ``timings``: seconds per step; ``notes``: what the steps said; ``eye_euler``: ``(T, 2,
    2)`` degrees, each eye's turn from the irises (right, left; yaw, pitch) or None."""

    key_names: list[str]
    weights: np.ndarray
    fps: float
    frame_start: int = 1
    head_euler: np.ndarray | None = None
    take_name: str = "take"
    inputs: SolveInputs | None = None
    take: Take | None = None
    target: object | None = None
    action: object | None = None
    notes: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    keyframes: list = field(default_factory=list)  # the keyframes the solve used
    sigma: dict[str, float] = field(default_factory=dict)  # the GP's sigma per half
    stats: dict = field(default_factory=dict)  # a live run's figures (LiveStats.as_dict)
    # a live run's weights as they were shown, causally filtered (T, m); None otherwise
    shown_weights: np.ndarray | None = None
    eye_euler: np.ndarray | None = None

    @property
    def frame_count(self) -> int:
        return int(len(self.weights))

    @classmethod
    def of_solve(cls, inputs: SolveInputs, weights: np.ndarray) -> CaptureResult:
        """The result of solving ``inputs``: its keys, timing and head rotation."""
        return cls(
            list(inputs.key_names),
            np.asarray(weights, np.float32),
            float(inputs.fps),
            int(inputs.frame_start),
            inputs.head_euler,
            inputs.take_name,
            inputs,
            eye_euler=inputs.eye_euler,
        )


def open_blend(path: str | Path | None, what: str = "the path") -> None:
    """Open ``path`` (a .blend) in Blender; None keeps the open file. FPCError names a
    missing or unreadable file and says to check ``what`` (the CLI: its option)."""
    import bpy

    from .core.common import outputs

    if path is None:
        return
    blend = Path(path)
    if not blend.is_file():
        raise FPCError(f"{blend}: .blend file not found; check {what}")
    if outputs.identify(blend) != "blend":  # Blender would keep its empty scene and go on
        raise FPCError(f"{blend}: not a .blend file ({outputs.describe(blend)}); check {what}")
    try:
        bpy.ops.wm.open_mainfile(filepath=str(blend.resolve()))
    except RuntimeError as exc:
        raise FPCError(f"{blend}: Blender could not open it ({exc})") from exc


def target_rig(rig=None):
    """The target rig object: ``rig`` (an object or its name), else the scene's target (the
    mesh with ``fpc_identity == 0``, else the first mesh with shape keys)."""
    import bpy

    from .core.rig.spec import RigError
    from .fpc_addon.render.dataset import find_target

    name = getattr(rig, "name", rig)
    try:
        return find_target(bpy.context.scene, name)
    except (RigError, ValueError) as exc:
        raise FPCError(f"{bpy.data.filepath or 'the open scene'}: {exc}") from exc


def find_landmarks(
    rig=None, *, apply: bool = True, replace: bool = False, preview: str | Path | None = None
):
    """Find the 68 landmark vertices of ``rig`` (object, name or None: the scene's target)
    on a front render read by the face mesh (its face must look along the object's -Y).
    ``apply``: mark them on the rig and every identity of the same topology (``replace``:
    also where the rig has landmarks already, else that is refused); ``preview``: write
    the render with the read points and the chosen vertices to this PNG. Returns the
    :class:`fpc.fpc_addon.render.landmark_finder.FoundLandmarks` (``.summary()``,
    ``.placement.vertices``)."""
    import bpy

    from .core.rig.spec import RigError
    from .fpc_addon.bpy_io import landmarks
    from .fpc_addon.bpy_io.rig import find_identities
    from .fpc_addon.render import landmark_finder

    target = target_rig(rig)
    marked = landmarks.marked_count(target.data)
    if apply and marked and not replace:
        raise FPCError(
            f"{target.name}: the rig has {marked} landmarks already; pass replace=True to "
            "find them anew"
        )
    try:
        found = landmark_finder.find_landmarks(target)
    except RigError as exc:
        raise FPCError(str(exc)) from exc
    if preview is not None:
        found.preview(preview)
    if apply:
        landmark_finder.apply_landmarks(
            find_identities(bpy.context.scene, target), found.placement.vertices
        )
    return found


def preprocess(
    video: str | Path,
    take: str | Path | None = None,
    *,
    helmet: bool = False,
    face: str | int = "largest",
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
    should_cancel: Callable[[], bool] | None = None,
) -> Take:
    """The take of ``video`` (a file, an image folder or a ``%d`` pattern): face-mesh
    landmarks, head pose and irises of every frame, in the take folder ``take`` (default
    ``<video name>.fpctake`` beside the video). A take of the same video made with the face
    mesh is reused; an interrupted one resumes; a take of another video is replaced only
    with ``overwrite``. ``face``: with several faces in the video, the actor (``largest``,
    ``left``, ``right`` or the N-th from the left), followed from frame to frame."""
    from .core.common import outputs
    from .core.take.preprocess import preprocess_take
    from .core.take.store import TakeError, default_take_path
    from .core.take.take_folder import is_unfinished_take, take_of_another_video

    video = Path(video)
    folder = Path(take) if take else default_take_path(video, video.resolve().parent)
    try:
        folder = outputs.check_output(folder, outputs.TAKE, resume=True, is_own=is_unfinished_take)
    except outputs.OutputError as exc:
        raise FPCError(str(exc)) from exc
    if not overwrite and take_of_another_video(folder, video):
        raise FPCError(
            f"{folder}: is a take of another video; pass overwrite=True to replace it (its "
            "crop and mask overrides are dropped) or choose another take folder"
        )
    if (folder / "take.json").is_file():
        try:
            made = Take.open(folder)
            if (
                Path(made.meta["video"]) == video.resolve()
                and made.has_mesh
                and made.mode == ("helmet" if helmet else "free")
                and made.meta.get("face", "largest") == str(face)
            ):
                return made
        except (TakeError, ValueError):
            pass  # made again below
    return preprocess_take(
        video,
        folder,
        helmet=helmet,
        on_update=progress,
        should_cancel=should_cancel,
        overwrite=overwrite,
        face=face,
    )


def rig_encoder(
    rig=None,
    cache: str | Path | None = None,
    *,
    poses: str | PoseLibrary = "builtin",
    schedule_scale: float = _capture.SCHEDULE_SCALE,
    seed: int = 0,
    progress: ProgressCallback | None = None,
    should_cancel: Callable[[], bool] | None = None,
    notify: Notify = _silent,
):
    """The expression encoder of ``rig`` (object, name or None: the scene's target) and its
    identities, from the cache folder ``cache`` (default ``<blend name>_fpc`` beside the
    saved file), trained there first when missing (about 20 s on 2 cores; resumable; where
    another process is training it already, this one waits and loads it). Returns the
    :class:`core.expression.encoder.EncoderBundle`."""
    import bpy

    from .core.common.file_lock import exclusive
    from .core.expression.encoder import EncoderBundle
    from .core.rig.poses import augment
    from .fpc_addon.bpy_io.rig import find_identities
    from .fpc_addon.render.library import project_landmarks
    from .fpc_addon.render.scene import frame_camera

    target = target_rig(rig)
    spec, library = _solved_rig(target, poses, notify)
    identities = find_identities(bpy.context.scene, target)
    framing = frame_camera(target)
    neutral = project_landmarks(identities, [[0.0] * spec.size], spec.key_names, 256, framing)
    names = [o.name for o in identities]
    key = _capture.cache_key(
        list(spec.key_names),
        names,
        neutral,
        library.weights,
        schedule_scale=schedule_scale,
        seed=seed,
    )
    path = _cache_dir(cache) / f"encoder-{key}.pt"
    if path.is_file():
        notify(f"the rig's expression encoder {path}")
        return EncoderBundle.load(path)

    def waiting() -> None:  # two captures of the same rig at once: one trains, one waits
        notify(f"waiting for another FPC process training {path.name}")

    with exclusive(path, waiting, should_cancel):
        if path.is_file():
            notify(f"the rig's expression encoder {path} (trained meanwhile)")
            return EncoderBundle.load(path)
        extra, _ = augment(library.weights, spec, _capture.TRAINING_POSES, seed=0)
        poses = [[0.0] * spec.size, *library.weights, *extra]
        landmarks = project_landmarks(identities, poses, spec.key_names, 256, framing)
        return _capture.train_landmark_encoder(
            landmarks,
            path,
            list(spec.key_names),
            names,
            schedule_scale=schedule_scale,
            seed=seed,
            progress=progress,
            should_cancel=should_cancel,
            notify=notify,
        )


def _cache_dir(cache: str | Path | None) -> Path:
    import bpy

    if cache is not None:
        return Path(cache)
    if not bpy.data.filepath:
        raise FPCError(
            "the open file is not saved, so the rig's encoder has no folder beside it: save "
            "the .blend or pass cache=FOLDER"
        )
    blend = Path(bpy.data.filepath)
    return blend.with_name(blend.stem + "_fpc")


def _library(poses, key_names: Sequence[str], notify: Notify):
    """The pose library ``poses`` names (``builtin``, an Action, a .json file) in the rig's
    key order, the keys it sets that the rig lacks noted; a library already resolved is
    returned as it is."""
    from .core.rig.poses import PoseLibraryError
    from .fpc_addon.bpy_io.poses import resolve_pose_library

    if hasattr(poses, "weights"):
        return poses
    try:
        library, unknown = resolve_pose_library(poses, list(key_names))
    except PoseLibraryError as exc:
        raise FPCError(f"pose library {poses}: {exc}") from exc
    if unknown:
        notify(f"note: the pose library sets keys the rig lacks: {', '.join(unknown)}")
    return library


def _solved_rig(target, poses, notify: Notify):
    """``(spec, library)`` over the keys of ``target`` that FPC animates: those the pose
    library ``poses`` moves (:func:`core.rig.poses.solved_keys`); the others are noted as
    left as they are, once (when ``poses`` is not yet narrowed to them)."""
    from .core.rig.poses import PoseLibraryError, solved_keys
    from .fpc_addon.bpy_io.rig import rig_spec_from_object

    spec = rig_spec_from_object(target)
    library = _library(poses, spec.key_names, notify)
    narrowed = list(library.key_names) != list(spec.key_names)
    try:
        spec, library, left = solved_keys(spec, library)
    except PoseLibraryError as exc:
        raise FPCError(f"{target.name}: {exc}") from exc
    if left and not narrowed:
        shown = ", ".join(left[:8]) + (f" and {len(left) - 8} more" if len(left) > 8 else "")
        notify(
            f"note: rig keys left as they are, never keyed (no pose of the library moves "
            f"them): {shown}"
        )
    return spec, library


def prepare(
    take: Take | str | Path,
    rig=None,
    encoder=None,
    *,
    poses: str | PoseLibrary = "builtin",
    rest_frame: int | None = None,
    gaze: bool = True,
    shifted: bool = True,
    thumbnails: str | Path | None = None,
    thumbnail_size: int = THUMBNAIL_SIZE,
    fps: float = 24.0,
    calibration_s: float | None = None,
    cache: str | Path | None = None,
    progress: ProgressCallback | None = None,
    should_cancel: Callable[[], bool] | None = None,
    notify: Notify = _silent,
) -> SolveInputs:
    """Everything the solve needs for ``take`` (a :class:`Take` or its folder) on ``rig``:
    take and library codes from ``encoder`` (an EncoderBundle, a path, or None: the rig's
    cached encoder, :func:`rig_encoder`). ``thumbnails``: a folder for the library's
    ``thumbnail_size`` px thumbnails (for picking keyframes; None renders none).
    ``cache``: the rig's cache folder (default beside the saved .blend): the rig's encoder
    and, for a landmark-model encoder, the keypoints of the rig's renders, rendered once
    per rig and model (without a saved file or ``cache``, they are rendered every time).
    ``gaze``: the eyeLook keys come from the irises; ``fps``: the rate of a ``.npy``
    landmark take (a take folder has its own); ``calibration_s``: the actor's rest face is
    measured on the take's first seconds only (they hold a neutral face there), as
    :func:`live` does; None: over the whole take. Save the result with
    ``inputs.save(folder)``."""
    import bpy

    from .core.expression.encoder import EncoderBundle
    from .core.pipeline.takes import open_take
    from .fpc_addon.render.library import solve_inputs

    if not isinstance(take, Take):
        take = open_take(take, fps)
    target = target_rig(rig)
    spec, poses = _solved_rig(target, poses, notify)
    if encoder is None:
        encoder = rig_encoder(target, cache, poses=poses, progress=progress, notify=notify)
    elif isinstance(encoder, str | Path):  # a path (a str has an .encode too)
        encoder = EncoderBundle.load(encoder)
    keypoint_cache = None
    if cache is not None or bpy.data.filepath:
        keypoint_cache = _cache_dir(cache)
    frames = _calibration_frames(calibration_s, take, rest_frame)
    inputs = solve_inputs(
        bpy.context.scene,
        target,
        spec,
        poses,
        take,
        encoder,
        rest_frame,
        Path(thumbnails) if thumbnails else None,
        thumbnail_size=thumbnail_size if thumbnails else 0,
        progress=progress,
        notify=notify,
        shifted=shifted,
        calibration_frames=frames,
        keypoint_cache=keypoint_cache,
        should_cancel=should_cancel,
    )
    if not gaze:
        inputs.direct_names, inputs.direct_weights, inputs.eye_euler = [], None, None
        if inputs.fit_rest is not None:  # the neutral's offsets, with the lids' own motion
            inputs.fit_rest = _solving.fit_rest_offsets(inputs, frames=frames)
    return inputs


def _calibration_frames(seconds: float | None, take, rest_frame: int | None) -> int | None:
    """Take frames in the first ``seconds`` (None: no window)."""
    from .core.pipeline.calibration import window_frames

    if seconds is None:
        return None
    if rest_frame is not None:
        raise FPCError("give a rest frame or calibration seconds, not both")
    if not seconds > 0:
        raise FPCError(f"calibration seconds must be positive, not {seconds}")
    frames = window_frames(seconds, take.fps)
    if frames > take.frame_count:
        raise FPCError(
            f"the calibration's {seconds:g} s are longer than the take ({take.frame_count} frames)"
        )
    return frames


def solve(
    inputs: SolveInputs | str | Path,
    keyframes: Sequence[_keyframes.Keyframe] | str | Path | None = None,
    *,
    method: str = "dense",
    neighbours: int = _dense.DEFAULT_K,
    temporal_filter: bool = True,
    sigma_upper: float = 0.0,
    sigma_lower: float = 0.0,
    smoothing: float = 0.0,
) -> CaptureResult:
    """Weights of every frame of ``inputs`` (a :class:`SolveInputs` or its folder):
    ``"dense"`` solves every frame and the user's ``keyframes`` (picks, or a keyframes
    JSON file) override it near each; ``"gp"`` interpolates the keyframes by a Gaussian
    process (Sec. 6; ``sigma_*`` 0: the paper's heuristic, ``smoothing``: a temporal sigma
    in frames). Pure numpy; nothing in Blender changes (:func:`apply` does that).
    ``keyframes`` may also be ``"auto"`` (about one a second, each with its nearest pose)
    or ``"spread"`` (latent farthest-point)."""
    if not isinstance(inputs, SolveInputs):
        inputs = SolveInputs.load(inputs)
    if keyframes in _solving.KEYFRAME_SPECS:
        keyframes = _solving.choose_keyframes(inputs, str(keyframes))
    elif isinstance(keyframes, str | Path):
        keyframes = load_keyframes(keyframes, inputs)
    picks = list(keyframes or [])
    started = time.monotonic()
    if method == "dense":
        result = _solving.solve_dense(inputs, picks, k=neighbours, temporal_filter=temporal_filter)
    elif method == "gp":
        if not picks:
            raise FPCError("the GP solve needs keyframes: pick some or use method='dense'")
        result = _solving.solve(inputs, picks, sigma_upper, sigma_lower, smoothing)
    else:
        raise FPCError(f"method must be one of {', '.join(_solving.METHODS)}, not {method!r}")
    out = CaptureResult.of_solve(inputs, result.weights)
    out.timings = {"solve_s": time.monotonic() - started}
    out.keyframes, out.sigma = picks, dict(result.sigma)
    return out


def proposals(inputs: SolveInputs, frame: int, count: int = 6) -> dict[str, list[str]]:
    """Half (``upper``, ``lower``) -> up to ``count`` library pose names for take frame
    ``frame`` (0-based), nearest in latent space first and diverse (the Keyframes
    panel's proposals, Sec. 6)."""
    if not 0 <= frame < inputs.frame_count:
        raise FPCError(f"frame {frame} is outside the take (0-{inputs.frame_count - 1})")
    found = _keyframes.take_proposals(inputs, frame, count)
    return {half: [inputs.library_names[i] for i in idx] for half, idx in found.items()}


def keyframe(inputs: SolveInputs, frame: int, picks: dict[str, str]) -> _keyframes.Keyframe:
    """A keyframe at take frame ``frame`` (0-based) with the library pose named in
    ``picks`` for each half (``{"upper": "browsUp", "lower": "smile"}``; a half left out
    is not set), for :func:`solve`."""
    if not 0 <= frame < inputs.frame_count:
        raise FPCError(f"frame {frame} is outside the take (0-{inputs.frame_count - 1})")
    chosen = {}
    for half, name in picks.items():
        if half not in inputs.take_codes:
            raise FPCError(f"{half!r} is not a half ({', '.join(inputs.take_codes)})")
        if name not in inputs.library_names:
            raise FPCError(f"{name!r} is not a pose of the library; see api.proposals()")
        index = inputs.library_names.index(name)
        chosen[half] = _keyframes.Pick(
            name, np.asarray(inputs.library_weights[index], np.float32), index
        )
    return _keyframes.Keyframe(int(frame), chosen)


def load_keyframes(path: str | Path, inputs: SolveInputs) -> list[_keyframes.Keyframe]:
    """The keyframes saved in ``path`` (Keyframes panel, ``fpc solve --save-keyframes``),
    checked against the keys of ``inputs``."""
    from .core.common.fileio import FormatError

    try:
        return _keyframes.load_keyframes(path, list(inputs.key_names))
    except (FormatError, ValueError, OSError) as exc:
        raise FPCError(f"{path}: {exc}") from exc


def apply(
    result: CaptureResult,
    rig=None,
    head_target: str | None = None,
    left_eye: str | None = None,
    right_eye: str | None = None,
):
    """Write ``result``'s weights onto ``rig`` (default: the scene's target) as a new
    shape-key action named after the take (the rig's existing actions are kept) and fit
    the scene's frame range and rate to the take; with ``head_target`` (an object, or
    ``ARMATURE:BONE``) also key the head rotation, and with ``left_eye`` / ``right_eye``
    (the character's own, likewise) each eye's turn from the irises, for eyes turned by
    bones or objects rather than eyeLook keys. Returns the action (also set on
    ``result``)."""
    import bpy

    from .core.rig.spec import RigError
    from .fpc_addon.bpy_io.scene_time import apply_solve

    target = target_rig(rig)
    check_rotation_targets(head_target, left_eye, right_eye, gaze=True)  # before any write
    rotations = _rotation_targets(result, head_target, left_eye, right_eye)
    try:
        action = apply_solve(bpy.context.scene, target, result, result.weights)
        if rotations:
            from .fpc_addon.bpy_io.head import write_rotations

            parts = {"head" if r[2] == "--head-target" else "eyes" for r in rotations}
            kinds = " and ".join(k for k in ("head", "eyes") if k in parts)
            write_rotations(rotations, result.frame_start, f"{result.take_name} {kinds}")
    except RigError as exc:
        raise FPCError(str(exc)) from exc
    result.target, result.action = target, action
    return action


def check_rotation_targets(
    head: str | None, left_eye: str | None, right_eye: str | None, gaze: bool
) -> None:
    """:class:`FPCError` for a head or eye target (``"Object"`` or ``"Armature:Bone"``)
    that is not in the file, one named twice, or eye targets without ``gaze``."""
    from .core.rig.spec import RigError
    from .fpc_addon.bpy_io.head import resolve_head_target

    if (left_eye or right_eye) and not gaze:
        raise FPCError("the eye targets turn with the gaze from the irises: leave gaze on")
    options = {
        "--head-target": head,
        "--left-eye-target": left_eye,
        "--right-eye-target": right_eye,
    }
    for option, name in options.items():
        if name:
            try:
                resolve_head_target(name, option)
            except RigError as exc:
                raise FPCError(str(exc)) from exc
    names = [name for name in options.values() if name]
    if len(set(names)) < len(names):
        raise FPCError(f"the head and eye targets must differ, not {', '.join(names)}")


def _rotation_targets(result: CaptureResult, head, left_eye, right_eye) -> list:
    """``(name, euler_deg (T, 3), option)`` for :func:`apply`'s head and eye targets."""
    targets = []
    if head and result.head_euler is not None:
        targets.append((head, result.head_euler, "--head-target"))
    eyes = {"--left-eye-target": (left_eye, 1), "--right-eye-target": (right_eye, 0)}
    if (left_eye or right_eye) and result.eye_euler is None:
        raise FPCError(
            "the eyes cannot be keyed: these weights have no gaze (no irises on the take's "
            "rest face, or gaze turned off); capture again with gaze on"
        )
    for option, (name, eye) in eyes.items():
        if name:
            turn = np.zeros((result.frame_count, 3))
            turn[:, :2] = result.eye_euler[:, eye]  # yaw, pitch; an eye does not roll
            targets.append((name, turn, option))
    return targets


def capture(
    video: str | Path,
    rig=None,
    *,
    blend: str | Path | None = None,
    take: str | Path | None = None,
    cache: str | Path | None = None,
    poses: str = "builtin",
    encoder=None,
    helmet: bool = False,
    face: str | int = "largest",
    rest_frame: int | None = None,
    calibration_s: float | None = None,
    gaze: bool = True,
    shifted: bool = True,
    neighbours: int = _dense.DEFAULT_K,
    temporal_filter: bool = True,
    schedule_scale: float = _capture.SCHEDULE_SCALE,
    seed: int = 0,
    head_target: str | None = None,
    left_eye: str | None = None,
    right_eye: str | None = None,
    apply_to_rig: bool = True,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
    should_cancel: Callable[[], bool] | None = None,
    notify: Notify = _silent,
) -> CaptureResult:
    """``video`` to shape-key animation on ``rig`` in one step: :func:`preprocess`, the
    rig's encoder (:func:`rig_encoder`, trained once per rig and cached in ``cache``), the
    dense automatic solve with gaze from the irises (:func:`solve`) and, with
    ``apply_to_rig``, a new action on the rig (:func:`apply`). ``blend``: open this .blend
    first. ``progress(done, total, message)`` hears the take's frames, then the encoder's
    iterations when it is trained; ``message`` starts with the step (``preprocess``,
    ``encoder``). ``calibration_s``: the actor's rest face from the take's first seconds,
    as :func:`live` measures it (:func:`prepare`). ``head_target``, ``left_eye`` and
    ``right_eye``: as in :func:`apply`.

    In a Python without torch, OpenCV and MediaPipe (Blender's own), the steps before
    :func:`apply` run as ``fpc capture`` in the worker Python (FPC's preferences) on the
    saved .blend, and the result comes back without ``inputs``."""

    open_blend(blend)
    target = target_rig(rig)
    check_rotation_targets(head_target, left_eye, right_eye, gaze)  # before the long steps
    timings: dict[str, float] = {}
    notes: list[str] = []

    def say(message: str) -> None:
        notes.append(message)
        notify(message)

    if not _worker_packages_here():
        argv = _capture_argv(
            video, target, take, cache, poses, encoder, helmet, face, rest_frame, gaze,
            shifted, neighbours, temporal_filter, schedule_scale, seed, overwrite, calibration_s,
        )  # fmt: skip
        result = _capture_in_worker(argv, Path(video).stem, progress, should_cancel, say)
        if apply_to_rig:
            apply(result, target, head_target, left_eye, right_eye)
        return result

    t0 = time.monotonic()
    made = preprocess(
        video,
        take,
        helmet=helmet,
        face=face,
        overwrite=overwrite,
        progress=_stage(progress, "preprocess"),
        should_cancel=should_cancel,
    )
    timings["preprocess_s"] = time.monotonic() - t0
    say(f"take {made.folder.name}: {made.describe()}")
    for note in made.notes():
        say(f"note: {note}")
    t0 = time.monotonic()
    _, library = _solved_rig(target, poses, say)  # noted once
    if encoder is None:
        encoder = rig_encoder(
            target,
            cache,
            poses=library,
            schedule_scale=schedule_scale,
            seed=seed,
            progress=_stage(progress, "encoder"),
            should_cancel=should_cancel,
            notify=say,
        )
    timings["encoder_s"] = time.monotonic() - t0
    t0 = time.monotonic()
    inputs = prepare(
        made,
        target,
        encoder,
        poses=library,
        rest_frame=rest_frame,
        calibration_s=calibration_s,
        gaze=gaze,
        shifted=shifted,
        cache=cache,
        progress=_stage(progress, "render"),
        should_cancel=should_cancel,
        notify=say,
    )
    release_freed_memory()  # the face mesh read by prepare: 5.7 kB a frame
    result = solve(inputs, method="dense", neighbours=neighbours, temporal_filter=temporal_filter)
    release_freed_memory()  # the solve's blocks, before the F-curves are written
    timings["solve_s"] = time.monotonic() - t0
    result.take, result.notes, result.timings = made, notes, timings
    result.target = target
    if apply_to_rig:
        apply(result, target, head_target, left_eye, right_eye)
    return result


def live_rig(
    rig=None,
    encoder=None,
    *,
    cache: str | Path | None = None,
    poses: str | PoseLibrary = "builtin",
    schedule_scale: float = _capture.SCHEDULE_SCALE,
    progress: ProgressCallback | None = None,
    should_cancel: Callable[[], bool] | None = None,
    notify: Notify = _silent,
):
    """What ``rig`` brings to a live solve: ``(RigExamples, encoder)``. The rig's encoder
    (:func:`rig_encoder`, trained first when it is not cached) and the dense solve's
    examples and landmark-fit basis, projected on the rig as :func:`prepare` does."""
    from .core.expression.encoder import EncoderBundle
    from .core.pipeline.live import RigExamples
    from .core.pipeline.solving import unseen_names
    from .fpc_addon.render.library import library_codes

    target = target_rig(rig)
    spec, library = _solved_rig(target, poses, notify)
    if encoder is None:
        encoder = rig_encoder(
            target, cache, poses=library, schedule_scale=schedule_scale, progress=progress,
            should_cancel=should_cancel, notify=notify,
        )  # fmt: skip
    elif isinstance(encoder, str | Path):  # a path (a str has an .encode too)
        encoder = EncoderBundle.load(encoder)
    if encoder.config.features != "exact":
        raise FPCError("live capture reads the face mesh: it needs the rig's landmark encoder")
    _, _, examples = library_codes(target, library, encoder, None, 0, rig=spec)
    codes, weights, basis = examples
    keys = list(spec.key_names)
    held = unseen_names(keys)
    return RigExamples(keys, list(spec.halves), codes, weights, basis, held), encoder


def live(
    rig=None,
    *,
    camera: int | None = None,
    video: str | Path | None = None,
    realtime: bool = True,
    width: int = 640,
    height: int = 480,
    blend: str | Path | None = None,
    encoder=None,
    cache: str | Path | None = None,
    poses: str | PoseLibrary = "builtin",
    face: str | int = "largest",
    gaze: bool = True,
    calibration_s: float = 1.0,
    temporal_filter: bool = True,
    schedule_scale: float = _capture.SCHEDULE_SCALE,
    record: str | Path | None = None,
    seconds: float | None = None,
    keep: bool = True,
    lag_free: bool = True,
    examples=None,
    on_start: Callable[[list[str], float], None] | None = None,
    on_frame: Callable | None = None,
    on_recorded: Callable[[str, int, int, int, float], None] | None = None,
    commands: Callable[[], list[str]] | None = None,
    on_stats: Callable | None = None,
    progress: ProgressCallback | None = None,
    notify: Notify = _silent,
) -> CaptureResult:
    """Capture from ``camera`` (its number) or ``video`` (a file; ``realtime``: played at
    its own rate as if it were a camera, else every frame as fast as it goes) onto ``rig``,
    frame by frame (:mod:`core.pipeline.live`). The first ``calibration_s`` seconds should
    show the actor's neutral face (they calibrate the rest face); ``record``: also save
    the raw video there; ``schedule_scale``: of the rig's encoder, when it is trained;
    ``temporal_filter``: the causal One-Euro filter (off: each frame's own solve).

    ``on_frame(frame, index)`` gets each :class:`core.pipeline.live.LiveFrame`;
    ``commands()`` the commands since its last call (``calibrate``, ``record PATH``,
    ``record-stop``, ``stop``); ``on_stats(LiveStats)`` the figures every second. Runs
    until the source ends, ``seconds`` pass or ``stop``. Returns the solved frames
    (``keep``) as a :class:`CaptureResult` with a row for every source frame from the
    first solved to the last (frames the solve dropped interpolated) at the source's rate
    (a camera's as measured), with ``stats`` and, with ``gaze``, the eyes' turn
    (``eye_euler``) for :func:`apply`'s eye targets; nothing in Blender changes
    (:func:`apply` writes an action). With ``lag_free`` (and the filter
    on) its weights are filtered forward and back over the run once it ends, as the
    offline capture's are, without the causal filter's lag
    (:func:`core.pipeline.live.lag_free_weights`); ``result.shown_weights`` holds them as
    they were shown, frame by frame. ``examples``: the rig's
    :class:`core.pipeline.live.RigExamples` with ``encoder``, as :func:`live_rig` gave them;
    ``on_start(key_names, fps)`` hears the rig's keys and the source's rate before the
    first frame; ``on_recorded(path, frames, first, last, fps)`` each finished recording
    (its source frames ``first`` to ``last``, a frame's ``recorded`` says it is in one;
    ``fps``: the rate its video was written at, a camera's as measured, which its keys
    are to be played at)."""
    from .core.pipeline.live import LiveSolver, eye_turns, lag_free_weights, on_every_frame
    from .core.pipeline.live_run import finish_recording, run_live
    from .core.take.face_mesh import FaceMeshDetector, FaceMeshUnavailable
    from .core.take.live_source import FrameGrabber, LiveSourceError
    from .core.take.video import video_exists

    if (camera is None) == (video is None):
        raise FPCError("give one source: camera=N or video=FILE")
    if video is not None and not video_exists(video):  # before the encoder's training
        raise FPCError(f"{video}: video not found")
    open_blend(blend)
    target = target_rig(rig)
    if examples is None or encoder is None:
        if camera is not None:  # before the encoder's training too
            _checked_camera(camera)
        examples, encoder = live_rig(target, encoder, cache=cache, poses=poses,
                                     schedule_scale=schedule_scale, progress=progress,
                                     notify=notify)  # fmt: skip
    try:
        detector = FaceMeshDetector(video_mode=True, face=face)
    except FaceMeshUnavailable as exc:
        raise FPCError(f"live capture needs MediaPipe's face mesh: {exc}") from exc
    detector.detect(np.zeros((height, width, 3), np.uint8))  # MediaPipe sets up its graph
    detector.reset()
    try:
        source = FrameGrabber.camera(camera, width, height, record) if video is None else (
            FrameGrabber.video(video, realtime, record)
        )  # fmt: skip
    except LiveSourceError as exc:
        detector.close()
        raise FPCError(str(exc)) from exc
    names = list(examples.key_names)
    weights, heads, raws, segments, indices, gazes, raw_gazes = [], [], [], [], [], [], []

    def take(frame, index: int) -> None:
        if keep:
            indices.append(index)
            weights.append(frame.weights)
            heads.append(frame.head_euler)
            raws.append(frame.raw)
            segments.append(frame.segment)
            gazes.append(frame.gaze)
            raw_gazes.append(frame.raw_gaze)
        if on_frame is not None:
            on_frame(frame, index)

    if on_start is not None:
        on_start(names, float(source.fps))
    try:
        solver = LiveSolver(examples, encoder, source.fps, calibration_s, gaze_keys=gaze,
                            temporal_filter=temporal_filter)  # fmt: skip
        stats = run_live(source, detector, solver, take, commands, seconds, on_stats,
                         on_note=notify, on_recorded=on_recorded)  # fmt: skip
    finally:
        detector.close()
        recorded = source.close()
    if recorded is not None:
        finish_recording(source, recorded, notify, on_recorded)
    name = Path(video).stem if video is not None else f"camera{camera}"
    fps = source.measured_fps()  # a camera's as it delivered, not as its driver claims
    shown = np.array(weights, np.float32).reshape(-1, len(names))
    out = shown
    if lag_free and temporal_filter and len(shown):
        out = lag_free_weights(shown, raws, np.array(segments), fps, names)
    head = np.array(heads, np.float32).reshape(-1, 3)
    eyes = None
    if indices:  # a row for every source frame, those the solve dropped filled in
        span = indices[0], indices[-1]
        shown, out, head = (on_every_frame(indices, v, *span) for v in (shown, out, head))
        eyes = eye_turns(indices, gazes, raw_gazes, np.array(segments), fps, span,
                         lag_free and temporal_filter)  # fmt: skip
    return CaptureResult(
        names,
        out,
        fps,
        head_euler=head,
        take_name=f"{name}_live",
        target=target,
        stats=stats.as_dict(),
        shown_weights=shown,
        eye_euler=eyes,
    )


def _checked_camera(index: int) -> None:
    """:class:`FPCError` with the fix unless camera ``index`` opens."""
    from .core.take.live_source import LiveSourceError, check_camera

    try:
        check_camera(index)
    except LiveSourceError as exc:
        raise FPCError(str(exc)) from exc


WORKER_PACKAGES = ("torch", "cv2", "mediapipe")


def _worker_packages_here() -> bool:
    """Whether this Python can run the capture itself (else the worker Python does)."""
    from .core.common.optional import available

    return all(available(name) for name in WORKER_PACKAGES)


def _capture_argv(
    video, target, take, cache, poses, encoder, helmet, face, rest_frame, gaze, shifted,
    neighbours, temporal_filter, schedule_scale, seed, overwrite, calibration_s=None,
) -> list[str]:  # fmt: skip
    """The ``fpc capture`` command of :func:`capture`'s arguments, on the saved file."""
    import bpy

    if not bpy.data.filepath:
        raise FPCError(
            "this Python has no torch/OpenCV, so the worker Python captures, and it reads the "
            "saved .blend: save the file first (bpy.ops.wm.save_as_mainfile)"
        )
    argv = ["capture", "--blend", bpy.data.filepath, "--video", str(Path(video).resolve())]
    argv += ["--target", target.name, "--poses", poses, "--seed", str(seed)]
    argv += ["--schedule-scale", repr(float(schedule_scale)), "--neighbours", str(neighbours)]
    argv += ["--face", str(face)]
    for option, value in (("--take", take), ("--cache", cache), ("--encoder", encoder)):
        if value is not None:
            argv += [option, str(Path(value).resolve())]
    if rest_frame is not None:
        argv += ["--rest-frame", str(rest_frame)]
    if calibration_s is not None:
        argv += ["--calibration", repr(float(calibration_s))]
    flags = {
        "--helmet": helmet,
        "--no-gaze": not gaze,
        "--direct-keypoints": not shifted,
        "--no-filter": not temporal_filter,
        "--overwrite": overwrite,
    }
    return argv + [flag for flag, on in flags.items() if on]


def _capture_in_worker(argv, take_name, progress, should_cancel, say) -> CaptureResult:
    """Run ``fpc capture`` ``argv`` in the worker Python to its end; its weights."""
    import tempfile

    from .fpc_addon.jobs import runner

    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="fpc-capture-") as tmp:
        weights = Path(tmp) / f"{take_name}.json"
        job = runner.Job("Capture video", [*argv, "--json", str(weights)])
        job.start()
        seen = [0]

        def relay() -> None:  # the worker's own notes (its log keeps its last 200 lines)
            for line in job.log[seen[0] :]:
                if line.startswith("capture: ") and not line.startswith("capture: cancelled"):
                    say(line[len("capture: ") :])
            seen[0] = len(job.log)

        while (code := job.poll()) is None:
            if progress is not None and job.total:
                progress(job.done, job.total, job.message)
            relay()
            if should_cancel is not None and should_cancel():
                job.cancel()
            time.sleep(job.interval)
        relay()
        if code != 0:
            if should_cancel is not None and should_cancel():
                raise Cancelled("capture cancelled; run it again to resume")
            raise FPCError(f"capture in the worker Python failed: {job.last_error()}")
        result = read_weights(weights, take_name)
    result.timings = {"worker_s": time.monotonic() - started}
    return result


def _stage(progress: ProgressCallback | None, stage: str) -> ProgressCallback | None:
    """``progress`` with ``stage`` (and ": ") before every message."""
    if progress is None:
        return None
    return lambda done, total, message: progress(
        done, total, f"{stage}: {message}" if message else stage
    )


def export_weights(result: CaptureResult, path: str | Path) -> Path:
    """Write ``result``'s weights to ``path``: ``.csv`` (one row per frame, one column per
    key) or ``.json`` (with the head rotation); written to a temp file, then renamed."""
    path = Path(path)
    r = result
    if path.suffix.lower() == ".csv":
        _export.write_weights_csv(path, r.key_names, r.weights, r.frame_start, r.fps)
    elif path.suffix.lower() == ".json":
        _export.write_weights_json(
            path, r.key_names, r.weights, r.frame_start, r.fps, r.head_euler, r.eye_euler
        )
    else:
        raise FPCError(f"{path}: weights are written as .csv or .json; change the extension")
    return path


def read_weights(path: str | Path, take_name: str | None = None) -> CaptureResult:
    """Weights written by :func:`export_weights` (``.json``), ``fpc capture --json`` or
    ``fpc solve --json``, for :func:`apply`."""
    from .core.common.fileio import FormatError

    try:
        names, frame_start, fps, weights = _export.read_weights_json(path)
        head = _export.read_head_euler(path)
        eyes = _export.read_eye_euler(path)
    except (FormatError, ValueError, OSError) as exc:
        raise FPCError(f"{path}: {exc}") from exc
    name = take_name or Path(path).stem
    return CaptureResult(names, weights, fps, frame_start, head, name, eye_euler=eyes)


def render_dataset(
    out: str | Path,
    *,
    blend: str | Path | None = None,
    samples: int = 2000,
    size: int = 256,
    engine: str = "workbench",
    seed: int = 0,
    noise: float = 0.15,
    mirror_probability: float = 0.5,
    poses: str = "builtin",
    identities: Sequence[str] | None = None,
    target: str | None = None,
    overwrite: bool = False,
    cycles_samples: int = 16,
    shard: tuple[int, int] | None = None,
    progress: ProgressCallback | None = None,
    should_cancel: Callable[[], bool] | None = None,
    notify: Notify = _silent,
) -> Path:
    """Render the training dataset (Sec. 4.3): ``samples`` poses of the pose library
    (upper/lower mixing, mirroring, ``noise``) on every identity (``identities``: names,
    default all) at ``size`` px, images and landmarks in ``out``. Resumes a partial
    dataset; ``overwrite`` replaces one made with other settings; ``shard`` ``(I, N)``
    renders only part I of N (for a farm). Returns the dataset folder."""
    import bpy

    from .core.common import outputs
    from .core.common.fileio import FormatError
    from .core.rig.dataset import DatasetError
    from .core.rig.poses import PoseLibraryError
    from .core.rig.spec import RigError
    from .fpc_addon.render.dataset import DatasetRender, DatasetSettings

    open_blend(blend)
    settings = DatasetSettings(
        out_dir=str(out),
        samples=samples,
        size=size,
        engine=engine,
        seed=seed,
        noise=noise,
        mirror_probability=mirror_probability,
        poses=poses,
        identities=list(identities) if identities else None,
        target=target,
        overwrite=overwrite,
        cycles_samples=cycles_samples,
        shard=shard,
    )
    source = bpy.data.filepath or "the open scene"
    try:
        job = DatasetRender(bpy.context.scene, settings)
    except (RigError, PoseLibraryError) as exc:
        raise FPCError(f"{source}: {exc}") from exc
    except (DatasetError, FormatError, ValueError) as exc:
        raise FPCError(str(exc)) from exc
    # About one byte a pixel for a rendered PNG face: a full disk is met before rendering.
    left = (job.total - job.done) * size * size
    try:
        outputs.check_writable(job.out_dir, f"{job.out_dir}", size_bytes=left, folder=True)
    except outputs.OutputError as exc:
        raise FPCError(str(exc)) from exc
    if job.unknown_keys:
        notify(f"note: the pose library sets keys the rig lacks: {', '.join(job.unknown_keys)}")
    part, what = "", "dataset"
    if shard is not None:
        from .core.rig.shards import sample_block

        block = sample_block(job.dataset.manifest)
        part = f" (shard {shard[0]}/{shard[1]}: samples {block.start}..{block.stop - 1})"
        what = f"shard {shard[0]}/{shard[1]}"
    notify(
        f"{len(job.objects)} identities ({', '.join(o.name for o in job.objects)}) x "
        f"{samples} samples{part}, {size} px, {engine}; {job.done} already done -> {job.out_dir}"
    )
    rendered = job.run(progress, should_cancel)
    notify(f"rendered {rendered} images; {what} complete in {job.out_dir}")
    return Path(job.out_dir)


def train_expression(
    data: str | Path,
    out: str | Path,
    *,
    features: str = "exact",
    motion_model: str | Path | None = None,
    jitter: str = "auto",
    schedule_scale: float = 1.0,
    seed: int = 0,
    hold_out: int = 0,
    actor_takes: Sequence[str | Path] = (),
    actor_frames: int = 200,
    progress: ProgressCallback | None = None,
    should_cancel: Callable[[], bool] | None = None,
    notify: Notify = _silent,
):
    """Train the full/upper/lower expression encoders (Sec. 5, eq. 5 and 9) on the rendered
    dataset ``data`` from its exact landmarks (``features="exact"``) or from the keypoints
    of ``motion_model`` (``"motion"``), saved to ``out`` (resumable through
    ``<out>.partial``); ``hold_out`` identities are kept back for eq. 11. Returns the
    :class:`core.expression.encoder.EncoderBundle`."""
    from .core.pipeline.training import EncoderTraining, train_encoder

    job = EncoderTraining(
        data=data,
        features=features,
        motion_model=motion_model,
        jitter=jitter,
        schedule_scale=schedule_scale,
        seed=seed,
        hold_out=hold_out,
        actor_takes=[str(t) for t in actor_takes],
        actor_frames=actor_frames,
    )
    return train_encoder(job, out, progress=progress, should_cancel=should_cancel, notify=notify)


def train_motion(
    out: str | Path,
    *,
    data: Sequence[str | Path] = (),
    takes: Sequence[str | Path] = (),
    preset: str = "cpu",
    regions: str = "all",
    ablation: str = "none",
    settings: dict | None = None,
    iterations: int | None = None,
    device: str = "auto",
    checkpoint_every: int = 100,
    workers: int = 0,
    amp: str = "off",
    channels_last: bool = False,
    overwrite: bool = False,
    world=None,
    progress: ProgressCallback | None = None,
    should_cancel: Callable[[], bool] | None = None,
    notify: Notify = _silent,
) -> dict:
    """Train (or resume) the motion model (Sec. 4) at ``out`` on rendered datasets
    ``data`` and actor takes ``takes``: ``preset`` ``cpu`` (64 px, minutes) or ``paper``,
    the four facial ``regions`` (or ``full``), an ``ablation`` of Table 1, ``settings``
    overriding single config fields; ``iterations`` (default: the preset's for the data).
    ``overwrite`` starts a new model instead of resuming. Returns the training summary
    (iterations, device, the last losses)."""
    from .core.common import outputs
    from .core.common.fileio import FormatError
    from .core.motion.checkpoint import MotionModelError
    from .core.motion.config import default_iterations, make_config
    from .core.motion.data import TrainingData, group_from_take, groups_from_dataset
    from .core.motion.train import check_resumable
    from .core.motion.train import train_motion as train

    if not data and not takes:
        raise FPCError("no training frames: give rendered datasets and/or actor takes")
    try:
        cfg = make_config(preset, regions, ablation, **(settings or {}))
    except (ValueError, TypeError) as exc:
        raise FPCError(str(exc)) from exc
    try:
        done = 0 if overwrite else check_resumable(cfg, out)
    except (MotionModelError, FormatError) as exc:
        raise FPCError(
            f"{exc} (or overwrite it, --overwrite or overwrite=True, to start anew)"
        ) from exc
    summary = {"iterations": done, "out": str(out)}
    if iterations and done >= iterations:
        notify(f"model {out}: already trained for {done} iterations; nothing to do")
        return summary
    groups = []
    try:
        for path in data:
            groups += groups_from_dataset(path, cfg.image_size, cfg.max_frames_per_group)
        for path in takes:
            groups.append(
                group_from_take(path, cfg.image_size, cfg.max_frames_per_group, notify=notify)
            )
        frames = TrainingData(groups, cfg.p_render, cfg.flip_probability, cfg.colour_jitter)
    except (ValueError, FormatError, FileNotFoundError) as exc:
        raise FPCError(str(exc)) from exc
    if overwrite and Path(out).exists():  # the old model goes only now, with its summary
        Path(out).unlink()
        outputs.remove_sidecars(out, outputs.MOTION_MODEL)
    iterations = iterations or default_iterations(cfg, frames.num_groups())
    if done >= iterations:
        notify(f"model {out}: already trained for {done} iterations; nothing to do")
        return summary
    size = 1 if world is None else world.size
    notify(
        f"{cfg.preset} preset, regions {', '.join(cfg.regions)}, ablation {cfg.ablation}; "
        f"{frames.num_frames('render')} rendered and {frames.num_frames('recording')} "
        f"recorded frames at {cfg.image_size} px; {iterations} iterations, batch "
        f"{cfg.batch_size} over {size} process(es)"
    )
    try:
        trainer = train(
            cfg,
            frames,
            out,
            iterations,
            on_update=progress,
            should_cancel=should_cancel,
            device=device,
            checkpoint_every=max(1, checkpoint_every),
            num_workers=workers,
            amp=amp,
            channels_last=channels_last,
            world=world,
        )
    except (MotionModelError, FormatError, FileNotFoundError, FloatingPointError) as exc:
        raise FPCError(str(exc)) from exc
    last = trainer.summary(iterations)
    last.update(iterations=trainer.iteration, device=str(trainer.device), out=str(out))
    notify(
        f"model {out}: {trainer.iteration} iterations on {trainer.device}; "
        + ", ".join(f"{k} {v:.4f}" for k, v in last["losses"].items())
    )
    return last


def action_weights(action) -> CaptureResult | None:
    """The shape-key weights an action (an object or its name) holds: every key it
    animates, evaluated at every whole frame of its frame range, at the scene's frame
    rate; None for an action without shape-key curves. Works on any action, FPC's or
    yours, in every supported Blender."""
    import bpy

    from .fpc_addon.bpy_io.fcurves import shape_key_curves

    if isinstance(action, str):
        found = bpy.data.actions.get(action)
        if found is None:
            raise FPCError(f"no action {action!r} in this file ({len(bpy.data.actions)} actions)")
        action = found
    curves = shape_key_curves(action)
    if not curves:
        return None
    first, last = (int(round(f)) for f in action.frame_range)
    frames = np.arange(first, last + 1)
    names = sorted(curves)
    weights = np.array(
        [[curves[n].evaluate(float(f)) for n in names] for f in frames], np.float32
    ).reshape(len(frames), len(names))
    render = bpy.context.scene.render
    return CaptureResult(names, weights, render.fps / render.fps_base, first, None, action.name)


KEYPOINTS_FORMAT = "fpc-motion-keypoints"
KEYPOINTS_VERSION = 1
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp")


def keypoints(
    model,
    *,
    images: str | Path | None = None,
    take: Take | str | Path | None = None,
    out: str | Path | None = None,
    shifted: bool = False,
    batch_size: int = 16,
    device: str = "auto",
    progress: ProgressCallback | None = None,
    notify: Notify = _silent,
) -> dict[str, np.ndarray]:
    """The motion model's keypoints and Jacobians (Sec. 4) of every image of the folder
    ``images``, or of every take frame with a face (its 256 px crops and masks).
    ``model``: a :class:`core.motion.inference.MotionModel` or its file. ``shifted``:
    the shifted detector (Sec. 5.4), relative to the first image or frame. Returns
    ``{region}_kp`` ``(N, K, 2)``, ``{region}_jac`` ``(N, K, 2, 2)``, ``regions``,
    ``shifted`` and ``names`` (image files) or ``frames`` (take frame indices); with
    ``out``, also written there as an npz (atomically)."""
    from .core.common.fileio import FormatError, atomic_save_npz
    from .core.common.images import read_png
    from .core.common.progress import Progress
    from .core.motion.inference import MotionModel

    if (images is None) == (take is None):
        raise FPCError("keypoints: give images (a folder) or a take, one of the two")
    if not hasattr(model, "keypoints"):
        try:
            model = MotionModel.load(model, device)
        except (FormatError, FileNotFoundError, ValueError) as exc:
            raise FPCError(str(exc)) from exc
    chunks: list[dict] = []
    extra: dict[str, np.ndarray] = {}
    if images is not None:
        folder = Path(images)
        if not folder.is_dir():
            raise FPCError(f"{folder}: image folder not found")
        files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise FPCError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in the folder")
        counter = Progress(len(files), progress)
        reference = read_png(files[0]) if shifted else None
        for start in range(0, len(files), batch_size):
            part = files[start : start + batch_size]
            loaded = [read_png(p) for p in part]  # a damaged image is named by its own error
            try:
                batch = np.stack(loaded)
            except ValueError as exc:
                raise FPCError(f"{folder}: images must all be the same size ({exc})") from exc
            chunks.append(model.keypoints(batch, shifted=shifted, reference=reference))
            counter.step(len(part))
        extra["names"] = np.array([p.name for p in files])
    else:
        from .core.motion.data import iter_take_frames
        from .core.take.store import TakeError

        if not isinstance(take, Take):
            try:
                take = Take.open(take)
            except (TakeError, FormatError, FileNotFoundError) as exc:
                raise FPCError(str(exc)) from exc
        for note in take.notes():
            notify(f"note: {note}")
        counter = Progress(int(np.count_nonzero(take.face_found)), progress)
        frames, reference = [], None
        for idx, batch, masks in iter_take_frames(take, batch_size):
            if shifted and reference is None:
                reference = batch[0]
            chunks.append(model.keypoints(batch, shifted=shifted, reference=reference, masks=masks))
            frames.append(idx)
            counter.step(len(idx))
        if not frames:
            raise FPCError(f"{take.folder}: no frames with a face; check `fpc preprocess`")
        extra["frames"] = np.concatenate(frames)
    arrays: dict[str, np.ndarray] = {
        "regions": np.array(model.regions),
        "shifted": np.array(bool(shifted)),
        **extra,
    }
    for region in model.regions:
        arrays[f"{region}_kp"] = np.concatenate([c[region][0] for c in chunks])
        arrays[f"{region}_jac"] = np.concatenate([c[region][1] for c in chunks])
    if out is not None:
        atomic_save_npz(
            out,
            format=np.array(KEYPOINTS_FORMAT),
            version=np.array(KEYPOINTS_VERSION),
            **arrays,
        )
    return arrays
