"""The pose library on the target rig, for the solve: landmarks projected through the
renderer's camera (no render), thumbnails, library codes, and the solve inputs of a take.
The Blender half of :mod:`core.pipeline`; the CLI, the operators' worker and the demo call it."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import bpy
import numpy as np

from ...core.common.images import read_png
from ...core.common.progress import Progress, ProgressCallback
from ...core.common.regions import HALVES, LANDMARK_COUNT
from ...core.expression import features as ft
from ...core.pipeline.errors import PipelineError
from ...core.pipeline.feature_sets import image_features, landmark_features, load_motion_model
from ...core.pipeline.takes import take_codes
from ...core.rig.poses import augment
from ...core.solve.inputs import SolveInputs
from ...core.solve.proposals import neutral_index
from .scene import SceneRenderer, frame_camera, render_poses

THUMBNAIL_SIZE = 96
DENSE_EXAMPLES = 1000  # augmented poses encoded for the dense solve (projection only)


def project_landmarks(
    objects, weights: np.ndarray, key_names: list[str], size: int = 256, framing=None
) -> np.ndarray:
    """``(len(objects), T, 68, 2)`` landmark pixels of every pose on every object, projected
    through the renderer's framing without rendering (NaN for rigs without landmarks)."""
    from ..bpy_io.rig import set_pose

    framing = framing or frame_camera(objects[0])
    weights = np.atleast_2d(np.asarray(weights, np.float32))
    out = np.full((len(objects), len(weights), LANDMARK_COUNT, 2), np.nan, np.float32)
    with SceneRenderer(objects, framing, size) as renderer:
        for i, obj in enumerate(objects):
            renderer.show(i)
            for t, w in enumerate(weights):
                set_pose(obj, w, list(key_names))
                bpy.context.view_layer.update()
                out[i, t] = renderer.project_landmarks(i)
    return out


def library_codes(
    target,
    library,
    bundle,
    cache_dir: Path | None,
    thumbnail_size: int = THUMBNAIL_SIZE,
    progress: ProgressCallback | None = None,
    rig=None,
    examples: int = DENSE_EXAMPLES,
):
    """Codes of every library pose on ``target``: half -> ``(M, c)``, thumbnail paths
    relative to ``cache_dir`` (rendered small with Workbench; existing ones are reused),
    and the dense solve's examples ``(half -> (M + examples, c), weights)`` or None: with
    exact landmarks, ``examples`` Sec. 4.3 augmented poses of the library (``rig``: their
    halves and mirror pairs) are projected on ``target`` too (no render)."""
    key_names = list(library.key_names)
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
        if landmarks is None:
            landmarks = project_landmarks([target], library.weights, key_names)[0]
        if not np.isfinite(landmarks).all():
            raise PipelineError(
                f"{target.name}: the target rig has no 68 landmarks (attribute fpc_landmark); "
                "assign them in the Rig panel"
            )
        rest = neutral_index(library.weights)
        feats = landmark_features(landmarks, rest)
        if examples > 0 and rig is not None:
            extra, _recipes = augment(library.weights, rig, examples, seed=0)
            extra_lms = project_landmarks([target], extra, key_names)[0]
            both = landmark_features(np.concatenate([landmarks, extra_lms]), rest)
            codes = {h: bundle.encode(both, h) for h in HALVES}
            example_weights = np.concatenate([library.weights, extra]).astype(np.float32)
            return (
                {h: c[: len(library)] for h, c in codes.items()},
                thumbs,
                (codes, example_weights),
            )
    else:
        model = load_motion_model(bundle.config.motion_model)
        with tempfile.TemporaryDirectory() as tmp:
            lms = render_poses(
                [target], library.weights, key_names, tmp, size=256, name_pattern="{:05d}.png"
            )[0]
            images = np.stack([read_png(Path(tmp) / f"{j:05d}.png") for j in range(len(library))])
        feats = image_features(model, images, lms)
    return {h: bundle.encode(feats, h) for h in HALVES}, thumbs, None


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
) -> SolveInputs:
    """Everything the solve needs for ``take`` on ``target`` (rig spec ``rig``, pose
    ``library``, encoder ``bundle``): take codes, library codes and thumbnails."""
    try:
        codes, filled = take_codes(take, bundle, rest_frame, notify)
        lib_codes, thumbs, examples = library_codes(
            target, library, bundle, cache_dir, thumbnail_size, progress, rig
        )
    except ft.FeatureError as exc:
        raise PipelineError(f"{take.folder}: {exc}") from exc
    if filled:
        notify(f"note: {filled} take frames without a face were interpolated")
    return SolveInputs(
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
    )
