"""``fpc train-motion`` and ``fpc keypoints``: the landmark (motion) model headless."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from ...core.common import outputs
from ...core.common.progress import Cancelled, cli_progress, sigterm_as_interrupt
from ...core.motion.config import CPU_ITERATIONS
from .arguments import THREADS, add_overwrite, device, nonneg_int, positive_int
from .main import CommandError
from .take import print_video_notes


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``train-motion`` and ``keypoints``."""
    t = subparsers.add_parser(
        "train-motion",
        help="train the four-region landmark model on renders and recorded takes",
        description=(
            "Train (or resume) the FOMM-style landmark model of Sec. 4 on a rendered dataset "
            "and/or preprocessed takes. Re-running the same command resumes from MODEL. "
            "Several GPUs: torchrun --nproc_per_node N -m fpc.fpc_addon.cli train-motion ..."
        ),
    )
    t.add_argument(
        "--data",
        action="append",
        default=[],
        metavar="DATASET",
        help="rendered dataset folder (repeatable)",
    )
    t.add_argument(
        "--takes", nargs="*", default=[], metavar="TAKE", help="preprocessed .fpctake folders"
    )
    t.add_argument(
        "--sample-faces",
        type=nonneg_int(1000),
        default=0,
        metavar="N",
        help=(
            "also train on N sample-head faces, rendered once beside MODEL (needs bpy; "
            "15 recommended: keypoints then generalise to faces unlike the rigs)"
        ),
    )
    t.add_argument(
        "--out", required=True, metavar="MODEL", help="checkpoint to write (MODEL.json beside it)"
    )
    t.add_argument("--preset", choices=("cpu", "paper"), default="cpu")
    t.add_argument(
        "--regions",
        choices=("all", "full"),
        default="all",
        help="four region models or the full face only",
    )
    t.add_argument("--ablation", choices=("none", "no-seg", "no-extra", "fomm"), default="none")
    t.add_argument(
        "--iterations",
        type=positive_int(100_000_000),
        default=None,
        help=f"total steps (cpu {CPU_ITERATIONS}; paper: FOMM's 100 epochs of 75 repeats of the groups)",
    )
    t.add_argument("--perceptual", choices=("pyramid", "random-vgg", "vgg19"), default=None)
    t.add_argument(
        "--vgg-weights",
        default="",
        metavar="FILE",
        help="local torchvision VGG19 state dict (implies --perceptual vgg19)",
    )
    t.add_argument("--device", type=device, default="auto")
    t.add_argument(
        "--checkpoint-every",
        type=positive_int(100_000_000),
        default=50,
        metavar="N",
        help="write the checkpoint every N steps (default 50)",
    )
    t.add_argument(
        "--threads", type=THREADS, default=0, help="CPU threads for torch (0: torch's default)"
    )
    t.add_argument(
        "--amp",
        choices=("auto", "off", "bf16", "fp16"),
        default="auto",
        help="mixed precision: auto = bf16 on a CUDA GPU (fp16 + GradScaler on older ones), off elsewhere",
    )
    t.add_argument(
        "--channels-last",
        choices=("auto", "on", "off"),
        default="auto",
        help="channels-last tensors (auto: on CUDA)",
    )
    t.add_argument(
        "--workers",
        type=nonneg_int(256),
        default=0,
        metavar="N",
        help="DataLoader worker processes drawing the training pairs (0: in the training process)",
    )
    t.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config field, VALUE as JSON (e.g. --set image_size=96 --set warmup=100)",
    )
    add_overwrite(t, "an existing model at --out with a new one (default: resume it)")
    t.set_defaults(func=run_train_motion)

    k = subparsers.add_parser(
        "keypoints",
        help="export keypoints and Jacobians of images or a take (npz)",
        description=(
            "Run a trained landmark model on face crops (a folder of square images with black "
            "background, as the model was trained on) or on a preprocessed take, and write "
            "per-region keypoints (N, k, 2) and Jacobians (N, k, 2, 2) to an .npz file."
        ),
    )
    k.add_argument("--model", required=True)
    src = k.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", metavar="DIR")
    src.add_argument("--take", metavar="TAKE")
    k.add_argument("--out", required=True, metavar="FILE")
    k.add_argument(
        "--shifted",
        action="store_true",
        help=(
            "the shifted detector of Sec. 5.4: frames re-made from the first by the merged "
            "model (--take: each frame's region masks; --images: the face model alone)"
        ),
    )
    k.add_argument(
        "--batch-size", type=positive_int(4096), default=32, help="images per batch (default 32)"
    )
    k.add_argument("--device", type=device, default="auto")
    k.add_argument(
        "--threads", type=THREADS, default=0, help="CPU threads for torch (0: torch's default)"
    )
    add_overwrite(k, "an existing keypoints file at --out")
    k.set_defaults(func=run_keypoints)


def _set_threads(threads: int) -> None:
    if threads > 0:
        import torch

        torch.set_num_threads(threads)


