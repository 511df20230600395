"""``fpc train-expression``, ``fpc solve-prepare`` and ``fpc solve``: keypoints to animation.

* ``train-expression`` trains the full/upper/lower expression encoders on a rendered
  dataset, from its exact landmarks or from a motion model's keypoints of its images.
* ``solve-prepare`` encodes a take and the pose library (posed on the target rig, with
  small thumbnails) into a solve-inputs folder, which the keyframe UI reads.
* ``solve`` does the whole automatic path: prepare, keyframes (about one per second,
  latent farthest-point, or a keyframes file), top proposals, GP solve, a new shape-key
  action on the target rig, the .blend saved to ``--out`` and optional CSV/JSON weights.

The Blender-side helpers here (:func:`library_inputs`, :func:`project_landmarks`) are
shared with the solve operators and the demo.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ...core.common.progress import Cancelled, Progress, cancel_on_signals, cli_progress
from ...core.expression import features as ft
from .main import CommandError

LANDMARK_CROP = 256  # face-crop side the landmark features are expressed in
THUMBNAIL_SIZE = 96


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``train-expression``, ``solve-prepare`` and ``solve``."""
    p = subparsers.add_parser(
        "train-expression",
        help="train the expression encoders (full, upper, lower) on a rendered dataset",
        description=(
            "Train the Sec. 5.1 encoders with eq. 5 on a dataset's identities. Features: "
            "'exact' (the dataset's projected 68 landmarks) or 'motion MODEL' (keypoints of "
            "a trained motion model). Ctrl-C keeps a resumable state next to --out."
        ),
    )
    p.add_argument("--data", required=True, help="dataset folder (fpc render-dataset)")
    p.add_argument(
        "--features",
        nargs="+",
        default=["exact"],
        metavar="KIND",
        help="exact | motion MODEL.pt (default exact)",
    )
    p.add_argument("--out", required=True, help="encoder checkpoint to write (.pt)")
    p.add_argument(
        "--schedule-scale",
        type=float,
        default=1.0,
        help="scale the paper's 30k/15k/15k iterations (default 1.0)",
    )
    p.add_argument(
        "--jitter",
        choices=("auto", "on", "off"),
        default="auto",
        help=(
            "the paper's input jitter: auto = on for exact landmarks, off for motion features "
            "(held-out eq. 11 0.08 without it against 0.12 with it, docs/solve.md)"
        ),
    )
    p.add_argument("--no-jitter", action="store_true", help="same as --jitter off")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--hold-out",
        type=int,
        default=0,
        help="leave the last N identities out of training and report eq. 11 on them",
    )
    p.add_argument(
        "--actor-takes",
        nargs="+",
        default=[],
        metavar="TAKE",
        help=(
            "preprocessed .fpctake folders whose actors join training as extra identities, "
            "wearing the dataset's expressions by style transfer (Sec. 5.3; motion features)"
        ),
    )
    p.add_argument(
        "--actor-frames",
        type=int,
        default=200,
        help="take frames (evenly spaced) searched for the actor's source face (default 200)",
    )
    p.set_defaults(func=run_train_expression)

    p = subparsers.add_parser(
        "solve-prepare",
        help="encode a take and the pose library for the keyframe UI",
        description="Write take codes, library codes and library thumbnails into --out.",
    )
    _solve_inputs_args(p)
    p.add_argument("--out", required=True, help="solve-inputs folder to write")
    p.set_defaults(func=run_solve_prepare)

    p = subparsers.add_parser(
        "solve",
        help="solve a take automatically and write shape-key animation",
        description=(
            "Keyframes (auto: about one per second; spread: latent farthest-point; or a "
            "keyframes JSON), top library proposal per half, Gaussian-process solve, a new "
            "action on the target rig (existing actions are kept), saved to --out."
        ),
    )
    _solve_inputs_args(p)
    p.add_argument("--keyframes", default="auto", help="auto | spread | keyframes.json")
    p.add_argument("--per-second", type=float, default=1.0, help="auto keyframes per second")
    p.add_argument("--out", required=True, help="the .blend to write")
    p.add_argument("--csv", help="also write per-frame weights as CSV")
    p.add_argument("--json", help="also write per-frame weights as JSON")
    p.add_argument("--save-keyframes", help="write the keyframes used as JSON")
    p.add_argument("--sigma-upper", type=float, default=0.0, help="GP sigma (0: heuristic)")
    p.add_argument("--sigma-lower", type=float, default=0.0, help="GP sigma (0: heuristic)")
    p.add_argument("--smoothing", type=float, default=0.0, help="temporal sigma in frames")
    p.set_defaults(func=run_solve)


