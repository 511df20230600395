"""``fpc capture``: one step from a video to shape-key animation on a rig.

Preprocess the video (face-mesh landmarks, head pose, irises), the rig's expression
encoder (trained once per rig from its landmarks projected in augmented poses, no
render, then cached beside the .blend), the dense automatic solve with gaze from the
irises, and a new action on the rig (optionally the head rotation on an object or bone).
Argument parsing and printing over :func:`fpc.api.capture`, which does the work.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ...core.common import outputs
from ...core.common.progress import Cancelled, cancel_on_signals, cli_progress
from ...core.pipeline import capture as cap
from ...core.solve import dense
from .arguments import (
    BLEND_OVERWRITE,
    SEED,
    add_overwrite,
    add_target,
    nonneg_int,
    positive_float,
    positive_int,
)
from .main import CommandError
from .solve import add_direct_keypoints_argument, add_rotation_targets
from .take import add_face_argument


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
    add_target(p)
    p.add_argument("--poses", default="builtin", help="pose library: builtin | ACTION | file.json")
    p.add_argument("--encoder", help="an expression encoder to use instead of the rig's cache")
    p.add_argument("--cache", help="folder of the rig's cached encoder (default: beside --blend)")
    p.add_argument("--helmet", action="store_true", help="head-mounted camera")
    add_face_argument(p)
    p.add_argument(
        "--rest-frame",
        type=nonneg_int(10_000_000),
        default=None,
        help="a neutral take frame (default: automatic)",
    )
    p.add_argument(
        "--calibration",
        type=positive_float(3600.0),
        default=None,
        help="seconds at the take's start where the actor holds a neutral face: the rest "
        "face is measured there, as fpc live does (default: over the whole take)",
    )
    add_rotation_targets(p)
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


def take_folder(args, out_dir: Path) -> Path:
    """The take folder of a capture: ``--take`` or ``<video name>.fpctake`` in ``out_dir``."""
    from ...core.take.store import default_take_path

    return Path(args.take) if args.take else default_take_path(Path(args.video), out_dir)


def run_capture(args: argparse.Namespace) -> int:
    """Handler of ``fpc capture``: checks the outputs, then :func:`fpc.api.capture`."""
    from ... import api
    from ...core.take.take_folder import is_unfinished_take, take_of_another_video
    from .solve import check_weight_outputs, save_blend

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
    api.open_blend(args.blend)
    cache = args.cache
    if cache is None and not _saved_file():  # no file to keep the encoder beside
        cache = (
            Path(args.out or args.json or args.csv).resolve().with_suffix("").as_posix() + "_fpc"
        )
    try:
        with cancel_on_signals() as should_cancel:
            result = api.capture(
                args.video,
                args.target,
                take=take_path,
                cache=cache,
                poses=args.poses,
                encoder=args.encoder,
                helmet=args.helmet,
                face=args.face,
                rest_frame=args.rest_frame,
                calibration_s=args.calibration,
                gaze=not args.no_gaze,
                shifted=not args.direct_keypoints,
                neighbours=args.neighbours or dense.DEFAULT_K,
                temporal_filter=not args.no_filter,
                schedule_scale=args.schedule_scale,
                seed=args.seed,
                head_target=args.head_target,
                left_eye=args.left_eye_target,
                right_eye=args.right_eye_target,
                overwrite=args.overwrite,
                progress=staged_progress("capture"),
                should_cancel=should_cancel,
                notify=lambda m: print(f"capture: {m}"),
            )
    except (Cancelled, KeyboardInterrupt):
        print("capture: cancelled; re-run the same command to resume")
        return 130
    for path in (args.csv, args.json):
        if path:
            api.export_weights(result, path)
    if args.out:
        save_blend(args.out)
    direct = result.inputs.direct_names if result.inputs is not None else []  # None: a worker's
    gaze = f", gaze on {len(direct)} keys" if direct else ""
    print(
        f"capture: {result.frame_count} frames{gaze}; action {result.action.name!r} on "
        f"{result.target.name}"
        + (f" -> {Path(args.out).resolve()}" if args.out else "")
        + f" ({time.monotonic() - started:.1f} s: "
        + ", ".join(f"{k[:-2]} {v:.1f} s" for k, v in result.timings.items())
        + ")"
    )
    return 0


def _saved_file() -> bool:
    import bpy

    return bool(bpy.data.filepath)


def staged_progress(label: str):
    """A progress callback for :func:`fpc.api.capture`'s messages (``step: text``): one
    :func:`cli_progress` line per step, ``label: step``."""
    current: dict = {}

    def update(done: int, total: int, message: str) -> None:
        stage, _, text = message.partition(": ")
        if stage not in current:
            current.clear()
            current[stage] = cli_progress(f"{label}: {stage}")
        current[stage](done, total, text)

    return update