def check_device(name: str) -> None:
    """Refuse a device torch has no hardware or build for here (``--device cuda`` on a
    machine without a CUDA GPU), before any work."""
    import torch

    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise CommandError(
                f"--device {name}: torch finds no CUDA GPU here; use --device auto or cpu"
            )
        index = int(name.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise CommandError(
                f"--device {name}: only {torch.cuda.device_count()} CUDA GPU(s) here; "
                f"use cuda:0 to cuda:{torch.cuda.device_count() - 1}"
            )
    if name == "mps" and not torch.backends.mps.is_available():
        raise CommandError("--device mps: Apple's MPS is not available here; use auto or cpu")


# Integer settings that may be 0; every other integer setting is at least 1.
_ZERO_OK = {"warmup", "seed"}
_FRACTIONS = {"p_render", "flip_probability", "colour_jitter"}
_SCALES = {"kp_scale_factor", "dm_scale_factor"}  # in (0, 1]
_POSITIVE = {"temperature", "kp_variance", "lr", *_SCALES}  # divided by or stepped with
_INT_LIMIT = 1_000_000
_IMAGE_SIZES = (16, 1024)
# Upper bounds of the settings that size the networks or a batch (memory grows with them).
_INT_LIMITS = {
    "batch_size": 1024,
    "kp_num_blocks": 16,
    "dm_num_blocks": 16,
    "gen_down_blocks": 8,
    "gen_bottleneck_blocks": 64,
    "points_tps": 32,
    **{f"{net}_block_expansion": 1024 for net in ("kp", "dm", "gen")},
    **{f"{net}_max_features": 8192 for net in ("kp", "dm", "gen")},
}


def _overrides(items: list[str]) -> dict:
    """``--set KEY=VALUE`` items as a dict, each value checked against the type and range
    of the config field it sets (ints, finite non-negative numbers, fractions, ...)."""
    from ...core.motion.config import MotionConfig

    defaults = MotionConfig()
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise CommandError(f"--set {item!r}: write KEY=VALUE, e.g. --set image_size=96")
        if not hasattr(defaults, key):
            raise CommandError(
                f"--set {key}: not a motion-model setting; see core/motion/config.py "
                "(MotionConfig) for the names"
            )
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        problem = _setting_problem(key, value, getattr(defaults, key))
        if problem:
            raise CommandError(f"--set {key}={text}: {problem}")
        out[key] = tuple(value) if isinstance(getattr(defaults, key), tuple) else value
    return out


def _setting_problem(key: str, value, default) -> str | None:
    """Why ``value`` cannot be the setting ``key`` (whose default is ``default``), or None."""
    if isinstance(default, bool):
        return None if isinstance(value, bool) else "must be true or false"
    if isinstance(default, int):
        if key == "image_size":
            low, high = _IMAGE_SIZES
        else:
            low = 0 if key in _ZERO_OK else 1
            high = 2**32 - 1 if key == "seed" else _INT_LIMITS.get(key, _INT_LIMIT)
        whole = isinstance(value, int) and not isinstance(value, bool)
        return None if whole and low <= value <= high else f"must be a whole number {low} to {high}"
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            return "must be a number"
        if not math.isfinite(value) or value < 0:
            return "must be a finite number >= 0"
        if key in _POSITIVE and value == 0:
            return "must be above 0"
        if (key in _FRACTIONS or key in _SCALES) and value > 1:
            return "must be 0 to 1"
        return None
    if isinstance(default, str):
        return None if isinstance(value, str) else "must be text"
    if isinstance(default, tuple | dict):
        kind = list if isinstance(default, tuple) else dict
        if not isinstance(value, kind):
            return f"must be a JSON {'list' if kind is list else 'object'}"
        items = value if kind is list else list(value.values())
        if isinstance(default, tuple) and default and not isinstance(default[0], str):
            if not all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in items
            ):
                return "must hold finite numbers"
        return None
    return None


def _check_vgg_weights(perceptual: str, path: str) -> None:
    """The VGG19 loss needs a local torchvision state dict (nothing is downloaded): refuse a
    missing one, or a file that is no torch file, before any work."""
    import zipfile

    if perceptual != "vgg19":
        return
    if not path:
        raise CommandError(
            "--perceptual vgg19 needs --vgg-weights FILE (a torchvision vgg19 state dict; "
            "nothing is downloaded), or use --perceptual pyramid"
        )
    if not Path(path).is_file():
        raise CommandError(f"--vgg-weights {path}: file not found; give a torchvision vgg19 .pth")
    if not zipfile.is_zipfile(path):
        raise CommandError(
            f"--vgg-weights {path}: not a torch weights file; give torchvision's vgg19 state "
            "dict (.pth)"
        )


