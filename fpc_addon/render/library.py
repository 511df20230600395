"""The pose library on the target rig, for the solve: landmarks projected through the
renderer's camera (no render), thumbnails, library codes, and the solve inputs of a take.
The Blender half of :mod:`core.pipeline`; the CLI, the operators' worker and the demo call it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import bpy
import numpy as np

from ...core.common.progress import Progress, ProgressCallback
from ...core.common.regions import HALVES, LANDMARK_COUNT
from ...core.expression import features as ft
from ...core.pipeline.errors import PipelineError
from ...core.pipeline.feature_sets import landmark_features
from ...core.pipeline.solving import fit_rest_offsets, unseen_names
from ...core.pipeline.takes import (
    fit_offsets,
    take_keypoint_codes,
    take_landmark_codes,
    take_motion,
)
from ...core.rig.poses import augment, single_key_poses
from ...core.solve import landmark_motion
from ...core.solve.gaze import eye_euler, weights_for_rig
from ...core.solve.inputs import THUMBNAIL_SIZE, SolveInputs, key_columns
from .framing import framings_for, project_points
from .landmark_positions import landmark_world_positions
from .motion_library import rig_keypoints, solve_parts
from .scene import SceneRenderer, render_poses

DENSE_EXAMPLES = 1000  # augmented poses encoded for the dense solve (projection only)


def project_landmarks(
    objects, weights: np.ndarray, key_names: list[str], size: int = 256, framing=None
) -> np.ndarray:
    """``(len(objects), T, 68, 2)`` landmark pixels of every pose on every object, projected
    through the renderer's framing without rendering (NaN for rigs without landmarks).

    ``framing``: None frames every object on its own (as the dataset renders them), one
    :class:`CameraFraming` is shared (placed relative to each object), or one per object.
    Shape keys are evaluated in numpy at the 68 landmark vertices (a few microseconds a
    pose); an object whose geometry also depends on modifiers is posed and evaluated by
    Blender instead (the same numbers, a thousand times slower)."""
    objects = list(objects)
    framings = framings_for(objects, framing)
    weights = np.atleast_2d(np.asarray(weights, np.float32))
    world = landmark_world_positions(objects, weights, key_names)
    out = np.full((len(objects), len(weights), LANDMARK_COUNT, 2), np.nan, np.float32)
    for i, obj in enumerate(objects):
        if np.isfinite(world[i]).all():
            out[i] = project_points(world[i], framings[i], obj, size)[0]
    return out


def _project_evaluated(objects, weights, key_names, size, framing) -> np.ndarray:
    """:func:`project_landmarks` through the renderer: every pose set on the objects and
    evaluated by Blender (modifiers applied); the reference the numpy path is tested on."""
    from ..bpy_io.rig import set_pose

    out = np.full((len(objects), len(weights), LANDMARK_COUNT, 2), np.nan, np.float32)
    with SceneRenderer(objects, framing, size) as renderer:
        for i, obj in enumerate(objects):
            renderer.show(i)
            for t, w in enumerate(weights):
                set_pose(obj, w, list(key_names))
                bpy.context.view_layer.update()
                out[i, t] = renderer.project_landmarks(i)
    return out


def key_basis(
    target, rig, key_names: list[str], framing=None, frontal: bool = True
) -> dict[str, np.ndarray]:
    """Half -> ``(m, D)``: each key's landmark motion at weight 1 on ``target`` from its
    neutral (projected, no render; :func:`core.solve.landmark_motion.key_basis`); rows of
    the other half's keys are zero. ``frontal``: measured as a face-mesh take's motion
    is (False: as a landmark file's)."""
    lms = project_landmarks([target], single_key_poses(len(key_names)), key_names, 256, framing)[0]
    return landmark_motion.key_basis(lms, list(rig.halves), frontal)


def library_codes(
    target,
    library,
    bundle,
    cache_dir: Path | None,
    thumbnail_size: int = THUMBNAIL_SIZE,
    progress: ProgressCallback | None = None,
    rig=None,
    examples: int | None = None,
    keypoint_cache: Path | None = None,
    notify: Callable[[str], None] = lambda _m: None,
    should_cancel: Callable[[], bool] | None = None,
    frontal: bool = True,
):
    """Codes of every library pose on ``target``: half -> ``(M, c)``, thumbnail paths
    relative to ``cache_dir`` (rendered small with Workbench; existing ones are reused),
    and the dense solve's examples ``(half -> (1 + M + examples, c), weights, fit basis)``
    or None: with ``rig`` (its halves and mirror pairs), ``examples`` (default
    :data:`DENSE_EXAMPLES`) Sec. 4.3 augmented poses of the library and each key alone,
    on ``target`` too. Exact landmarks are projected (no render). A landmark-model
    encoder reads renders instead (:func:`.motion_library.rig_keypoints`, kept in
    ``keypoint_cache``; ``progress`` hears each render). ``frontal``: the fit basis is
    measured as the take's motion is (:func:`key_basis`)."""
    key_names = list(library.key_names)
    examples = DENSE_EXAMPLES if examples is None else examples
    thumbs: list[str] = []
    landmarks = None
    if cache_dir is not None and thumbnail_size > 0:
        landmarks = render_poses(
            [target],
            library.weights,
            key_names,
            Path(cache_dir) / "thumbnails",
            size=thumbnail_size,
            progress=Progress(len(library), progress),
            name_pattern="{:05d}.png",
            skip_existing=True,
        )[0]
        thumbs = [f"thumbnails/{j:05d}.png" for j in range(len(library))]
    if bundle.config.features == ft.EXACT:
        # Projected at 256 px (the thumbnails' landmarks are at their own size), after an
        # explicit neutral: every pose is relative to the target's rest face, as a take is
        # relative to the actor's.
        extra = np.zeros((0, len(key_names)), np.float32)
        if examples > 0 and rig is not None:
            extra = augment(library.weights, rig, examples, seed=0)[0]
        poses = np.vstack([np.zeros((1, len(key_names)), np.float32), library.weights, extra])
        landmarks = project_landmarks([target], poses, key_names)[0]
        if not np.isfinite(landmarks).all():
            raise PipelineError(
                f"{target.name}: the target rig has no 68 landmarks (attribute fpc_landmark); "
                "assign them in the Rig panel"
            )
        feats = landmark_features(landmarks, rest_frame=0)
        codes = {h: bundle.encode(feats, h) for h in HALVES}
        lib_codes = {h: c[1 : 1 + len(library)] for h, c in codes.items()}
        if rig is None:
            return lib_codes, thumbs, None
        basis = key_basis(target, rig, key_names, frontal=frontal)
        return lib_codes, thumbs, (codes, poses, basis)
    # A landmark model reads renders: each key alone, the library and, with ``rig``, the
    # examples, rendered once per rig and model (cached in ``keypoint_cache``).
    found = rig_keypoints(
        target,
        rig,
        library,
        bundle.config.motion_model,
        keypoint_cache,
        examples,
        progress,
        notify,
        should_cancel,
    )
    lib_codes, parts = solve_parts(found, bundle, None if rig is None else list(rig.halves))
    return lib_codes, thumbs, parts


def solve_inputs(
    scene,
    target,
    rig,
    library,
    take,
    bundle,
    rest_frame: int | None = None,
    cache_dir: Path | None = None,
    thumbnail_size: int = THUMBNAIL_SIZE,
    progress: ProgressCallback | None = None,
    notify: Callable[[str], None] = lambda _m: None,
    shifted: bool = True,
    calibration_frames: int | None = None,
    keypoint_cache: Path | None = None,
    should_cancel: Callable[[], bool] | None = None,
) -> SolveInputs:
    """Everything the solve needs for ``take`` on ``target`` (rig spec ``rig``, pose
    ``library``, encoder ``bundle``): take codes, library codes and thumbnails, the dense
    solve's examples and fit, the head pose and the gaze; a landmark take's inputs hold
    the keys landmarks do not see at 0 (:data:`core.pipeline.solving.UNSEEN_KEYS`).
    ``shifted``: a landmark-model encoder reads the take through the shifted detector
    (Sec. 5.4; :func:`core.pipeline.takes.take_codes`), and the rig's renders through
    the model once per rig and model, kept in ``keypoint_cache``
    (:mod:`.motion_library`); ``calibration_frames``: the actor's rest face is measured
    on the take's first frames only, as ``fpc live`` does."""
    exact = bundle.config.features == ft.EXACT
    if calibration_frames is not None and not exact:
        raise PipelineError("a calibration window needs the rig's landmark encoder")
    try:
        if exact:  # one set of landmarks for the encoder and the landmark fit
            motion = take_motion(take, rest_frame, calibration_frames)
            codes, filled = take_landmark_codes(take, bundle, rest_frame, motion, notify)
            offsets = fit_offsets(motion, rest_frame)
        else:  # the keypoints' own motion for the fit; head pose and gaze from the mesh
            codes, filled, offsets = take_keypoint_codes(take, bundle, rest_frame, shifted)
            motion = take_motion(take, rest_frame)
        lib_codes, thumbs, examples = library_codes(
            target,
            library,
            bundle,
            cache_dir,
            thumbnail_size,
            progress,
            rig,
            keypoint_cache=keypoint_cache,
            notify=notify,
            should_cancel=should_cancel,
            frontal=motion.calibration is not None and motion.calibration.frontal,
        )
    except ft.FeatureError as exc:
        raise PipelineError(f"{take.folder}: {exc}") from exc
    if filled:
        notify(f"note: {filled} take frames without a face were interpolated")
    direct, floor = {}, {}
    if motion is not None and motion.gaze is not None:
        direct = weights_for_rig(motion.gaze, rig.key_names)
    if motion is not None and motion.blinks is not None:
        floor = weights_for_rig(motion.blinks, rig.key_names)
    inputs = SolveInputs(
        key_names=list(rig.key_names),
        halves=list(rig.halves),
        take_codes=codes,
        library_codes=lib_codes,
        library_weights=library.weights,
        library_names=list(library.names),
        library_frames=library.frames,
        fps=take.fps,
        frame_start=int(scene.frame_start),
        take_name=take.folder.stem,
        thumbnails=thumbs,
        example_codes=examples[0] if examples else None,
        example_weights=examples[1] if examples else None,
        fit_offsets=offsets if examples else None,
        fit_basis=examples[2] if examples else None,
        direct_names=list(direct),
        direct_weights=key_columns(direct),
        floor_names=list(floor),
        floor_weights=key_columns(floor),
        # measured on the face mesh's landmarks; a landmark model's keypoints may see them
        held_names=unseen_names(list(rig.key_names)) if exact else [],
        head_euler=None if motion is None else motion.head_euler,
        eye_euler=None if motion is None or motion.gaze is None else eye_euler(motion.gaze),
    )
    if calibration_frames is not None and inputs.fit_basis is not None:
        inputs.fit_rest = fit_rest_offsets(inputs, frames=calibration_frames)
    return inputs