def _solve_inputs_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--blend", help="the .blend with the target rig (default: the open file)")
    p.add_argument(
        "--take",
        required=True,
        help="preprocessed take folder (.fpctake), or a .npy of (T, 68, 2) landmark pixels "
        "of a fixed-camera performance (e.g. exact landmarks of a render)",
    )
    p.add_argument("--fps", type=float, default=24.0, help="frame rate of a .npy take")
    p.add_argument(
        "--rest-frame",
        type=int,
        default=None,
        help="take frame (0 = first) where the actor holds a neutral face; default: the "
        "take's median face",
    )
    p.add_argument("--encoder", required=True, help="expression encoder (fpc train-expression)")
    p.add_argument("--poses", default="builtin", help="pose library: builtin | ACTION | file.json")
    p.add_argument("--target", help="target rig object (default: fpc_identity == 0 or first rig)")
    p.add_argument(
        "--thumbnails",
        type=int,
        default=THUMBNAIL_SIZE,
        help=f"library thumbnail size in px, 0 for none (default {THUMBNAIL_SIZE})",
    )


# ------------------------------------------------------------------------ features


def landmark_features(landmarks: np.ndarray, rest_frame: int | None = None) -> ft.Features:
    """Features of one fixed-camera sequence of 68 landmarks ``(N, 68, 2)`` px (any size):
    one face crop for the sequence (:func:`core.features.crop_landmarks`),
    :func:`core.features.features_from_landmarks`, then relative to the rest face: frame
    ``rest_frame``, or the sequence's median when None (:func:`core.features.relative_to_rest`)."""
    feats = ft.features_from_landmarks(ft.crop_landmarks(landmarks, LANDMARK_CROP), LANDMARK_CROP)
    return ft.relative_to_rest(feats, rest_frame)


def _motion_model(path: str):
    from ...core.motion.inference import MotionModel

    if not Path(path).is_file():
        raise CommandError(f"{path}: motion model not found; train one with `fpc train-motion`")
    return MotionModel.load(path)


def image_features(
    model, images: np.ndarray, landmarks: np.ndarray, batch: int = 16
) -> ft.Features:
    """Motion-model features of one fixed-camera sequence of rendered images ``(N, H, W, 3)``
    with their landmarks ``(N, 68, 2)``: cropped with one box (as a helmet take), background
    blacked out, ``model.keypoints``, then relative to the sequence's median."""
    from ...core.take.face_masks import prepare_sequence

    crops, _masks = prepare_sequence(images, landmarks)
    feats = ft.features_from_motion_model(
        model, (crops[i : i + batch] for i in range(0, len(crops), batch))
    )
    return ft.relative_to_median(feats)


def actor_take_features(dataset, model, take_path: str, max_frames: int = 200) -> ft.Features:
    """Sec. 5.3: the dataset's expressions (its target identity's renders) carried onto a
    recorded take's actor by the motion model, as one more encoder identity."""
    from ...core.expression.actor_examples import actor_features, neutral_sample
    from ...core.take.face_masks import prepare_sequence
    from ...core.take.preprocess import iter_faces

    take = open_take(take_path, fps=0.0)
    if isinstance(take, LandmarkTake):
        raise CommandError(f"{take_path}: --actor-takes needs a preprocessed .fpctake folder")
    found = np.flatnonzero(take.face_found)
    if not len(found):
        raise CommandError(f"{take_path}: no frame of the take has a face; check `fpc preprocess`")
    frames = found[
        np.unique(np.linspace(0, len(found) - 1, max(1, max_frames)).round().astype(int))
    ]
    images, masks = [], []
    for _idx, imgs, msk in iter_faces(take, batch=32, frames=frames):
        images.append(np.asarray(imgs))
        masks.append(msk)
    actor_masks = {r: np.concatenate([m[r] for m in masks]) for r in masks[0]}
    lms = dataset.landmarks()[0]
    renders = np.stack([dataset.load_image(0, s) for s in range(dataset.num_samples)])
    crops, _ = prepare_sequence(renders, lms)
    return actor_features(
        model,
        np.concatenate(images),
        actor_masks,
        crops,
        neutral_sample(dataset.poses),
        progress=lambda msg: print(f"train-expression: {Path(take_path).name}: {msg}"),
    )


