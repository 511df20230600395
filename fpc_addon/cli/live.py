"""``fpc live``: a camera (or a video played as one) drives the rig frame by frame.

Prints the frame rate, the latency from frame read to weights solved and the dropped
frames every second. It runs until the source ends, ``--seconds`` pass or Ctrl-C, then
writes what it captured: the weights (``--json``), the rig with the run as a new action
and the head and eye targets keyed (``--out``), and the raw video (``--record``).
``--stream`` writes every solved frame to stdout as one JSON line
(how Blender's Live panel hears the worker) and reads commands from stdin:
``calibrate``, ``record PATH``, ``record-stop``, ``stop``. Argument parsing and printing
over :func:`fpc.api.live`.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import threading
import time
from pathlib import Path

from ...core.common import outputs
from ...core.common.progress import Cancelled, cancel_on_signals, cli_progress
from ...core.pipeline import capture as cap
from ...core.pipeline import live_run
from .arguments import add_overwrite, add_target, int_range, nonneg_int, positive_float
from .main import CommandError
from .solve import add_rotation_targets, save_blend
from .take import add_face_argument


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``fpc live``."""
    p = subparsers.add_parser(
        "live",
        help="a camera (or a video played as one) drives the rig, frame by frame",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--blend", help="the .blend with the rig (default: the open file)")
    p.add_argument("--camera", type=nonneg_int(64), help="camera number (0: the first)")
    p.add_argument("--video", help="a video file played as a camera (instead of --camera)")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="play --video at its own frame rate, dropping what the solve misses (as a "
        "camera); without it every frame is solved as fast as it goes",
    )
    p.add_argument("--width", type=int_range(64, 7680), default=640, help="camera width px")
    p.add_argument("--height", type=int_range(48, 4320), default=480, help="camera height px")
    p.add_argument("--record", help="also save the raw video here (.mp4)")
    p.add_argument(
        "--json",
        help="write the weights here at the end (as fpc capture), filtered forward and back "
        "over the run as the offline capture's are, without the live filter's lag",
    )
    p.add_argument(
        "--out",
        help="write the .blend with the run as a new action at the end (weights as --json "
        "gets them), the head and eye targets keyed too",
    )
    add_rotation_targets(p)
    p.add_argument(
        "--as-shown",
        action="store_true",
        help="--json gets the weights as they were shown live (causally filtered, a frame "
        "or so behind the face)",
    )
    p.add_argument("--seconds", type=positive_float(86_400.0), help="stop after this long")
    add_target(p)
    p.add_argument("--poses", default="builtin", help="pose library: builtin | ACTION | file.json")
    p.add_argument("--encoder", help="an expression encoder to use instead of the rig's cache")
    p.add_argument("--cache", help="folder of the rig's cached encoder (default: beside --blend)")
    add_face_argument(p)
    p.add_argument("--no-gaze", action="store_true", help="leave eyeLook keys to the solve")
    p.add_argument(
        "--no-filter", action="store_true", help="no temporal filter on the solved weights"
    )
    p.add_argument(
        "--calibration",
        type=positive_float(60.0),
        default=1.0,
        help="seconds of the actor's neutral face at the start that calibrate it (default 1)",
    )
    p.add_argument(
        "--schedule-scale",
        type=positive_float(1.0),
        default=cap.SCHEDULE_SCALE,
        help=f"of the rig's encoder, when it is trained (default {cap.SCHEDULE_SCALE})",
    )
    p.add_argument(
        "--stream",
        action="store_true",
        help="solved frames to stdout as JSON lines, commands from stdin",
    )
    add_overwrite(p, "an existing --record video, --json file or --out .blend")
    p.set_defaults(func=run_live)


def _check_new(path: str | None, option: str, overwrite: bool) -> None:
    if path and Path(path).exists() and not overwrite:
        raise CommandError(f"{option} {path}: exists; pass --overwrite or choose another name")


def _stdin_commands():
    """A thread reading stdin lines; returns a function giving the lines since its last call
    (``stop`` once stdin closes: Blender went away)."""
    lines: queue.Queue = queue.Queue()

    def read() -> None:
        for line in sys.stdin:
            lines.put(line.strip())
        lines.put("stop")

    threading.Thread(target=read, daemon=True, name="fpc-live-stdin").start()

    def take() -> list[str]:
        out = []
        while not lines.empty():
            out.append(lines.get_nowait())
        return out

    return take


def _emit(prefix: str, payload: dict) -> None:
    sys.stdout.write(prefix + json.dumps(payload, separators=(",", ":")) + "\n")
    sys.stdout.flush()