def _sample_faces(model_path: str, count: int) -> str:
    try:
        import bpy  # noqa: F401  (the faces are rendered with Blender)
    except ImportError as exc:
        raise CommandError(
            f"--sample-faces renders with Blender's bpy, which this Python lacks ({exc}); "
            "run with the project's .venv or drop --sample-faces"
        ) from exc
    from ..render.sample_faces import render_sample_faces, sample_faces_dir

    folder = sample_faces_dir(model_path, count)
    print(f"train-motion: {count} sample faces for the landmark model in {folder}")
    try:
        path = render_sample_faces(folder, count, cli_progress("train-motion: sample faces"))
    except ValueError as exc:
        raise CommandError(f"{folder}: {exc}") from exc
    return str(path)


def _shared_sample_faces(model_path: str, count: int, world, device: str) -> str:
    """:func:`_sample_faces` rendered by one process: under ``torchrun`` the main process
    renders (or finds) them while the others wait at a barrier, then all read them."""
    if world.size <= 1:
        return _sample_faces(model_path, count)
    import atexit

    import torch

    from ...core.motion import distributed
    from ...core.motion.train import choose_device

    target = choose_device(device)
    if target.type == "cuda":
        target = torch.device("cuda", world.local_rank)
        torch.cuda.set_device(target)
    distributed.init(world, target)  # train_motion joins this group
    atexit.register(distributed.shutdown)
    path = _sample_faces(model_path, count) if world.main else ""
    distributed.barrier()
    if not world.main:
        from ..render.sample_faces import sample_faces_dir

        path = str(sample_faces_dir(model_path, count) / "renders")
    return path


def run_train_motion(args: argparse.Namespace) -> int:
    """Handler of ``fpc train-motion``: the options checked, then :func:`fpc.api.train_motion`."""
    from ... import api
    from ...core.motion.distributed import world_from_env

    _set_threads(args.threads)
    if not args.data and not args.takes:
        raise CommandError(
            "train-motion: no training frames; give --data DATASET and/or --takes TAKE ..."
        )
    paper_size = 60_000_000 if args.preset == "paper" else 0  # the cpu preset: a few MB
    outputs.check_output(args.out, outputs.MOTION_MODEL, resume=True, size_bytes=paper_size)
    check_device(args.device)
    overrides = _overrides(args.set)
    if args.vgg_weights:
        overrides["perceptual"] = "vgg19"
        overrides["vgg_weights"] = str(Path(args.vgg_weights).resolve())
    elif args.perceptual:
        overrides["perceptual"] = args.perceptual
    try:
        from ...core.motion.config import make_config

        cfg = make_config(args.preset, args.regions, args.ablation, **overrides)
    except (ValueError, TypeError) as exc:
        raise CommandError(f"train-motion: {exc}") from exc
    _check_vgg_weights(cfg.perceptual, cfg.vgg_weights)
    world = world_from_env()
    say = print if world.main else (lambda *_a, **_k: None)
    print_video_notes(args.takes, "train-motion:")
    datasets = list(args.data)
    if args.sample_faces:
        datasets.append(_shared_sample_faces(args.out, args.sample_faces, world, args.device))
    try:
        with sigterm_as_interrupt():
            api.train_motion(
                args.out,
                data=datasets,
                takes=args.takes,
                preset=args.preset,
                regions=args.regions,
                ablation=args.ablation,
                settings=overrides,
                iterations=args.iterations,
                device=args.device,
                checkpoint_every=args.checkpoint_every,
                workers=args.workers,
                amp=args.amp,
                channels_last=_channels_last(args.channels_last, args.device),
                overwrite=args.overwrite,
                world=world,
                progress=cli_progress("train-motion"),
                notify=lambda m: say(m if m.startswith("model ") else f"train-motion: {m}"),
            )
    except Cancelled:
        print("fpc: train-motion cancelled; re-run the same command to resume")
        return 130
    return 0


def _channels_last(choice: str, device: str) -> bool:
    if choice != "auto":
        return choice == "on"
    from ...core.motion.train import choose_device

    return choose_device(device).type == "cuda"


def run_keypoints(args: argparse.Namespace) -> int:
    """Handler of ``fpc keypoints`` (:func:`fpc.api.keypoints`): writes ``{region}_kp``,
    ``{region}_jac`` and ``names`` (image files) or ``frames`` (take frame indices)."""
    from ... import api

    _set_threads(args.threads)
    outputs.check_output(args.out, outputs.KEYPOINTS, overwrite=args.overwrite)
    check_device(args.device)
    arrays = api.keypoints(
        args.model,
        images=args.images,
        take=None if args.images else args.take,
        out=args.out,
        shifted=args.shifted,
        batch_size=args.batch_size,
        device=args.device,
        progress=cli_progress("keypoints"),
        notify=lambda m: print(f"keypoints: {m}"),
    )
    regions = [str(r) for r in arrays["regions"]]
    count = len(arrays[f"{regions[0]}_kp"])
    print(f"keypoints {args.out}: {count} frames, regions {', '.join(regions)}")
    return 0
