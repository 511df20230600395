"""The rig's poses as a landmark model sees them, rendered once per rig and model.

For a landmark-model encoder (``fpc train-expression --features motion MODEL``), the solve
needs the same things the face-mesh path projects without a render (issue 22's equal
footing): the pose library's codes, Sec. 4.3's augmented examples for the dense solve,
and each key's motion at weight 1 for the direct fit, all read by the model from renders
of the target rig. Rendering them takes minutes, so their keypoints are cached in the
rig's cache folder as ``keypoints-<key>.npz``, keyed by the model file, the rig's keys and
landmarks (neutral and each key) and the library; a later capture on the same rig and
model renders nothing. A damaged file is set aside and rendered again; two processes
that need the same file at once take turns (one renders, the other waits).
"""

from __future__ import annotations

import hashlib
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...core.common import integrity
from ...core.common.file_lock import exclusive
from ...core.common.fileio import DamagedFileError, load_npz, save_npz
from ...core.common.images import read_png
from ...core.common.progress import Progress, ProgressCallback
from ...core.common.regions import HALVES
from ...core.expression import features as ft
from ...core.pipeline.capture import rig_cache_key
from ...core.pipeline.feature_sets import (
    load_motion_model,
    motion_model_file,
    sequence_keypoints,
)
from ...core.rig.poses import augment, single_key_poses
from ...core.solve import keypoint_motion
from .scene import render_poses

KEYPOINTS_FORMAT = "fpc-rig-keypoints"
KEYPOINTS_VERSION = 1
RENDER_SIZE = 256  # px, as the library was rendered for the landmark model before
EXAMPLE_SEED = 0  # the augmented examples: the same poses as the face-mesh path's


@dataclass
class RigKeypoints:
    """What the landmark model reads on the target rig, in pose order: the neutral, each
    key alone at 1 (``m``), the library (``M``), the augmented examples (``E``)."""

    features: ft.Features  # absolute, region -> (kp (1 + m + M + E, k, 2), jac)
    poses: np.ndarray  # (1 + m + M + E, m) float32 weights
    keys: int  # m
    library: int  # M

    def relative(self) -> ft.Features:
        """The features relative to the median of the library and examples (a varied
        sequence of one identity, as the encoder's training data is taken)."""
        start = 1 + self.keys
        varied = ft.select(self.features, slice(start, None))
        return ft.relative_to(self.features, ft.median_features(varied))

    def spread(self) -> float:
        """:func:`core.solve.keypoint_motion.keypoint_spread` of the rendered neutral."""
        return keypoint_motion.keypoint_spread(ft.select(self.features, slice(0, 1)))


def model_digest(path: str | Path) -> str:
    """SHA-256 of the motion-model checkpoint file at ``path``."""
    h = hashlib.sha256()
    with open(motion_model_file(path), "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cache_key(
    model_sha: str,
    key_names: list[str],
    landmarks: np.ndarray,
    poses: np.ndarray,
    precision: str = "fp32",
) -> str:
    """A short hash of what the cached keypoints depend on: the model file, the rig's keys,
    its projected landmarks in the neutral and single-key poses (to 0.01 px), every pose
    rendered (to 1e-4) and the model's ``precision`` (fp32 keeps the keys it had)."""
    meta = {"version": KEYPOINTS_VERSION, "model": model_sha, "keys": list(key_names)}
    meta |= {"size": RENDER_SIZE} | ({} if precision == "fp32" else {"precision": precision})
    return rig_cache_key(meta, landmarks, poses)


