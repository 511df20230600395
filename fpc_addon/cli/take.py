"""``fpc preprocess`` and ``fpc take-override``: turn a recorded take into model inputs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ...core.common import outputs
from ...core.common.progress import Cancelled, cancel_on_signals, cli_progress
from .arguments import add_overwrite, finite_float, nonneg_float, positive_float, positive_int
from .main import CommandError

MAX_MARGIN = 64.0  # a quarter of the 256 px crop


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``preprocess`` and ``take-override``."""
    p = subparsers.add_parser(
        "preprocess",
        help="find the face in a take, fix 256 px crops and region masks (<name>.fpctake)",
        description=(
            "Detect the face on the frames of VIDEO (a video file, a folder of images or a "
            "frame_%%04d.png pattern), fix square 256 px crops and the mouth / eye-and-brow "
            "masks, and write TAKE (a .fpctake folder: take.json + take.npz). Re-running "
            "resumes an interrupted run and keeps the take's overrides."
        ),
    )
    p.add_argument("--video", required=True, help="video file, image folder or %%d pattern")
    p.add_argument("--out", required=True, help="take folder to write (e.g. shot1.fpctake)")
    p.add_argument(
        "--helmet",
        action="store_true",
        help="head-mounted camera: one crop and one mask set for the whole take",
    )
    p.add_argument(
        "--face-model",
        action="append",
        default=[],
        metavar="FILE",
        help="YuNet .onnx, FacemarkLBF .yaml or dlib .dat (repeatable; default: MediaPipe's "
        "face mesh)",
    )
    p.add_argument(
        "--detector",
        choices=("auto", "mesh", "haar"),
        default="auto",
        help="auto: the face mesh (or the --face-model files), Haar + template landmarks only "
        "where MediaPipe is missing; mesh: require it; haar: the old OpenCV path",
    )
    p.add_argument(
        "--margin",
        type=nonneg_float(MAX_MARGIN),
        default=None,
        help="region mask margin, crop px (10)",
    )
    p.add_argument(
        "--every",
        type=positive_int(100_000),
        default=None,
        help="detect on every N-th frame (default: 1; helmet: ~48 frames over the take)",
    )
    p.add_argument(
        "--fps", type=positive_float(1000.0), default=None, help="frame rate of an image sequence"
    )
    add_face_argument(p)
    p.add_argument("--sheet", help="also write a PNG contact sheet of crops with mask outlines")
    add_overwrite(
        p,
        "a take of another video at --out (it starts clean, without the old overrides) and "
        "an existing --sheet",
    )
    p.set_defaults(func=run_preprocess)

    o = subparsers.add_parser(
        "take-override",
        help="set or clear a take's crop box / region mask polygons (kept on re-runs)",
    )
    o.add_argument("--take", required=True, help="the .fpctake folder")
    o.add_argument(
        "--crop",
        nargs=4,
        type=finite_float(),
        metavar=("X0", "Y0", "X1", "Y1"),
        help="crop box, video px, mostly inside the frame",
    )
    o.add_argument("--clear-crop", action="store_true", help="back to the automatic crop")
    o.add_argument(
        "--mask",
        nargs=2,
        action="append",
        default=[],
        metavar=("REGION", "POINTS"),
        help="region polygon in 256-crop px, POINTS as 'x,y;x,y;...' (repeatable)",
    )
    o.add_argument(
        "--clear-mask",
        action="append",
        default=[],
        metavar="REGION",
        help="back to the automatic mask of REGION (repeatable)",
    )
    o.add_argument(
        "--margin", type=nonneg_float(MAX_MARGIN), default=None, help="new region margin, crop px"
    )
    o.set_defaults(func=run_take_override)