def dataset_features(dataset, kind: str, model=None) -> list[ft.Features]:
    """One feature set per dataset identity (same samples, in order)."""
    lms = dataset.landmarks()
    out = []
    for i in range(len(dataset.identities)):
        if kind == ft.EXACT:
            out.append(landmark_features(lms[i]))
        else:
            images = np.stack([dataset.load_image(i, s) for s in range(dataset.num_samples)])
            out.append(image_features(model, images, lms[i]))
    return out


class LandmarkTake:
    """A performance given as landmark pixels ``(T, 68, 2)`` of a fixed camera (.npy)."""

    def __init__(self, path: str | Path, fps: float) -> None:
        path = Path(path)
        if not path.is_file():
            raise CommandError(f"{path}: landmarks file not found")
        try:
            self.landmarks = np.load(path, allow_pickle=False).astype(np.float32)
        except ValueError as exc:
            raise CommandError(f"{path}: not a numpy landmarks file ({exc})") from exc
        if self.landmarks.ndim != 3 or self.landmarks.shape[1:] != (68, 2):
            raise CommandError(
                f"{path}: landmarks have shape {self.landmarks.shape}; expected (T, 68, 2) pixels"
            )
        if fps <= 0:
            raise CommandError(f"--fps must be positive, not {fps}")
        self.folder = path
        self.fps = float(fps)
        self.frame_count = len(self.landmarks)


def open_take(path: str, fps: float):
    """A :class:`core.take.Take` folder, or a :class:`LandmarkTake` for a ``.npy``."""
    from ...core.common.fileio import FormatError
    from ...core.take.preprocess import Take, TakeError

    if str(path).endswith(".npy"):
        return LandmarkTake(path, fps)
    try:
        return Take.open(path)
    except (FileNotFoundError, FormatError, TakeError) as exc:
        raise CommandError(str(exc)) from exc


def take_codes(take, bundle, rest_frame: int | None = None) -> tuple[dict[str, np.ndarray], int]:
    """Upper/lower codes ``(T, c)`` of a take, and the number of frames filled in.

    ``rest_frame``: take frame (0-based) where the actor holds a neutral face; None uses
    the take's median face as the rest face.
    """
    if rest_frame is not None and not 0 <= rest_frame < take.frame_count:
        raise CommandError(
            f"--rest-frame {rest_frame} is outside the take's frames 0..{take.frame_count - 1}"
        )
    kind = bundle.config.features
    if isinstance(take, LandmarkTake) and kind != ft.EXACT:
        raise CommandError(
            f"{take.folder}: a landmarks take needs an encoder trained on exact landmarks "
            "(this one uses motion-model keypoints); give a preprocessed .fpctake"
        )
    if kind == ft.EXACT:
        if getattr(take, "landmark_source", "") == "estimated":
            print(
                f"fpc: warning: {take.folder}: the take's landmarks were estimated from the face "
                "box (no 68-point model), so they follow little of the expression; preprocess "
                "with --face-model (LBF or dlib 68 points) or use a landmark-model encoder"
            )
        landmarks, filled = ft.fill_missing(take.landmarks)
        feats = landmark_features(landmarks, rest_frame)
        return {h: bundle.encode(feats, h) for h in ("upper", "lower")}, filled
    from ...core.take.preprocess import iter_faces

    model = _motion_model(bundle.config.motion_model)
    frames, parts = [], []
    for idx, images, _masks in iter_faces(take, batch=16):
        frames.append(idx)
        parts.append(ft.features_from_motion_model(model, [images]))
    if not parts:
        raise CommandError(f"{take.folder}: no frame of the take has a face")
    frames = np.concatenate(frames)
    rest = None
    if rest_frame is not None:
        rest = int(np.argmin(np.abs(frames - rest_frame)))  # nearest frame with a face
    feats = ft.relative_to_rest(ft.concatenate(parts), rest)
    codes = {}
    t = np.arange(take.frame_count)
    for half in ("upper", "lower"):
        c = bundle.encode(feats, half)
        codes[half] = np.stack([np.interp(t, frames, c[:, j]) for j in range(c.shape[1])], 1)
    return codes, take.frame_count - len(frames)


