"""``fpc demo``: the whole method on the embedded default, no files needed.

First the real job: a short real recording shipped with FPC (GRID corpus, CC BY 4.0) is
captured onto the sample head (``real/``: the actor beside the rig as a video, a plot of
the captured weights, a strip of frames; :mod:`fpc_addon.demo_real`). Then the synthetic
known-truth check: stage 1 builds the sample rig, renders a small training dataset of the training
identities and writes a contact sheet of identities x poses. Stage 2 renders a
performance of an identity held out of training with a known animation, solves it
automatically and reports eq. 11 and the weight error against the known animation
(``summary.json``, a side-by-side video and a plot of true vs solved weights).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ...core.common import outputs
from ...core.common.fileio import atomic_write_json
from ...core.common.progress import cli_progress
from .arguments import SEED, add_overwrite, int_range, positive_int
from .main import CommandError


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``fpc demo``."""
    parser = subparsers.add_parser(
        "demo",
        help="build the sample rig, render training data, solve a held-out performance",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder")
    parser.add_argument(
        "--identities", type=int_range(3, 64), default=8, help="sample-rig identities"
    )
    parser.add_argument(
        "--held-out", type=positive_int(62), default=2, help="identities kept out of training"
    )
    parser.add_argument(
        "--samples",
        type=positive_int(100_000),
        default=60,
        help="training samples per identity",
    )
    parser.add_argument(
        "--size", type=int_range(32, 1024), default=128, help="image size in pixels"
    )
    parser.add_argument("--seed", type=SEED, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--stage",
        choices=("real", "1", "all"),
        default="all",
        help="real: only the real recording; 1: only the sample rig's training data and "
        "contact sheet; all (default): the real recording, then stages 1 and 2",
    )
    add_overwrite(
        parser,
        "an earlier demo's training data that this FPC cannot resume (other settings, an older FPC)",
    )
    parser.set_defaults(func=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    """Run the demo stages; every step resumes from what ``--out`` already holds."""
    if args.identities < 3:
        raise CommandError("--identities must be at least 3 (training identities + held out)")
    if not 1 <= args.held_out <= args.identities - 2:
        raise CommandError(
            f"--held-out must be between 1 and {args.identities - 2} for {args.identities} identities"
        )
    out: Path = outputs.check_output(
        args.out.resolve(), outputs.DEMO, resume=True, is_own=_is_demo_folder
    )
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    summary: dict = {"format": "fpc-demo-summary", "version": 1}
    blend = _build_rig(out, args)
    if args.stage in ("real", "all"):
        from ..demo_real import run_real_demo

        summary["real"] = run_real_demo(blend, out / "real")
    if args.stage != "real":
        objects, train, held_out = _open_rig(blend, args)
        summary["stage1"] = _render_training_data(out, args, train)
    if args.stage == "all":
        from ..demo import run_solve_demo

        summary["stage2"] = run_solve_demo(
            out_dir=out / "solve",
            objects=objects,
            dataset_dir=out / "dataset",
            held_out=held_out,
            report=print,
        )
    summary["seconds"] = round(time.monotonic() - started, 1)
    atomic_write_json(out / "summary.json", summary)
    print(f"demo: done in {summary['seconds']} s; results in {out} (summary.json)")
    return 0


def _is_demo_folder(folder: Path) -> bool:
    """A demo's own unfinished output folder (the rig, the dataset), resumed by a re-run."""
    return (folder / "sample_rig.blend").is_file() or (folder / "dataset").is_dir()


def _build_rig(out: Path, args: argparse.Namespace) -> Path:
    """The sample rig's .blend in ``out`` (made, or kept when it is there)."""
    from ..bpy_io.sample_rig import save_sample_rig

    blend = out / "sample_rig.blend"
    started = time.monotonic()
    save_sample_rig(blend, identities=args.identities, seed=args.seed)
    print(f"demo: sample rig -> {blend} ({time.monotonic() - started:.1f} s)")
    return blend


def _open_rig(blend: Path, args: argparse.Namespace):
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(blend))
    objects = sorted(
        (o for o in bpy.context.scene.objects if "fpc_identity" in o),
        key=lambda o: int(o["fpc_identity"]),
    )
    n_train = args.identities - args.held_out
    print(
        f"demo: sample rig with {len(objects)} identities, "
        f"{len(objects[0].data.shape_keys.key_blocks) - 1} shape keys; training on {n_train}, "
        f"holding out {', '.join(o.name for o in objects[n_train:])}"
    )
    return objects, objects[:n_train], objects[n_train:]


def _render_training_data(out: Path, args: argparse.Namespace, train) -> dict:
    import bpy

    from ...core.common.images import contact_sheet, write_png
    from ..render.dataset import DatasetRender, DatasetSettings

    settings = DatasetSettings(
        out_dir=str(out / "dataset"),
        samples=args.samples,
        size=args.size,
        engine="workbench",
        seed=args.seed,
        identities=[o.name for o in train],
        target=train[0].name,
        overwrite=args.overwrite,
    )
    try:
        job = DatasetRender(bpy.context.scene, settings)
    except ValueError as exc:
        if args.overwrite or not (out / "dataset" / "manifest.json").exists():
            raise CommandError(str(exc)) from exc
        raise CommandError(
            f"{out / 'dataset'}: an earlier demo's training data that this run cannot resume "
            f"({exc}); run `fpc demo --out {out} --overwrite` to render it again"
        ) from exc
    started = time.monotonic()
    rendered = job.run(cli_progress("demo: rendering training data"))
    seconds = time.monotonic() - started
    dataset = job.dataset
    columns = min(8, dataset.num_samples)
    grid = [
        [dataset.load_image(i, s) for s in range(columns)] for i in range(len(dataset.identities))
    ]
    sheet = contact_sheet(
        grid, row_labels=list(dataset.identities), col_labels=[f"pose {s}" for s in range(columns)]
    )
    sheet_path = write_png(out / "contact_sheet.png", sheet)
    rate = rendered / seconds if rendered and seconds > 0 else None
    print(
        f"demo: dataset {dataset.num_samples} samples x {len(dataset.identities)} identities at "
        f"{args.size} px ({rendered} rendered now"
        + (f", {rate:.1f} images/s" if rate else "")
        + f") -> {out / 'dataset'}; contact sheet {sheet_path}"
    )
    return {
        "dataset": str(out / "dataset"),
        "identities": list(dataset.identities),
        "samples": dataset.num_samples,
        "image_size": args.size,
        "images_rendered_now": rendered,
        "images_per_second": None if rate is None else round(rate, 2),
        "contact_sheet": str(sheet_path),
        "unknown_library_keys": list(job.unknown_keys),
    }