def rig_keypoints(
    target,
    rig,
    library,
    model_path: str | Path,
    cache_dir: Path | None,
    examples: int,
    progress: ProgressCallback | None = None,
    notify: Callable[[str], None] = lambda _m: None,
    should_cancel: Callable[[], bool] | None = None,
) -> RigKeypoints:
    """:class:`RigKeypoints` of ``target`` (rig spec ``rig``, pose ``library``) under the
    motion model at ``model_path``: read from ``cache_dir`` when it has them, else
    rendered at :data:`RENDER_SIZE` px (``progress`` hears each render) and saved there
    (``cache_dir`` None: rendered and kept in memory only)."""
    from .library import project_landmarks

    key_names = list(library.key_names)
    m = len(key_names)
    extra = np.zeros((0, m), np.float32)
    if examples > 0 and rig is not None:
        extra = augment(library.weights, rig, examples, seed=EXAMPLE_SEED)[0]
    single = single_key_poses(m)
    poses = np.vstack([single, library.weights, extra]).astype(np.float32)
    sizes = {"keys": m, "library": len(library.weights)}
    if cache_dir is None:
        model = load_motion_model(model_path)
        return RigKeypoints(_render(target, model, poses, key_names, progress), poses, **sizes)
    landmarks = project_landmarks([target], single, key_names, RENDER_SIZE)[0]
    from ...core.motion.inference import inference_precision

    precision = inference_precision()  # as load_motion_model will load it
    key = cache_key(model_digest(model_path), key_names, landmarks, poses, precision)
    path = Path(cache_dir) / f"keypoints-{key}.npz"
    fix = "it is rendered again"

    def cached() -> RigKeypoints | None:
        if not path.is_file():
            return None
        try:
            arrays = load_npz(path, KEYPOINTS_FORMAT, KEYPOINTS_VERSION, fix)
        except DamagedFileError as exc:
            integrity.set_aside(path, str(exc).split(": ", 1)[-1])
            return None
        features = {
            r[3:]: (arrays[r], arrays["jac" + r[2:]]) for r in arrays if r.startswith("kp_")
        }
        notify(f"the rig's landmark-model keypoints {path}")
        return RigKeypoints(features, arrays["poses"], **sizes)

    found = cached()
    if found is not None:
        return found

    def waiting() -> None:
        notify(f"waiting for another FPC process rendering {path.name}")

    with exclusive(path, waiting, should_cancel):
        found = cached()
        if found is not None:
            return found
        notify(
            f"rendering {len(poses)} poses of {target.name} for the landmark model "
            f"(once per rig and model; kept in {path})"
        )
        model = load_motion_model(model_path)
        features = _render(target, model, poses, key_names, progress, should_cancel)
        arrays = {f"kp_{r}": kp for r, (kp, _jac) in features.items()}
        arrays |= {f"jac_{r}": jac for r, (_kp, jac) in features.items()}
        save_npz(path, {**arrays, "poses": poses}, KEYPOINTS_FORMAT, KEYPOINTS_VERSION)
    return RigKeypoints(features, poses, **sizes)


def _render(target, model, poses, key_names, progress=None, should_cancel=None) -> ft.Features:
    """Render every pose on ``target`` into a temporary folder and read it through
    ``model`` (absolute features)."""
    with tempfile.TemporaryDirectory(prefix="fpc_keypoints_") as tmp:
        landmarks = render_poses(
            [target],
            poses,
            key_names,
            tmp,
            size=RENDER_SIZE,
            progress=Progress(len(poses), progress, should_cancel),
            name_pattern="{:05d}.png",
        )[0]
        images = (read_png(Path(tmp) / f"{j:05d}.png") for j in range(len(poses)))
        return sequence_keypoints(model, images, landmarks)


def solve_parts(
    found: RigKeypoints, bundle, rig_halves: list[str] | None
) -> tuple[dict[str, np.ndarray], tuple | None]:
    """The library codes (half -> ``(M, c)``) and the dense solve's examples ``(codes (1 +
    M + E, c) per half, weights, fit basis)`` of :class:`RigKeypoints` under ``bundle``
    (None without the keys' halves ``rig_halves``)."""
    rel = found.relative()
    start = 1 + found.keys
    solve_rows = np.r_[0, start : len(found.poses)]  # the neutral, the library, the examples
    codes = {h: bundle.encode(ft.select(rel, solve_rows), h) for h in HALVES}
    lib_codes = {h: c[1 : 1 + found.library] for h, c in codes.items()}
    if rig_halves is None:
        return lib_codes, None
    regions = {h: list(bundle.config.regions[h]) for h in HALVES}
    basis = keypoint_motion.key_basis(
        ft.select(rel, slice(0, start)), list(rig_halves), regions, found.spread()
    )
    return lib_codes, (codes, found.poses[solve_rows], basis)