# ------------------------------------------------------------------ Blender side


def project_landmarks(
    objects, weights: np.ndarray, key_names: list[str], size: int = 256, framing=None
):
    """``(len(objects), T, 68, 2)`` landmark pixels of every pose on every object, projected
    through the renderer's framing without rendering (NaN for rigs without landmarks)."""
    import bpy

    from ..bpy_io.rig import set_pose
    from ..render.scene import SceneRenderer, frame_camera

    framing = framing or frame_camera(objects[0])
    weights = np.atleast_2d(np.asarray(weights, np.float32))
    out = np.full((len(objects), len(weights), 68, 2), np.nan, np.float32)
    with SceneRenderer(objects, framing, size) as renderer:
        for i, obj in enumerate(objects):
            renderer.show(i)
            for t, w in enumerate(weights):
                set_pose(obj, w, list(key_names))
                bpy.context.view_layer.update()
                out[i, t] = renderer.project_landmarks(i)
    return out


def library_inputs(target, library, bundle, cache_dir: Path | None, thumbnail_size: int):
    """Codes of every library pose on ``target``: half -> ``(M, c)``, and thumbnail paths
    relative to ``cache_dir`` (rendered small with Workbench; existing ones are reused)."""
    from ..render.scene import render_poses

    key_names = list(library.key_names)
    thumbs: list[str] = []
    landmarks = None
    if cache_dir is not None and thumbnail_size > 0:
        thumb_dir = cache_dir / "thumbnails"
        progress = Progress(len(library), cli_progress("thumbnails"))
        landmarks = render_poses(
            [target],
            library.weights,
            key_names,
            thumb_dir,
            size=thumbnail_size,
            progress=progress,
            name_pattern="{:05d}.png",
            skip_existing=True,
        )[0]
        thumbs = [f"thumbnails/{j:05d}.png" for j in range(len(library))]
    if bundle.config.features == ft.EXACT:
        if landmarks is None:
            landmarks = project_landmarks([target], library.weights, key_names)[0]
        if not np.isfinite(landmarks).all():
            raise CommandError(
                f"{target.name}: the target rig has no 68 landmarks (attribute fpc_landmark); "
                "assign them in the Rig panel"
            )
        feats = landmark_features(landmarks)
    else:
        import tempfile

        from ...core.common.images import read_png

        model = _motion_model(bundle.config.motion_model)
        with tempfile.TemporaryDirectory() as tmp:
            lms = render_poses(
                [target], library.weights, key_names, tmp, size=256, name_pattern="{:05d}.png"
            )[0]
            images = np.stack([read_png(Path(tmp) / f"{j:05d}.png") for j in range(len(library))])
        feats = image_features(model, images, lms)
    return {h: bundle.encode(feats, h) for h in ("upper", "lower")}, thumbs


def prepare(args: argparse.Namespace, cache_dir: Path | None):
    """Shared part of solve-prepare and solve: returns ``(SolveInputs, target object)``."""
    import bpy

    from ...core.common.fileio import FormatError
    from ...core.expression.encoder import EncoderBundle
    from ...core.rig.poses import PoseLibraryError
    from ...core.rig.spec import RigError
    from ...core.solve.proposals import SolveInputs
    from ..bpy_io.poses import resolve_pose_library
    from ..bpy_io.rig import rig_spec_from_object
    from ..render.dataset import find_target
    from .dataset import open_blend

    try:
        bundle = EncoderBundle.load(args.encoder)
    except (FileNotFoundError, FormatError) as exc:
        raise CommandError(str(exc)) from exc
    take = open_take(args.take, args.fps)
    open_blend(args.blend)
    source = args.blend or bpy.data.filepath or "the open scene"
    try:
        target = find_target(bpy.context.scene, args.target)
        rig = rig_spec_from_object(target)
        library, unknown = resolve_pose_library(args.poses, rig.key_names)
    except (RigError, PoseLibraryError) as exc:
        raise CommandError(f"{source}: {exc}") from exc
    if unknown:
        print(f"fpc: note: the pose library sets keys the rig lacks: {', '.join(unknown)}")
    try:
        codes, filled = take_codes(take, bundle, args.rest_frame)
        lib_codes, thumbs = library_inputs(target, library, bundle, cache_dir, args.thumbnails)
    except ft.FeatureError as exc:
        raise CommandError(f"{args.take}: {exc}") from exc
    if filled:
        print(f"fpc: note: {filled} take frames without a face were interpolated")
    scene = bpy.context.scene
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
    )
    return inputs, target


