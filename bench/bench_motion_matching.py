"""Matching accuracy (eq. 11) of the landmark model's keypoints on held-out identities.

What Table 1 of the paper measures, on the sample rig: a motion model trained (or given)
on renders of six identities (plus ``--sample-faces`` faces of a second sample rig)
and recorded takes; expression encoders trained on the six identities; eq. 11 of two identities that neither model saw, matched against the
target rig (identity 0), for the full face, the upper and the lower half. Rows, measured
side by side on the same renders:

- ``raw NN``: nearest neighbour on the relative keypoints themselves (no encoder), the
  baseline every figure is reported beside (``DESIGN.md``), also for the identities the
  motion model was trained on (the gap between the two is identity generalisation);
- ``encoder``: the Sec. 5.1 encoders, with the paper's input jitter and without;
- ``encoder + actor``: Sec. 5.3, each held-out identity joins training as an "actor"
  wearing the dataset's expressions by style transfer (only its own images are used, as
  with a recorded take; motion features only);
- the same rows on the exact projected landmarks (an upper bound: no detection at all).

Usage: ``python bench/bench_motion_matching.py [--out DIR] [--model MODEL.pt | --iterations N]
[--data SHARED] [--samples 100] [--schedule-scale 0.2] [--threads 2] [--extra-model NAME=PATH]
[--motion-set KEY=VALUE ...]``.
Without ``--model`` it trains ``fpc train-motion`` (cpu preset) and reports the wall time.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run_all import machine_line  # noqa: E402

from fpc.core.common.regions import HALF_REGIONS  # noqa: E402
from fpc.core.expression import features as ft  # noqa: E402
from fpc.core.expression.actor_examples import (  # noqa: E402
    actor_wearing,
    neutral_sample,
    wearing_features,
)
from fpc.core.expression.matching import matching_accuracy  # noqa: E402
from fpc.core.expression.training import Schedule, train_expression_encoders  # noqa: E402
from fpc.core.motion.config import CPU_ITERATIONS  # noqa: E402
from fpc.core.motion.inference import MotionModel  # noqa: E402
from fpc.core.pipeline.feature_sets import dataset_features  # noqa: E402
from fpc.core.rig.dataset import Dataset  # noqa: E402
from fpc.core.take.face_masks import prepare_sequence  # noqa: E402

TRAIN_IDS = 6
HELD_IDS = 2
VIDEOS = ("grid_bbaf2n.mpg", "liveportrait_d18.mp4", "cremad_1001_DFA_HAP_XX.flv")
HALVES = tuple(HALF_REGIONS)


def fpc(*args: str, quiet: bool = True) -> None:
    """Run an ``fpc`` command as a user would; raise with its last error line."""
    proc = subprocess.run(
        [sys.executable, "-m", "fpc.fpc_addon.cli.main", *args],
        capture_output=quiet,
        text=True,
    )
    if proc.returncode != 0:
        tail = (proc.stderr or "").strip().splitlines()[-1:] if quiet else []
        raise SystemExit(f"fpc {args[0]} failed: {tail}")


def render_sets(work: Path, samples: int) -> tuple[Path, Path]:
    """Sample rig with 8 identities; dataset A (6 training identities) and B (2 held out),
    the same augmented poses in both (same seed and count)."""
    blend = work / "sample.blend"
    if not blend.is_file():
        fpc("sample-rig", "--out", str(blend), "--identities", str(TRAIN_IDS + HELD_IDS))
    names = [f"FPC_Head_{i:02d}" for i in range(TRAIN_IDS + HELD_IDS)]
    sets = []
    for label, ids in (("A", names[:TRAIN_IDS]), ("B", names[TRAIN_IDS:])):
        out = work / f"dataset_{label}"
        fpc(
            "render-dataset", "--blend", str(blend), "--out", str(out), "--samples",
            str(samples), "--size", "128", "--identities", ",".join(ids),
        )  # fmt: skip
        sets.append(out)
    return sets[0], sets[1]


def takes(work: Path, data: Path | None) -> list[Path]:
    out = []
    for name in VIDEOS if data is not None else ():
        video = data / "videos" / name
        take = work / (video.stem + ".fpctake")
        if video.is_file():
            if not (take / "take.json").is_file():
                fpc("preprocess", "--video", str(video), "--out", str(take))
            out.append(take)
    return out


def eq11(query: list[ft.Features], target: ft.Features, encode) -> dict[str, float]:
    """Mean eq. 11 of each query identity against the target, per half."""
    return {
        h: float(np.mean([matching_accuracy(encode(q, h), encode(target, h)) for q in query]))
        for h in HALVES
    }


def raw_codes(features: ft.Features, half: str) -> np.ndarray:
    parts = []
    for region in HALF_REGIONS[half]:
        kp, jac = features[region]
        parts += [kp.reshape(len(kp), -1), jac.reshape(len(jac), -1)]
    return np.concatenate(parts, 1)


def encoder_row(train: list[ft.Features], query, target, schedule: Schedule) -> dict[str, float]:
    bundle = train_expression_encoders(train, schedule)
    return eq11(query, target, bundle.encode)


def held_out_actors(model: MotionModel, ds_a: Dataset, ds_b: Dataset) -> list[ft.Features]:
    """Each held-out identity as an actor (Sec. 5.3): its own renders play the take."""
    renders = np.stack([ds_a.load_image(0, s) for s in range(ds_a.num_samples)])
    target_crops, _ = prepare_sequence(renders, ds_a.landmarks()[0])
    neutral = neutral_sample(ds_a.poses)
    landmarks = ds_b.landmarks()
    out = []
    for i in range(len(ds_b.identities)):
        images = np.stack([ds_b.load_image(i, s) for s in range(ds_b.num_samples)])
        crops, masks = prepare_sequence(images, landmarks[i])
        worn = actor_wearing(model, crops, masks, target_crops, neutral)
        out.append(wearing_features(model, worn))
    return out


def motion_rows(model: MotionModel, ds_a: Dataset, ds_b: Dataset, schedule, still):
    """Yield ``(row name, eq. 11 per half)`` for one motion model, one row at a time."""
    feats_a = dataset_features(ds_a, ft.MOTION, model)
    feats_b = dataset_features(ds_b, ft.MOTION, model)
    target = feats_a[0]
    yield "raw NN, seen identities", eq11(feats_a[1:], target, raw_codes)
    yield "raw NN", eq11(feats_b, target, raw_codes)
    yield "encoder (jitter)", encoder_row(feats_a, feats_b, target, schedule)
    yield "encoder (no jitter)", encoder_row(feats_a, feats_b, target, still)
    actors = held_out_actors(model, ds_a, ds_b)
    yield "encoder + actor (jitter)", encoder_row(feats_a + actors, feats_b, target, schedule)
    yield "encoder + actor (no jitter)", encoder_row(feats_a + actors, feats_b, target, still)


def fmt(row: dict[str, float]) -> str:
    return "  ".join(f"{row[h]:6.3f}" for h in HALVES)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_out/motion_matching"))
    parser.add_argument("--data", type=Path, default=None, help="shared data (FPC_BENCH_DATA)")
    parser.add_argument("--model", type=Path, default=None, help="a trained motion model")
    parser.add_argument(
        "--iterations", type=int, default=CPU_ITERATIONS, help="training steps (cpu preset)"
    )
    parser.add_argument("--samples", type=int, default=100, help="rendered poses per identity")
    parser.add_argument("--schedule-scale", type=float, default=0.2, help="encoder schedule")
    parser.add_argument("--threads", type=int, default=2, help="torch threads for training")
    parser.add_argument(
        "--sample-faces",
        type=int,
        default=15,
        help="train-motion --sample-faces: faces of a second sample rig for the motion model",
    )
    parser.add_argument(
        "--motion-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="train-motion --set for the trained model (e.g. bg_form=paper); repeatable",
    )
    parser.add_argument(
        "--extra-model",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="another motion model to report beside (e.g. an ablation); repeatable",
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    data = args.data or (
        Path(os.environ["FPC_BENCH_DATA"]) if "FPC_BENCH_DATA" in os.environ else None
    )
    if data is None and (HERE.parent.parent / "shared" / "data").is_dir():
        data = HERE.parent.parent / "shared" / "data"
    torch.set_num_threads(args.threads)
    print(f"machine: {machine_line()}; torch {torch.__version__}")

    t0 = time.monotonic()
    path_a, path_b = render_sets(args.out, args.samples)
    ds_a, ds_b = Dataset.open(path_a), Dataset.open(path_b)
    print(
        f"renders: {TRAIN_IDS} training + {HELD_IDS} held-out identities x {args.samples} poses "
        f"at 128 px ({time.monotonic() - t0:.0f} s)"
    )
    models = {}
    if args.model is not None:
        models["motion"] = args.model
    else:
        take_paths = takes(args.out, data)
        model_path = args.out / "motion.pt"
        print(
            f"training: fpc train-motion --preset cpu --iterations {args.iterations} "
            f"--threads {args.threads}; renders of the {TRAIN_IDS} training identities"
            + (f" + {args.sample_faces} sample faces" if args.sample_faces else "")
            + f", {len(take_paths)} takes",
            flush=True,
        )
        t0 = time.monotonic()
        cmd = ["train-motion", "--data", str(path_a), "--out", str(model_path)]
        cmd += ["--sample-faces", str(args.sample_faces)]
        if take_paths:
            cmd += ["--takes", *map(str, take_paths)]
        cmd += ["--iterations", str(args.iterations), "--threads", str(args.threads)]
        for item in args.motion_set:
            cmd += ["--set", item]
        fpc(*cmd)
        minutes = (time.monotonic() - t0) / 60
        print(f"training: {minutes:.1f} min ({minutes * 60 / args.iterations:.2f} s per step)")
        models["motion"] = model_path
    for item in args.extra_model:
        name, _, path = item.partition("=")
        models[name] = Path(path)

    schedule = Schedule().scaled(args.schedule_scale)
    still = Schedule(jitter=False).scaled(args.schedule_scale)
    print(
        f"\neq. 11 (0 perfect, 0.5 chance) of the {HELD_IDS} held-out identities against the "
        f"target rig; encoders on {TRAIN_IDS} identities, {schedule.iterations} iterations"
    )
    print(f"{'features':24s} {'row':28s}  {'full':>6s}  {'upper':>6s}  {'lower':>6s}")
    exact_a = dataset_features(ds_a, ft.EXACT)
    exact_b = dataset_features(ds_b, ft.EXACT)
    rows = [
        ("exact landmarks", "raw NN", eq11(exact_b, exact_a[0], raw_codes)),
        (
            "exact landmarks",
            "encoder (jitter)",
            encoder_row(exact_a, exact_b, exact_a[0], schedule),
        ),
        (
            "exact landmarks",
            "encoder (no jitter)",
            encoder_row(exact_a, exact_b, exact_a[0], still),
        ),
    ]
    for label, what, row in rows:
        print(f"{label:24s} {what:28s}  {fmt(row)}", flush=True)
    for name, path in models.items():
        model = MotionModel.load(path, device="cpu")
        label = f"{name} ({model.iteration} it)"
        for what, row in motion_rows(model, ds_a, ds_b, schedule, still):
            print(f"{label:24s} {what:28s}  {fmt(row)}", flush=True)
    print(
        "\nraw NN: nearest neighbour on relative keypoints and Jacobians (seen identities: the "
        "motion model's own training identities 1-5); encoder + actor: the held-out "
        "identities' own renders style-transferred into the training expressions"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