def run_live(args: argparse.Namespace) -> int:
    """Handler of ``fpc live``: checks the outputs, then :func:`fpc.api.live`."""
    from ... import api

    if (args.camera is None) == (args.video is None):
        raise CommandError("give one source: --camera N or --video FILE")
    _check_new(args.record, "--record", args.overwrite)
    _check_new(args.json, "--json", args.overwrite)
    if args.json and not args.json.endswith(".json"):
        raise CommandError(f"--json {args.json}: give a .json file")
    targets = (args.head_target, args.left_eye_target, args.right_eye_target)
    if args.out:
        outputs.check_output(args.out, outputs.BLEND, overwrite=args.overwrite)
    elif any(targets):
        raise CommandError("the head and eye targets are keyed into --out: give --out OUT.blend")
    api.open_blend(args.blend)
    api.check_rotation_targets(*targets, gaze=not args.no_gaze)  # before the encoder
    stream = args.stream
    # The camera at once, not after the rig's encoder is trained (without --stream,
    # api.live trains it and asks the camera first itself).
    if stream and args.camera is not None:
        from ...core.take.live_source import check_camera

        check_camera(args.camera)

    def note(message: str) -> None:
        if stream:
            _emit(live_run.NOTE_PREFIX, {"text": message})
        print(f"live: {message}", file=sys.stderr if stream else sys.stdout, flush=True)

    def on_frame(frame, index: int) -> None:
        if stream:
            _emit(
                live_run.FRAME_PREFIX,
                {
                    "i": index,
                    "t": round(frame.time, 4),
                    "w": _rounded(frame.weights),
                    # before the filters, for the recording's forward-and-back filter
                    "raw": _rounded(frame.raw),
                    "seg": frame.segment,
                    "head": [round(float(x), 2) for x in frame.head_euler],
                    # the eyes' eyeLook weights (GAZE_KEYS order), for eye bones
                    "gaze": _rounded(frame.gaze),
                    "rawgaze": _rounded(frame.raw_gaze),
                    "state": frame.state,
                    "found": frame.found,
                    "rec": frame.recorded,
                },
            )

    def on_recorded(path: str, frames: int, first: int, last: int, fps: float) -> None:
        if stream:
            _emit(
                live_run.RECORDED_PREFIX,
                {"path": path, "frames": frames, "first": first, "last": last, "fps": fps},
            )

    def on_stats(stats) -> None:
        if stream:
            _emit(live_run.STATS_PREFIX, stats.as_dict())
        else:
            print(f"live: {stats.line()}", flush=True)

    def on_start(keys: list[str], fps: float) -> None:
        if stream:
            _emit(live_run.RIG_PREFIX, {"keys": keys, "fps": fps})
        else:
            print(f"live: {len(keys)} keys at {fps:g} fps; hold a neutral face for a second")

    started = time.monotonic()
    stdin = _stdin_commands() if stream else None
    cache = args.cache
    if cache is None and not _saved_file():
        cache = (
            Path(args.json or args.out or args.record or "fpc_live")
            .resolve()
            .with_suffix("")
            .as_posix()
            + "_fpc"
        )
    try:
        with cancel_on_signals() as should_cancel:

            def commands() -> list[str]:
                # Ctrl-C (or SIGTERM) ends the run as "stop" does: what was captured is
                # written (--json, --out, --record), as at the source's end
                said = stdin() if stdin is not None else []
                return [*said, "stop"] if should_cancel() else said

            if stream:
                examples, encoder = api.live_rig(
                    args.target, args.encoder, cache=cache, poses=args.poses,
                    schedule_scale=args.schedule_scale, progress=cli_progress("live: encoder"),
                    notify=note,
                )  # fmt: skip
            else:
                examples, encoder = None, args.encoder
            result = api.live(
                args.target,
                camera=args.camera,
                video=args.video,
                realtime=args.realtime or args.camera is not None,
                width=args.width,
                height=args.height,
                encoder=encoder,
                examples=examples,
                on_start=on_start,
                on_recorded=on_recorded,
                cache=cache,
                poses=args.poses,
                face=args.face,
                gaze=not args.no_gaze,
                calibration_s=args.calibration,
                temporal_filter=not args.no_filter,
                schedule_scale=args.schedule_scale,
                progress=cli_progress("live: encoder"),
                record=args.record,
                seconds=args.seconds,
                keep=bool(args.json or args.out),
                lag_free=not args.as_shown,
                on_frame=on_frame,
                commands=commands,
                on_stats=on_stats,
                notify=note,
            )
    except (Cancelled, KeyboardInterrupt):
        print("live: stopped")
        return 130
    if args.json:
        api.export_weights(result, args.json)
        note(f"{result.frame_count} frames of weights -> {Path(args.json).resolve()}")
    if args.out and result.frame_count:
        action = api.apply(result, result.target, *targets)
        saved = save_blend(args.out)
        note(
            f"action {action.name!r} on {result.target.name}: {result.frame_count} frames -> {saved}"
        )
    elif args.out:
        note(f"no frame was solved: {args.out} was not written")
    s = result.stats
    print(
        f"live: {s['solved']} frames solved in {time.monotonic() - started:.1f} s "
        f"({s['fps']} fps, latency p95 {s['latency_ms_p95']} ms, {s['dropped']} dropped)"
        f"{live_run.busy_hint(s['read'], s['dropped'])}",
        file=sys.stderr if stream else sys.stdout,
        flush=True,
    )
    return 0


def _rounded(row) -> list[float] | None:
    return None if row is None else [round(float(x), 4) for x in row]


def _saved_file() -> bool:
    import bpy

    return bool(bpy.data.filepath)