def save_blend(path: str | Path) -> Path:
    """Save the open file to ``path`` atomically (temp name in the folder, then rename)."""
    import bpy

    from ...core.common.fileio import atomic_output

    path = Path(path).resolve()
    with atomic_output(path) as tmp:
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True)
    return path


def choose_keyframes(inputs, spec: str, per_second: float, path_label: str = "--keyframes"):
    """Keyframes from ``spec``: "auto" (uniform), "spread" (farthest-point) or a JSON file."""
    from ...core.solve import keyframes as kf

    if spec in ("auto", "spread"):
        method = "uniform" if spec == "auto" else "spread"
        return kf.suggest_take_keyframes(inputs, method, per_second)
    if not Path(spec).is_file():
        raise CommandError(f"{spec}: keyframes file not found ({path_label} auto|spread|FILE)")
    try:
        return kf.load_keyframes(spec, inputs.key_names)
    except (ValueError, FileNotFoundError) as exc:
        raise CommandError(str(exc)) from exc


def run_solve_prepare(args: argparse.Namespace) -> int:
    """Handler of ``fpc solve-prepare``."""
    out = Path(args.out)
    try:
        inputs, _ = prepare(args, out)
    except Cancelled:
        print("solve-prepare: cancelled; re-run to resume (thumbnails are kept)")
        return 130
    inputs.save(out)
    print(
        f"solve-prepare: {inputs.frame_count} frames, {len(inputs.library_names)} library poses "
        f"-> {out}"
    )
    return 0


def run_solve(args: argparse.Namespace) -> int:
    """Handler of ``fpc solve``."""
    import bpy

    from ...core.solve import export as wx
    from ...core.solve import gp as gp_solve
    from ...core.solve import keyframes as kf
    from ..bpy_io.fcurves import write_shape_key_action
    from ..bpy_io.scene_time import match_scene_to_take

    started = time.monotonic()
    cache = Path(args.out).with_suffix(".solve")
    inputs, target = prepare(args, cache if args.thumbnails > 0 else None)
    keyframes = choose_keyframes(inputs, args.keyframes, args.per_second)
    try:
        result = gp_solve.solve_take(
            inputs, keyframes, args.sigma_upper, args.sigma_lower, args.smoothing
        )
    except kf.KeyframeError as exc:
        raise CommandError(f"{args.keyframes}: {exc}") from exc
    action = write_shape_key_action(
        target.data.shape_keys,
        inputs.key_names,
        result.weights,
        inputs.frame_start,
        inputs.take_name,
    )
    # The animation plays at the take's speed over exactly the take's frames.
    match_scene_to_take(bpy.context.scene, inputs.fps, inputs.frame_count, inputs.frame_start)
    out = save_blend(args.out)
    if args.save_keyframes:
        kf.save_keyframes(args.save_keyframes, inputs.key_names, keyframes)
    if args.csv:
        wx.write_weights_csv(
            args.csv, inputs.key_names, result.weights, inputs.frame_start, inputs.fps
        )
    if args.json:
        wx.write_weights_json(
            args.json, inputs.key_names, result.weights, inputs.frame_start, inputs.fps
        )
    print(
        f"solve: {inputs.frame_count} frames, {len(keyframes)} keyframes, sigma upper "
        f"{result.sigma.get('upper', 0):.3g} lower {result.sigma.get('lower', 0):.3g}; action "
        f"{action.name!r} on {target.name} -> {out} ({time.monotonic() - started:.1f} s)"
    )
    return 0


