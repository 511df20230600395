"""``fpc train-expression``, ``fpc solve-prepare`` and ``fpc solve``: keypoints to animation.

* ``train-expression`` trains the full/upper/lower expression encoders on a rendered
  dataset, from its exact landmarks or from a motion model's keypoints of its images.
* ``solve-prepare`` encodes a take and the pose library (posed on the target rig, with
  small thumbnails) into a solve-inputs folder, which the keyframe UI reads.
* ``solve`` does the whole automatic path: prepare, keyframes (about one per second,
  latent farthest-point, or a keyframes file), top proposals, GP solve, a new shape-key
  action on the target rig, the .blend saved to ``--out`` and optional CSV/JSON weights.

Argument parsing and printing over :mod:`fpc.api`, which does the work.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ...core.common import outputs
from ...core.common.progress import Cancelled, cancel_on_signals, cli_progress
from ...core.expression import features as ft
from ...core.pipeline import solving
from ...core.pipeline.errors import PipelineError
from ...core.solve.inputs import THUMBNAIL_SIZE
from .arguments import (
    BLEND_OVERWRITE,
    SEED,
    add_overwrite,
    add_target,
    nonneg_float,
    nonneg_int,
    positive_float,
    positive_int,
)
from .main import CommandError
from .take import print_video_notes

MAX_FPS = 1000.0
MAX_FRAME = 10_000_000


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
        type=positive_float(10.0),
        default=1.0,
        help="scale the paper's 30k/15k/15k iterations (default 1.0)",
    )
    p.add_argument(
        "--jitter",
        choices=("auto", "on", "off"),
        default="auto",
        help=(
            "the paper's input jitter (Sec. 5.3) on keypoints and Jacobians: auto = on "
            "for exact landmarks, off for motion features (measured better there)"
        ),
    )
    p.add_argument("--no-jitter", action="store_true", help="same as --jitter off")
    p.add_argument("--seed", type=SEED, default=0, help="training seed (default 0)")
    p.add_argument(
        "--hold-out",
        type=nonneg_int(1000),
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
        type=positive_int(100_000),
        default=200,
        help="take frames (evenly spaced) searched for the actor's source face (default 200)",
    )
    add_overwrite(p, "an existing encoder at --out")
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
    p.add_argument(
        "--method",
        choices=solving.METHODS,
        default="dense",
        help="dense: every frame from its nearest examples in latent space, keyframes from a "
        "file override it (default); gp: the paper's keyframes + Gaussian process",
    )
    p.add_argument(
        "--keyframes",
        default="auto",
        help="auto | spread | keyframes.json (with --method dense, auto and spread mean none)",
    )
    p.add_argument(
        "--per-second",
        type=positive_float(100.0),
        default=1.0,
        help="auto keyframes per second (default 1)",
    )
    p.add_argument("--out", required=True, help="the .blend to write")
    p.add_argument("--csv", help="also write per-frame weights as CSV")
    p.add_argument("--json", help="also write per-frame weights as JSON")
    p.add_argument("--save-keyframes", help="write the keyframes used as JSON")
    add_rotation_targets(p)
    sigma = nonneg_float(1e6)
    p.add_argument("--sigma-upper", type=sigma, default=0.0, help="GP sigma (0: heuristic)")
    p.add_argument("--sigma-lower", type=sigma, default=0.0, help="GP sigma (0: heuristic)")
    p.add_argument(
        "--smoothing", type=nonneg_float(1e4), default=0.0, help="temporal sigma in frames"
    )
    add_overwrite(p, f"{BLEND_OVERWRITE}, and existing --csv/--json/--save-keyframes files")
    p.set_defaults(func=run_solve)


def _solve_inputs_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--blend", help="the .blend with the target rig (default: the open file)")
    p.add_argument(
        "--take",
        required=True,
        help="preprocessed take folder (.fpctake), or a .npy of (T, 68, 2) landmark pixels "
        "of a fixed-camera performance (e.g. exact landmarks of a render)",
    )
    p.add_argument(
        "--fps", type=positive_float(MAX_FPS), default=24.0, help="frame rate of a .npy take"
    )
    p.add_argument(
        "--rest-frame",
        type=nonneg_int(MAX_FRAME),
        default=None,
        help="take frame (0 = first) where the actor holds a neutral face; default: one per "
        "half, chosen automatically (a closed mouth of median width, open eyes at median brow "
        "height)",
    )
    p.add_argument("--encoder", required=True, help="expression encoder (fpc train-expression)")
    p.add_argument("--poses", default="builtin", help="pose library: builtin | ACTION | file.json")
    add_target(p)
    p.add_argument(
        "--thumbnails",
        type=nonneg_int(1024),
        default=THUMBNAIL_SIZE,
        help=f"library thumbnail size in px, 0 for none (default {THUMBNAIL_SIZE})",
    )
    add_direct_keypoints_argument(p)


def add_rotation_targets(p: argparse.ArgumentParser) -> None:
    """``--head-target``, ``--left-eye-target`` and ``--right-eye-target`` (:func:`fpc.api.apply`)."""
    p.add_argument(
        "--head-target",
        help="also key the head rotation on this object or armature bone (OBJECT or ARM:BONE)",
    )
    for side in ("left", "right"):
        p.add_argument(
            f"--{side}-eye-target",
            help=f"also key the character's {side} eye's turn from the irises on this object "
            "or armature bone (OBJECT or ARM:BONE), for eyes turned by bones, not eyeLook keys",
        )


def add_direct_keypoints_argument(p: argparse.ArgumentParser) -> None:
    """``--direct-keypoints``: the Sec. 5.4 shifted detector off (``solve_inputs(shifted=)``)."""
    p.add_argument(
        "--direct-keypoints",
        action="store_true",
        help="landmark-model encoders: detect the take's keypoints on its frames as they "
        "are, without the shifted detector of Sec. 5.4 (frames first re-made by the model); "
        "for measuring what the shifted detector does",
    )


def _say(message: str) -> None:
    print(f"fpc: {message}")


def prepare(args: argparse.Namespace, cache_dir: Path | None):
    """Shared part of solve-prepare and solve: returns ``(SolveInputs, target object)``
    (:func:`fpc.api.prepare`)."""
    from ... import api
    from ...core.expression.encoder import EncoderBundle

    bundle = EncoderBundle.load(args.encoder)
    api.open_blend(args.blend)
    target = api.target_rig(args.target)
    inputs = api.prepare(
        args.take,
        target,
        bundle,
        poses=args.poses,
        rest_frame=args.rest_frame,
        shifted=not args.direct_keypoints,
        thumbnails=cache_dir,
        thumbnail_size=args.thumbnails,
        fps=args.fps,
        progress=cli_progress("thumbnails"),
        notify=_say,
    )
    return inputs, target


def save_blend(path: str | Path) -> Path:
    """Save the open file to ``path`` atomically (temp name in the folder, then rename)."""
    import bpy

    path = Path(path).resolve()
    try:
        with outputs.blend_output(path) as tmp:
            bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True)
    except RuntimeError as exc:  # Blender's own write errors (full disk, permissions)
        raise CommandError(
            f"{path}: Blender could not save the .blend ({' '.join(str(exc).split())}); check "
            "the folder's free space and permissions"
        ) from exc
    return path


def check_weight_outputs(args: argparse.Namespace) -> None:
    """The --csv / --json / --save-keyframes outputs that a command was given, checked."""
    for option, path, kind in (
        ("--csv", args.csv, outputs.WEIGHTS_CSV),
        ("--json", args.json, outputs.WEIGHTS_JSON),
        ("--save-keyframes", getattr(args, "save_keyframes", None), outputs.KEYFRAMES),
    ):
        if path:
            outputs.check_output(path, kind, overwrite=args.overwrite, option=option)


def run_solve_prepare(args: argparse.Namespace) -> int:
    """Handler of ``fpc solve-prepare``."""
    out = outputs.check_output(args.out, outputs.SOLVE_INPUTS, resume=True)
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
    """Handler of ``fpc solve``: :func:`fpc.api.prepare`, :func:`~fpc.api.solve` and
    :func:`~fpc.api.apply`, then the .blend and the weights written."""
    from ... import api
    from ...core.solve import keyframes as kf

    started = time.monotonic()
    blend_size = Path(args.blend).stat().st_size if args.blend and Path(args.blend).is_file() else 0
    outputs.check_output(args.out, outputs.BLEND, overwrite=args.overwrite, size_bytes=blend_size)
    check_weight_outputs(args)
    cache = Path(args.out).with_suffix(".solve")
    if args.thumbnails > 0:
        outputs.check_writable(cache, "the thumbnail cache", folder=True)
    inputs, target = prepare(args, cache if args.thumbnails > 0 else None)
    keyframes = args.keyframes
    if args.method == "dense" and keyframes in solving.KEYFRAME_SPECS:
        keyframes = None  # the dense solve needs no keyframes
    elif keyframes in solving.KEYFRAME_SPECS or not Path(keyframes).is_file():
        keyframes = solving.choose_keyframes(inputs, keyframes, args.per_second)
    result = api.solve(
        inputs,
        keyframes,
        method=args.method,
        sigma_upper=args.sigma_upper,
        sigma_lower=args.sigma_lower,
        smoothing=args.smoothing,
    )
    action = api.apply(
        result, target, args.head_target, args.left_eye_target, args.right_eye_target
    )
    out = save_blend(args.out)
    if args.save_keyframes:
        kf.save_keyframes(args.save_keyframes, inputs.key_names, result.keyframes)
    for path in (args.csv, args.json):
        if path:
            api.export_weights(result, path)
    sigma = result.sigma
    print(
        f"solve ({args.method}): {inputs.frame_count} frames, {len(result.keyframes)} keyframes"
        + (f", sigma upper {sigma['upper']:.3g} lower {sigma['lower']:.3g}" if sigma else "")
        + f"; action "
        f"{action.name!r} on {target.name} -> {out} ({time.monotonic() - started:.1f} s)"
    )
    return 0


def run_train_expression(args: argparse.Namespace) -> int:
    """Handler of ``fpc train-expression`` (:func:`fpc.api.train_expression`)."""
    from ... import api

    kind = args.features[0]
    if len(args.features) > 2 or (kind == ft.MOTION) != (len(args.features) == 2):
        raise PipelineError("--features must be 'exact' or 'motion MODEL.pt'")
    outputs.check_output(args.out, outputs.ENCODER, overwrite=args.overwrite)
    print_video_notes(args.actor_takes, "train-expression:")
    started = time.monotonic()
    try:
        with cancel_on_signals() as should_cancel:
            bundle = api.train_expression(
                args.data,
                args.out,
                features=kind,
                motion_model=args.features[1] if len(args.features) == 2 else None,
                jitter="off" if args.no_jitter else args.jitter,
                schedule_scale=args.schedule_scale,
                seed=args.seed,
                hold_out=args.hold_out,
                actor_takes=list(args.actor_takes),
                actor_frames=args.actor_frames,
                progress=cli_progress("train-expression"),
                should_cancel=should_cancel,
                notify=lambda msg: print(f"train-expression: {msg}"),
            )
    except Cancelled:
        print("train-expression: cancelled; re-run the same command to resume", file=sys.stderr)
        return 130
    outputs.clear_stale_sidecars(args.out)
    report = bundle.extra.get("held_out_eq11")
    if report:
        print(
            "train-expression: eq. 11 held-out -> target "
            + ", ".join(f"{k} {v:.3f}" for k, v in report.items())
        )
    losses = ", ".join(f"{k} {v:.4f}" for k, v in bundle.extra["final_loss"].items())
    print(
        f"train-expression: done in {time.monotonic() - started:.0f} s (loss {losses}) "
        f"-> {args.out}"
    )
    return 0
