"""``fpc render-dataset``: render augmented training images of every identity rig;
``fpc merge-dataset``: join the shards of a render made on several machines."""

from __future__ import annotations

import argparse

from ...core.common import outputs
from ...core.common.progress import Cancelled, cancel_on_signals, cli_progress
from .arguments import FRACTION, SEED, add_overwrite, add_target, int_range, positive_int
from .main import CommandError


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``render-dataset``."""
    p = subparsers.add_parser(
        "render-dataset",
        help="render augmented training images (+ exact landmarks) of the identity rigs",
        description=(
            "Render S augmented library poses on every identity rig of a .blend into DIR "
            "(manifest.json, poses.npy, images/<ii>/<sssss>.png, landmarks.npy). Re-running "
            "with the same parameters resumes; Ctrl-C stops after the current image."
        ),
    )
    p.add_argument("--blend", help="the .blend to render (default: the file open in Blender)")
    p.add_argument("--out", required=True, help="output dataset folder")
    p.add_argument(
        "--samples",
        type=positive_int(1_000_000),
        default=2000,
        help="augmented poses S (default 2000)",
    )
    p.add_argument(
        "--size", type=int_range(16, 4096), default=256, help="image side in pixels (default 256)"
    )
    p.add_argument("--engine", choices=("workbench", "cycles"), default="workbench")
    p.add_argument(
        "--cycles-samples", type=positive_int(65536), default=16, help="Cycles samples per pixel"
    )
    p.add_argument("--seed", type=SEED, default=0, help="augmentation seed")
    p.add_argument("--noise", type=FRACTION, default=0.15, help="U(-noise, noise) on used weights")
    p.add_argument(
        "--mirror-probability",
        type=FRACTION,
        default=0.5,
        help="share of samples mirrored (default 0.5)",
    )
    p.add_argument(
        "--poses", default="builtin", help="pose library: builtin | ACTION name | file.json"
    )
    p.add_argument("--identities", help="comma-separated identity object names (default: all)")
    add_target(p)
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a dataset made with other parameters (only the dataset's own files)",
    )
    p.add_argument(
        "--shard",
        metavar="I/N",
        help="render only shard I of N (1-based; a contiguous block of the samples) into "
        "--out, for render farms; join the shards with `fpc merge-dataset`",
    )
    p.set_defaults(func=run_render_dataset)
    add_merge_command(subparsers)


def add_merge_command(subparsers: argparse._SubParsersAction) -> None:
    """Register ``merge-dataset``."""
    p = subparsers.add_parser(
        "merge-dataset",
        help="merge the shards of a dataset render (render-dataset --shard I/N) into one",
        description=(
            "Check that the SHARD folders are all N shards of one render, complete, and copy "
            "them into OUT: the same dataset a single machine renders with those parameters. "
            "Re-running resumes an interrupted merge."
        ),
    )
    p.add_argument("out", help="output dataset folder (new, empty, or an earlier merge)")
    p.add_argument("shards", nargs="+", metavar="SHARD", help="the shard folders, all of them")
    add_overwrite(p, "another dataset in OUT (only the dataset's own files)")
    p.set_defaults(func=run_merge_dataset)

    p = subparsers.add_parser(
        "dataset-sheet",
        help="write a contact sheet of a dataset's framing (identities x samples, landmarks)",
        description=(
            "One row per identity, a few samples spread over the dataset, each image with its "
            "68 landmarks drawn (red where one leaves the image): check every identity's "
            "framing at a glance."
        ),
    )
    p.add_argument("dataset", help="dataset folder (or a shard)")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument(
        "--columns", type=positive_int(64), default=4, help="samples per identity (default 4)"
    )
    add_overwrite(p, "an existing PNG at --out")
    p.set_defaults(func=run_dataset_sheet)


def run_dataset_sheet(args: argparse.Namespace) -> int:
    """Handler of ``fpc dataset-sheet`` (needs no Blender)."""
    from ...core.rig.dataset import RENDER_FIX, Dataset
    from ...core.rig.dataset_sheet import write_framing_sheet
    from ...core.rig.shards import sample_block

    out = outputs.check_output(args.out, outputs.PNG, overwrite=args.overwrite)
    ds = Dataset.open(args.dataset)
    write_framing_sheet(ds, out, args.columns)
    print(f"dataset-sheet: {len(ds.identities)} identities -> {out}")
    block = sample_block(ds.manifest)
    missing = [(i, s) for i, s in ds.missing() if s in block]
    if missing:
        print(
            f"dataset-sheet: note: {len(missing)} of {len(ds.identities) * len(block)} images "
            f"are missing, first {ds.image_path(*missing[0])} (blank on the sheet); {RENDER_FIX}"
        )
    return 0


def run_merge_dataset(args: argparse.Namespace) -> int:
    """Handler of ``fpc merge-dataset`` (needs no Blender)."""
    from ...core.rig.shards import merge_shards

    outputs.check_writable(args.out, f"OUT {args.out}", outputs.DATASET.min_bytes, folder=True)
    ds = merge_shards(args.out, args.shards, args.overwrite, cli_progress("merge-dataset", start=0))
    total = len(ds.identities) * ds.num_samples
    print(f"merge-dataset: {len(args.shards)} shards, {total} images -> {ds.root}")
    return 0


def open_blend(path: str | None) -> None:
    """Open ``path`` in the bpy module; None keeps the file Blender already has open
    (:func:`fpc.api.open_blend`)."""
    from ... import api

    api.open_blend(path, "the --blend path")


def run_render_dataset(args: argparse.Namespace) -> int:
    """Handler of ``fpc render-dataset``: the options checked, then
    :func:`fpc.api.render_dataset`."""
    from ... import api

    # Only a new or empty folder or an FPC dataset: never a folder of other files, with
    # --overwrite or not (the same rule as every command's), nor another FPC kind.
    outputs.check_output(args.out, outputs.DATASET, resume=True)
    open_blend(args.blend)
    names = (
        [n.strip() for n in args.identities.split(",") if n.strip()] if args.identities else None
    )
    shard = None
    if args.shard is not None:
        from ...core.rig.shards import parse_shard

        try:
            shard = parse_shard(args.shard)
        except ValueError as exc:
            raise CommandError(str(exc)) from exc
    try:
        with cancel_on_signals() as should_cancel:
            api.render_dataset(
                args.out,
                samples=args.samples,
                size=args.size,
                engine=args.engine,
                seed=args.seed,
                noise=args.noise,
                mirror_probability=args.mirror_probability,
                poses=args.poses,
                identities=names,
                target=args.target,
                overwrite=args.overwrite,
                cycles_samples=args.cycles_samples,
                shard=shard,
                progress=cli_progress("render-dataset"),
                should_cancel=should_cancel,
                notify=lambda m: print(
                    f"fpc: {m}" if m.startswith("note:") else f"render-dataset: {m}"
                ),
            )
    except Cancelled:
        print("render-dataset: cancelled; re-run the same command to resume")
        return 130
    return 0