def run_train_expression(args: argparse.Namespace) -> int:
    """Handler of ``fpc train-expression``."""
    from ...core.common.fileio import FormatError
    from ...core.expression.matching import matching_accuracy
    from ...core.expression.training import Schedule, train_expression_encoders
    from ...core.rig.dataset import Dataset, DatasetError

    kind = args.features[0]
    if (
        kind not in ft.FEATURE_KINDS
        or (kind == ft.MOTION) != (len(args.features) == 2)
        or len(args.features) > 2
    ):
        raise CommandError("--features must be 'exact' or 'motion MODEL.pt'")
    if args.schedule_scale <= 0:
        raise CommandError("--schedule-scale must be positive")
    try:
        dataset = Dataset.open(args.data)
    except (DatasetError, FormatError) as exc:
        raise CommandError(str(exc)) from exc
    if not dataset.is_complete():
        raise CommandError(
            f"{args.data}: the dataset is not complete ({len(dataset.missing())} images missing); "
            "finish it with `fpc render-dataset` (it resumes)"
        )
    model = _motion_model(args.features[1]) if kind == ft.MOTION else None
    try:
        feats = dataset_features(dataset, kind, model)
    except ft.FeatureError as exc:
        raise CommandError(f"{args.data}: {exc}") from exc
    n_train = len(feats) - args.hold_out
    if n_train < 2 or args.hold_out < 0:
        raise CommandError(
            f"{args.data}: {len(feats)} identities, --hold-out {args.hold_out} leaves "
            f"{n_train} for training; at least 2 are needed"
        )
    if args.actor_takes and model is None:
        raise CommandError(
            "--actor-takes needs motion features (--features motion MODEL.pt): the actors "
            "are carried into the dataset's expressions by the motion model"
        )
    actors = []
    for take_path in args.actor_takes:
        try:
            actors.append(actor_take_features(dataset, model, take_path, args.actor_frames))
        except ft.FeatureError as exc:
            raise CommandError(f"{take_path}: {exc}") from exc
    jitter = args.jitter == "on" or (args.jitter == "auto" and kind == ft.EXACT)
    schedule = Schedule(jitter=jitter and not args.no_jitter, seed=args.seed)
    if args.schedule_scale != 1.0:
        schedule = schedule.scaled(args.schedule_scale)
    out = Path(args.out)
    partial = out.with_name(out.name + ".partial")
    print(
        f"train-expression: {n_train} identities"
        + (f" + {len(actors)} actor take(s)" if actors else "")
        + f" x {dataset.num_samples} samples, features {kind}, {schedule.iterations} iterations"
        + ("" if schedule.jitter else ", no jitter")
    )
    started = time.monotonic()
    try:
        with cancel_on_signals() as should_cancel:
            bundle = train_expression_encoders(
                feats[:n_train] + actors,
                schedule,
                progress=cli_progress("train-expression"),
                should_cancel=should_cancel,
                partial_path=partial,
                config_extra={
                    "features": kind,
                    "image_size": LANDMARK_CROP,
                    "motion_model": str(Path(args.features[1]).resolve()) if model else "",
                },
            )
    except Cancelled:
        print("train-expression: cancelled; re-run the same command to resume", file=sys.stderr)
        return 130
    bundle.extra["dataset"] = str(Path(args.data).resolve())
    bundle.extra["key_names"] = list(dataset.rig.key_names)
    bundle.extra["train_identities"] = dataset.identities[:n_train] + [
        f"actor:{Path(t).name}" for t in args.actor_takes
    ]
    if args.hold_out:
        report = {}
        for half in ("full", "upper", "lower"):
            codes = [bundle.encode(f, half) for f in feats]
            report[half] = float(
                np.mean([matching_accuracy(codes[q], codes[0]) for q in range(n_train, len(feats))])
            )
        bundle.extra["held_out_eq11"] = report
        print(
            "train-expression: eq. 11 held-out -> target "
            + ", ".join(f"{k} {v:.3f}" for k, v in report.items())
        )
    bundle.save(out)
    losses = ", ".join(f"{k} {v:.4f}" for k, v in bundle.extra["final_loss"].items())
    print(f"train-expression: done in {time.monotonic() - started:.0f} s (loss {losses}) -> {out}")
    return 0
