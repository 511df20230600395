"""``fpc capture``: one step from a video to shape-key animation on a rig.

Preprocess the video (face-mesh landmarks, head pose, irises), the rig's expression
encoder (trained once per rig from its landmarks projected in augmented poses, no
render, then cached beside the .blend), the dense automatic solve with gaze from the
irises, and a new action on the rig (optionally the head rotation on an object or bone).
A thin adapter over :mod:`core.pipeline` and :mod:`fpc_addon.render.library`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ...core.common import outputs
from ...core.common.progress import Cancelled, cancel_on_signals, cli_progress
from ...core.pipeline import capture as cap
from .arguments import (
    BLEND_OVERWRITE,
    SEED,
    add_overwrite,
    nonneg_int,
    positive_float,
    positive_int,
)
from .main import CommandError
from .solve import add_direct_keypoints_argument


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``fpc capture``."""
    p = subparsers.add_parser(
        "capture",
        help="video -> shape-key animation on a rig in one step",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--blend", help="the .blend with the rig (default: the open file)")
    p.add_argument("--video", required=True, help="video file, image folder or %%d pattern")
    p.add_argument("--out", help="the .blend to write with the new action")
    p.add_argument("--json", help="also write per-frame weights as JSON")
    p.add_argument("--csv", help="also write per-frame weights as CSV")
    p.add_argument("--take", help="take folder (default: <video name>.fpctake beside --out)")
    p.add_argument("--target", help="target rig object (default: fpc_identity == 0 or first rig)")
    p.add_argument("--poses", default="builtin", help="pose library: builtin | ACTION | file.json")
    p.add_argument("--encoder", help="an expression encoder to use instead of the rig's cache")
    p.add_argument("--cache", help="folder of the rig's cached encoder (default: beside --blend)")
    p.add_argument("--helmet", action="store_true", help="head-mounted camera")
    p.add_argument(
        "--rest-frame",
        type=nonneg_int(10_000_000),
        default=None,
        help="a neutral take frame (default: automatic)",
    )
    p.add_argument(
        "--head-target",
        help="also key the head rotation on this object or armature bone (OBJECT or ARM:BONE)",
    )
    p.add_argument("--no-gaze", action="store_true", help="leave eyeLook keys to the solve")
    add_direct_keypoints_argument(p)
    p.add_argument(
        "--neighbours",
        type=positive_int(1000),
        default=None,
        help="examples blended per frame by the dense solve (default: core.solve.dense)",
    )
    p.add_argument(
        "--no-filter", action="store_true", help="no temporal filter on the solved weights"
    )
    p.add_argument(
        "--schedule-scale",
        type=positive_float(1.0),
        default=cap.SCHEDULE_SCALE,
        help="fraction of the paper's encoder schedule when the rig's encoder is trained "
        f"(default {cap.SCHEDULE_SCALE}: about 20 s on 2 cores for 8 identities)",
    )
    p.add_argument(
        "--seed",
        type=SEED,
        default=0,
        help="seed of the rig's encoder training (default 0; another seed trains, and caches, "
        "another encoder: for measuring how much a result depends on it)",
    )
    add_overwrite(
        p,
        f"{BLEND_OVERWRITE}, existing --json/--csv files and a --take of another video",
    )
    p.set_defaults(func=run_capture)


def _take(args, out_dir: Path):
    """The preprocessed take of ``args.video``: reused when it is of the same video and
    made with the face mesh, else made (resumes an interrupted run)."""
    from ...core.common.progress import sigterm_as_interrupt
    from ...core.take.preprocess import preprocess_take
    from ...core.take.store import Take, TakeError

    video = Path(args.video)
    folder = take_folder(args, out_dir)
    if (folder / "take.json").is_file():
        try:
            take = Take.open(folder)
            same = Path(take.meta["video"]) == video.resolve()
            if (
                same
                and take.mesh_points is not None
                and take.mode == ("helmet" if args.helmet else "free")
            ):
                return take, 0.0
        except (TakeError, ValueError):
            pass  # remade below
    started = time.monotonic()
    with sigterm_as_interrupt():
        take = preprocess_take(
            video,
            folder,
            helmet=args.helmet,
            on_update=cli_progress("capture: preprocess"),
            overwrite=args.overwrite,
        )
    return take, time.monotonic() - started


def take_folder(args, out_dir: Path) -> Path:
    """The take folder of a capture: ``--take`` or ``<video name>.fpctake`` in ``out_dir``."""
    from ...core.take.store import default_take_path

    return Path(args.take) if args.take else default_take_path(Path(args.video), out_dir)


def run_capture(args: argparse.Namespace) -> int:
    """Handler of ``fpc capture``."""
    import bpy

    from ...core.expression.encoder import EncoderBundle
    from ...core.pipeline import solving
    from ...core.rig.poses import augment
    from ...core.solve import dense
    from ...core.solve import export as wx
    from ...core.take.take_folder import is_unfinished_take, take_of_another_video
    from ..bpy_io.poses import resolve_pose_library
    from ..bpy_io.rig import find_identities, rig_spec_from_object
    from ..bpy_io.scene_time import apply_solve
    from ..render.dataset import find_target
    from ..render.library import project_landmarks, solve_inputs
    from ..render.scene import frame_camera
    from .dataset import open_blend
    from .solve import check_weight_outputs, save_blend
    from .take import print_take_notes

    if not (args.out or args.json or args.csv):
        raise CommandError("give --out (a .blend) and/or --json / --csv for the weights")
    if args.out:
        outputs.check_output(args.out, outputs.BLEND, overwrite=args.overwrite)
    check_weight_outputs(args)
    take_path = outputs.check_output(
        take_folder(args, Path(args.out or args.json or args.csv).resolve().parent),
        outputs.TAKE,
        resume=True,
        is_own=is_unfinished_take,
        option="--take",
    )
    if not args.overwrite and take_of_another_video(take_path, args.video):
        raise CommandError(
            f"--take {take_path}: is a take of another video; pass --overwrite to replace it "
            "(its crop and mask overrides are dropped) or choose another --take"
        )
    started = time.monotonic()
    timings: dict[str, float] = {}
    open_blend(args.blend)
    scene = bpy.context.scene
    target = find_target(scene, args.target)
    rig = rig_spec_from_object(target)
    identities = find_identities(scene, target)
    library, unknown = resolve_pose_library(args.poses, rig.key_names)
    if unknown:
        print(f"capture: note: the pose library sets keys the rig lacks: {', '.join(unknown)}")
    blend_path = Path(args.blend or bpy.data.filepath or Path(args.out or args.json).resolve())
    out_dir = Path(args.out or args.json or args.csv).resolve().parent

    take, timings["preprocess_s"] = _take(args, out_dir)
    print(f"capture: take {take.folder.name}: {take.describe()}")
    print_take_notes(take, "capture:")

    t0 = time.monotonic()
    if args.encoder:
        bundle = EncoderBundle.load(args.encoder)
    else:
        framing = frame_camera(target)
        neutral = project_landmarks(identities, [[0.0] * rig.size], rig.key_names, 256, framing)
        key = cap.cache_key(
            list(rig.key_names),
            [o.name for o in identities],
            neutral,
            library.weights,
            schedule_scale=args.schedule_scale,
            seed=args.seed,
        )
        cache_dir = (
            Path(args.cache) if args.cache else blend_path.with_name(blend_path.stem + "_fpc")
        )
        path = cache_dir / f"encoder-{key}.pt"
        if path.is_file():
            bundle = EncoderBundle.load(path)
            print(f"capture: the rig's expression encoder {path}")
        else:
            extra, _ = augment(library.weights, rig, cap.TRAINING_POSES, seed=0)
            poses = [[0.0] * rig.size, *library.weights, *extra]
            landmarks = project_landmarks(identities, poses, rig.key_names, 256, framing)
            try:
                with cancel_on_signals() as should_cancel:
                    bundle = cap.train_landmark_encoder(
                        landmarks,
                        path,
                        list(rig.key_names),
                        [o.name for o in identities],
                        schedule_scale=args.schedule_scale,
                        seed=args.seed,
                        progress=cli_progress("capture: encoder"),
                        should_cancel=should_cancel,
                        notify=lambda m: print(f"capture: {m}"),
                    )
            except Cancelled:
                print("capture: cancelled; re-run the same command to resume the encoder")
                return 130
    timings["encoder_s"] = time.monotonic() - t0

    t0 = time.monotonic()
    inputs = solve_inputs(
        scene,
        target,
        rig,
        library,
        take,
        bundle,
        args.rest_frame,
        notify=lambda m: print(f"capture: {m}"),
        shifted=not args.direct_keypoints,
    )
    if args.no_gaze:
        inputs.direct_names, inputs.direct_weights = [], None
    result = solving.solve_dense(
        inputs, k=args.neighbours or dense.DEFAULT_K, temporal_filter=not args.no_filter
    )
    timings["solve_s"] = time.monotonic() - t0
    action = apply_solve(scene, target, inputs, result.weights)
    if args.head_target and inputs.head_euler is not None:
        from ..bpy_io.head import write_head_rotation

        write_head_rotation(
            args.head_target, inputs.head_euler, inputs.frame_start, f"{take.folder.stem} head"
        )
    if args.csv:
        wx.write_weights_csv(
            args.csv, inputs.key_names, result.weights, inputs.frame_start, inputs.fps
        )
    if args.json:
        wx.write_weights_json(
            args.json,
            inputs.key_names,
            result.weights,
            inputs.frame_start,
            inputs.fps,
            head_euler=inputs.head_euler,
        )
    if args.out:
        save_blend(args.out)
    gaze = f", gaze on {len(inputs.direct_names)} keys" if inputs.direct_names else ""
    print(
        f"capture: {inputs.frame_count} frames{gaze}; action {action.name!r} on {target.name}"
        + (f" -> {Path(args.out).resolve()}" if args.out else "")
        + f" ({time.monotonic() - started:.1f} s: "
        + ", ".join(f"{k[:-2]} {v:.1f} s" for k, v in timings.items())
        + ")"
    )
    return 0