def _parse_points(region: str, text: str) -> list[list[float]]:
    try:
        points = [[float(v) for v in pair.split(",")] for pair in text.split(";") if pair.strip()]
    except ValueError as exc:
        raise CommandError(
            f"--mask {region}: cannot read points {text!r}; write them as 'x,y;x,y;x,y'"
        ) from exc
    if any(len(p) != 2 for p in points):
        raise CommandError(f"--mask {region}: each point is x,y; write 'x,y;x,y;x,y'")
    return points


def add_face_argument(p: argparse.ArgumentParser) -> None:
    """``--face``: which face is the actor (:mod:`core.take.face_choice`)."""
    from ...core.take.face_choice import parse_face

    def face(text: str):
        try:
            return parse_face(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[-1]) from exc

    p.add_argument(
        "--face",
        type=face,
        default="largest",
        help="with several faces in the video, the actor: largest (default), left, right or N "
        "(the N-th from the left); FPC follows it from frame to frame",
    )


def print_take_notes(take, prefix: str = " ") -> None:
    """The notes a take carries (estimated landmarks, a short or damaged video, several
    faces)."""
    for note in take.notes():
        print(f"{prefix} note: {note}")


def print_video_notes(paths: list[str], prefix: str) -> None:
    """The short-video notes of the takes at ``paths`` (their take.json; a take that cannot
    be read is left to the command, which says why)."""
    from ...core.common.fileio import FormatError
    from ...core.take.store import Take, TakeError

    for path in paths:
        try:
            note = Take.open(path).meta.get("video_note")
        except (TakeError, FormatError, OSError):
            continue
        if note:
            print(f"{prefix} note: {path}: {note}")


def run_preprocess(args: argparse.Namespace) -> int:
    """Handler of ``fpc preprocess``; prints a one-line summary with ``faces N/M``."""
    from ...core.take import face_masks
    from ...core.take.preprocess import preprocess_take
    from ...core.take.store import contact_sheet, take_dir
    from ...core.take.take_folder import is_unfinished_take

    margin = face_masks.DEFAULT_MARGIN if args.margin is None else args.margin
    outputs.check_output(take_dir(args.out), outputs.TAKE, resume=True, is_own=is_unfinished_take)
    if args.sheet:
        outputs.check_output(args.sheet, outputs.PNG, overwrite=args.overwrite, option="--sheet")
    try:
        # Ctrl-C and the UI's Cancel (SIGTERM) stop it after the frame in hand, which keeps
        # what it detected
        with cancel_on_signals() as should_cancel:
            take = preprocess_take(
                args.video,
                args.out,
                helmet=args.helmet,
                face_models=args.face_model,
                margin=margin,
                every=args.every,
                fps=args.fps,
                on_update=cli_progress("preprocess"),
                detector=args.detector,
                overwrite=args.overwrite,
                face=args.face,
                should_cancel=should_cancel,
            )
    except (Cancelled, KeyboardInterrupt):
        print("fpc: preprocess cancelled; re-run the same command to resume")
        return 130
    if args.sheet:
        from ...core.common.images import write_png

        write_png(args.sheet, contact_sheet(take))
    print(f"take {Path(args.out)}: {take.describe()}")
    print_take_notes(take)
    if take.summary["missing"]:
        frames = take.summary["missing_frames"]
        print(f"  no face on {take.summary['missing']} frames (skipped): {json.dumps(frames[:20])}")
    return 0


def run_take_override(args: argparse.Namespace) -> int:
    """Handler of ``fpc take-override``."""
    from ...core.common.fileio import FormatError
    from ...core.take.preprocess import set_overrides
    from ...core.take.store import TakeError

    masks = {region: _parse_points(region, text) for region, text in args.mask}
    try:
        take = set_overrides(
            args.take,
            crop=args.crop,
            masks=masks,
            clear_crop=args.clear_crop,
            clear_masks=args.clear_mask,
            margin=args.margin,
        )
    except (TakeError, FormatError, FileNotFoundError) as exc:
        raise CommandError(str(exc)) from exc
    print(f"take {take.folder}: overrides {json.dumps(take.overrides)}")
    return 0
