"""``fpc train-motion`` and ``fpc keypoints``: the landmark (motion) model headless."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ...core.common.progress import Cancelled, Progress, cli_progress, sigterm_as_interrupt
from .main import CommandError

DEFAULT_ITERATIONS = {"cpu": 1500}
KEYPOINTS_FORMAT = "fpc-motion-keypoints"
KEYPOINTS_VERSION = 1
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp")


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
        type=int,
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
        type=int,
        default=None,
        help="total steps (cpu 1500; paper: FOMM's 100 epochs of 75 repeats of the groups)",
    )
    t.add_argument("--perceptual", choices=("pyramid", "random-vgg", "vgg19"), default=None)
    t.add_argument(
        "--vgg-weights",
        default="",
        metavar="FILE",
        help="local torchvision VGG19 state dict (implies --perceptual vgg19)",
    )
    t.add_argument("--device", default="auto", help="auto (CUDA, MPS, CPU), cpu, cuda, mps")
    t.add_argument("--checkpoint-every", type=int, default=50, metavar="N")
    t.add_argument(
        "--threads", type=int, default=0, help="CPU threads for torch (0: torch's default)"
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
        type=int,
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
    k.add_argument("--batch-size", type=int, default=32)
    k.add_argument("--device", default="auto")
    k.add_argument(
        "--threads", type=int, default=0, help="CPU threads for torch (0: torch's default)"
    )
    k.set_defaults(func=run_keypoints)


def _set_threads(threads: int) -> None:
    if threads > 0:
        import torch

        torch.set_num_threads(threads)


def _overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep:
            raise CommandError(f"--set {item!r}: write KEY=VALUE, e.g. --set image_size=96")
        try:
            out[key.strip()] = json.loads(text)
        except json.JSONDecodeError:
            out[key.strip()] = text
    return out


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
    """Handler of ``fpc train-motion``."""
    from ...core.common.fileio import FormatError
    from ...core.motion.checkpoint import MotionModelError
    from ...core.motion.config import make_config
    from ...core.motion.data import TrainingData, group_from_take, groups_from_dataset
    from ...core.motion.distributed import world_from_env
    from ...core.motion.train import check_resumable, train_motion

    _set_threads(args.threads)
    if not args.data and not args.takes:
        raise CommandError(
            "train-motion: no training frames; give --data DATASET and/or --takes TAKE ..."
        )
    if args.sample_faces < 0:
        raise CommandError("--sample-faces must be 0 or more")
    overrides = _overrides(args.set)
    if args.vgg_weights:
        overrides["perceptual"] = "vgg19"
        overrides["vgg_weights"] = str(Path(args.vgg_weights).resolve())
    elif args.perceptual:
        overrides["perceptual"] = args.perceptual
    try:
        cfg = make_config(args.preset, args.regions, args.ablation, **overrides)
    except (ValueError, TypeError) as exc:
        raise CommandError(f"train-motion: {exc}") from exc
    world = world_from_env()
    say = print if world.main else (lambda *_a, **_k: None)
    try:
        done = check_resumable(cfg, args.out)
    except (MotionModelError, FormatError) as exc:
        raise CommandError(str(exc)) from exc
    if args.iterations and done >= args.iterations:
        say(
            f"model {args.out}: already trained for {done} iterations (asked {args.iterations}); nothing to do"
        )
        return 0
    datasets = list(args.data)
    if args.sample_faces:
        datasets.append(_shared_sample_faces(args.out, args.sample_faces, world, args.device))
    groups = []
    try:
        for path in datasets:
            groups += groups_from_dataset(path, cfg.image_size, cfg.max_frames_per_group)
        for path in args.takes:
            groups.append(
                group_from_take(path, cfg.image_size, cfg.max_frames_per_group, notify=say)
            )
        data = TrainingData(groups, cfg.p_render, cfg.flip_probability, cfg.colour_jitter)
    except (ValueError, FormatError, FileNotFoundError) as exc:
        raise CommandError(str(exc)) from exc
    renders, recordings = data.num_frames("render"), data.num_frames("recording")
    iterations = args.iterations or default_iterations(cfg, data.num_groups())
    if done >= iterations:
        say(f"model {args.out}: already trained for {done} iterations; nothing to do")
        return 0
    say(
        f"train-motion: {cfg.preset} preset, regions {', '.join(cfg.regions)}, ablation {cfg.ablation}; "
        f"{renders} rendered and {recordings} recorded frames at {cfg.image_size} px; "
        f"{iterations} iterations, batch {cfg.batch_size} over {world.size} process(es)"
    )
    if args.workers < 0:
        raise CommandError("--workers must be 0 or more")
    try:
        with sigterm_as_interrupt():
            trainer = train_motion(
                cfg,
                data,
                args.out,
                iterations,
                on_update=cli_progress("train-motion"),
                device=args.device,
                checkpoint_every=max(1, args.checkpoint_every),
                num_workers=args.workers,
                amp=args.amp,
                channels_last=_channels_last(args.channels_last, args.device),
                world=world,
            )
    except (MotionModelError, FormatError, FileNotFoundError, FloatingPointError) as exc:
        raise CommandError(str(exc)) from exc
    except Cancelled:
        print("fpc: train-motion cancelled; re-run the same command to resume")
        return 130
    last = trainer.summary(iterations)["losses"]
    say(
        f"model {args.out}: {trainer.iteration} iterations on {trainer.device}; "
        + ", ".join(f"{k} {v:.4f}" for k, v in last.items())
    )
    return 0


def default_iterations(cfg, groups: int) -> int:
    """Steps when ``--iterations`` is not given: the cpu preset's 1500; with FOMM's
    learning-rate milestones (the paper preset), ``epochs`` of its epoch length."""
    if cfg.epoch_milestones:
        return cfg.epochs * cfg.steps_per_epoch(groups)
    return DEFAULT_ITERATIONS.get(cfg.preset, DEFAULT_ITERATIONS["cpu"])


def _channels_last(choice: str, device: str) -> bool:
    if choice != "auto":
        return choice == "on"
    from ...core.motion.train import choose_device

    return choose_device(device).type == "cuda"


def _read_image_folder(folder: Path):
    from ...core.common.images import read_png

    if not folder.is_dir():
        raise CommandError(f"{folder}: image folder not found")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise CommandError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in the folder")
    return files, read_png


def run_keypoints(args: argparse.Namespace) -> int:
    """Handler of ``fpc keypoints``: writes ``{region}_kp``, ``{region}_jac`` and
    ``names`` (image files) or ``frames`` (take frame indices)."""
    import numpy as np

    from ...core.common.fileio import FormatError, atomic_save_npz
    from ...core.motion.inference import MotionModel

    _set_threads(args.threads)
    try:
        model = MotionModel.load(args.model, args.device)
    except (FormatError, FileNotFoundError, ValueError) as exc:
        raise CommandError(str(exc)) from exc
    chunks: list[dict] = []
    extra: dict[str, np.ndarray] = {}
    update = cli_progress("keypoints")
    if args.images:
        files, read = _read_image_folder(Path(args.images))
        progress = Progress(len(files), update)
        reference = read(files[0]) if args.shifted else None
        for start in range(0, len(files), args.batch_size):
            part = files[start : start + args.batch_size]
            try:
                images = np.stack([read(p) for p in part])
            except ValueError as exc:
                raise CommandError(
                    f"{args.images}: images must all be the same size ({exc})"
                ) from exc
            chunks.append(model.keypoints(images, shifted=args.shifted, reference=reference))
            progress.step(len(part))
        extra["names"] = np.array([p.name for p in files])
    else:
        from ...core.take import store as take_module

        try:
            take = take_module.Take.open(args.take)
        except (take_module.TakeError, FormatError, FileNotFoundError) as exc:
            raise CommandError(str(exc)) from exc
        from ...core.motion.data import iter_take_frames

        progress = Progress(int(np.count_nonzero(take.face_found)), update)
        frames, reference = [], None
        for idx, images, masks in iter_take_frames(take, args.batch_size):
            if args.shifted and reference is None:
                reference = images[0]
            chunks.append(
                model.keypoints(images, shifted=args.shifted, reference=reference, masks=masks)
            )
            frames.append(idx)
            progress.step(len(idx))
        if not frames:
            raise CommandError(f"{args.take}: no frames with a face; check `fpc preprocess`")
        extra["frames"] = np.concatenate(frames)
    arrays = {}
    for region in model.regions:
        arrays[f"{region}_kp"] = np.concatenate([c[region][0] for c in chunks])
        arrays[f"{region}_jac"] = np.concatenate([c[region][1] for c in chunks])
    atomic_save_npz(
        args.out,
        format=np.array(KEYPOINTS_FORMAT),
        version=np.array(KEYPOINTS_VERSION),
        regions=np.array(model.regions),
        shifted=np.array(bool(args.shifted)),
        **extra,
        **arrays,
    )
    count = len(next(iter(arrays.values())))
    print(f"keypoints {args.out}: {count} frames, regions {', '.join(model.regions)}")
    return 0
