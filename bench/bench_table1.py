"""Table 1 of the paper on the ICT-FaceKit rig and the shared recordings.

Rows: ``Ours`` (the paper's landmark model: four regions, L_bg and L_dist, eq. 1-3),
``No Seg`` (one model, the same keypoint total), ``No Extra Loss`` (four regions, no L_bg
or L_dist), ``First Order`` (FOMM's 10 keypoints, no extras) -- each trained here with
``fpc train-motion --ablation`` on the same data and budget -- and ``Supervised`` (FPC's
face-mesh 68 landmarks, the real-capture path). Columns:

1. range of motion: eq. 11 (0 perfect, 0.5 chance) of the 2 held-out ICT identities'
   renders against the target identity, full / upper / lower face;
2. transfer: the held-out identities' renders carried by the row's model onto each
   held-out recorded actor (Sec. 5.3's transfer), keypoints detected on the result,
   eq. 11 against the target (Supervised: the face mesh on Ours's transfers);
3. recordings: the automatic solve (``fpc capture --encoder``) of each held-out
   recording, Pearson r with what an independent detector (dlib, :mod:`judge`) measures:
   jaw / blink / brow / smile (the real-capture measure); the talking GRID clips apart.

For Ours, issue 22's equal footing part by part: each held-out recording prepared as
``fpc capture`` prepares it, then solved with the library poses alone, with the augmented
examples, and with the direct fit (the default); the same for the face-mesh path; and the
seconds of ``fpc capture`` on a rig whose caches are warm, face mesh against the
landmark model (shifted detector, then direct keypoints).

The 16 shared clips are split alternately (sorted by name) into 8 training and 8
held-out recordings. Motion models train on renders of 6 ICT identities, the 8 training
takes and 15 sample faces (the ``cpu`` preset, ``--iterations`` steps each); encoders on
the 6 identities plus the 8 training takes as Sec. 5.3 actors (``fpc train-expression
--features motion M --actor-takes``). Ours is also solved through the shifted detector
(Sec. 5.4, the default) and without it (``--direct-keypoints``), and on the 8 training
recordings (the user's flow: the actor's own footage in training).

``--rows combined`` (after ``ours``): issue 22's combined path, the face mesh's landmarks
and Ours's keypoints read together, beside each alone (:mod:`table1_combined`).

Everything is kept in ``--out``; a re-run reuses it (models resume).

Usage: ``python bench/bench_table1.py [--out DIR] [--data SHARED] [--iterations 3000]
[--rows ours,supervised,combined,no-seg,no-extra,fomm] [--samples 200] [--schedule-scale 0.2] [--threads 2]
[--image-size 96] [--no-extras]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_motion_matching import eq11, fmt, fpc  # noqa: E402
from judge import REPORT_NAMES, Judge, JudgeUnavailable, score  # noqa: E402
from run_all import machine_line  # noqa: E402
from table1_combined import combined_scores, print_table  # noqa: E402

from fpc.core.common.regions import HALF_REGIONS  # noqa: E402
from fpc.core.expression import features as ft  # noqa: E402
from fpc.core.expression.encoder import EncoderBundle  # noqa: E402
from fpc.core.expression.training import Schedule, train_expression_encoders  # noqa: E402
from fpc.core.motion.config import CPU_ITERATIONS  # noqa: E402
from fpc.core.motion.inference import MotionModel  # noqa: E402
from fpc.core.motion.status import read_status  # noqa: E402
from fpc.core.pipeline.feature_sets import (  # noqa: E402
    actor_take_images,
    dataset_features,
    landmark_features,
)
from fpc.core.pipeline.solving import solve_dense  # noqa: E402
from fpc.core.rig.dataset import Dataset  # noqa: E402
from fpc.core.solve.inputs import SolveInputs  # noqa: E402

ROWS = {"ours": "Ours", "no-seg": "No Seg", "no-extra": "No Extra Loss", "fomm": "First Order"}
NAMES = {**ROWS, "supervised": "Supervised", "combined": "Combined"}
ABLATION = {"ours": "none", "no-seg": "no-seg", "no-extra": "no-extra", "fomm": "fomm"}
TRAIN_IDS, HELD_IDS = 6, 2
VIDEO_SUFFIXES = (".mp4", ".mpg", ".flv", ".avi", ".mov", ".mkv", ".webm")
HALVES = tuple(HALF_REGIONS)
SIGNALS = tuple(REPORT_NAMES.values())
# Bump when `fpc capture`'s solve changes, so that cached solves are not reused across it
# (2: the landmark-model path on equal footing, issue 22; 3: the jaw's own fit share;
# 4: the face mesh's brow and lip points weighed across and along their contour).
SOLVE_PATH_VERSION = 4
# Issue 22's equal footing part by part: the dense solve of one prepared take with the
# library poses alone, with the augmented examples, and with the direct fit too.
FOOTING = (
    ("library poses only", False, 0.0),
    ("+ augmented examples", True, 0.0),
    ("+ direct fit (the default)", True, None),
)
SPEED_STEP = 3  # every third held-out clip is timed on each path (short and long ones)
SPEED_REPEATS = 2


def split_clips(videos: list[Path]) -> tuple[list[Path], list[Path]]:
    """Sorted clips alternately into (training, held out): every source in both halves."""
    videos = sorted(videos)
    return videos[0::2], videos[1::2]


def make_rig(out: Path) -> Path:
    """A .blend with 8 ICT-FaceKit identities (the target ICT_00 is the generic face)."""
    blend = out / "rig_ict8.blend"
    if blend.is_file():
        return blend
    import bpy
    from ict_rig import build_ict_identities, find_npz

    npz = find_npz()
    if npz is None:
        raise SystemExit("bench_table1 needs the shared ICT-FaceKit npz (FPC_BENCH_DATA)")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    build_ict_identities(npz, TRAIN_IDS + HELD_IDS)
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    return blend


def render_sets(out: Path, blend: Path, samples: int) -> tuple[Path, Path]:
    """Datasets A (the 6 training identities) and B (the 2 held out): same poses, 128 px."""
    names = [f"ICT_{i:02d}" for i in range(TRAIN_IDS + HELD_IDS)]
    paths = []
    for label, ids in (("A", names[:TRAIN_IDS]), ("B", names[TRAIN_IDS:])):
        path = out / f"dataset_{label}"
        if not _dataset_complete(path, samples):
            fpc(
                "render-dataset", "--blend", str(blend), "--out", str(path), "--samples",
                str(samples), "--size", "128", "--identities", ",".join(ids),
                "--target", names[0],
            )  # fmt: skip
        paths.append(path)
    return paths[0], paths[1]


def _dataset_complete(path: Path, samples: int) -> bool:
    if not (path / "manifest.json").is_file():
        return False
    ds = Dataset.open(path)
    return ds.num_samples == samples and ds.is_complete()


def make_takes(out: Path, videos: list[Path]) -> dict[str, Path]:
    """``fpc preprocess`` of every clip (kept in out/takes)."""
    takes = {}
    for video in videos:
        take = out / "takes" / f"{video.stem}.fpctake"
        if not (take / "take.json").is_file():
            fpc("preprocess", "--video", str(video), "--out", str(take))
        takes[video.stem] = take
    return takes


def train_motion(out: Path, row: str, data: Path, takes: list[Path], args) -> Path:
    """``fpc train-motion`` for one row (resumes an unfinished model)."""
    path = out / "models" / f"{row}.pt"
    status = path.with_name(path.name + ".json")
    if status.is_file() and json.loads(status.read_text()).get("iteration") == args.iterations:
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    fpc(
        "train-motion", "--data", str(data), "--takes", *map(str, takes),
        "--sample-faces", "15", "--out", str(path), "--ablation", ABLATION[row],
        "--iterations", str(args.iterations), "--threads", str(args.threads),
        *(["--set", f"image_size={args.image_size}"] if args.image_size else []),
    )  # fmt: skip
    print(f"  {ROWS[row]}: trained in {(time.monotonic() - t0) / 60:.1f} min", flush=True)
    return path


def train_encoder(out: Path, row: str, model: Path, data: Path, takes: list[Path], args) -> Path:
    """``fpc train-expression --features motion`` with the training takes as actors."""
    path = out / "models" / f"{row}_encoder.pt"
    if not path.is_file():
        fpc(
            "train-expression", "--data", str(data), "--features", "motion", str(model),
            "--actor-takes", *map(str, takes), "--schedule-scale", str(args.schedule_scale),
            "--out", str(path),
        )  # fmt: skip
    return path


def transfer_eq11(model, ds_b: Dataset, takes: list[Path], encode, target, keep=None) -> dict:
    """Column 2: each held-out identity's renders worn by each held-out actor, eq. 11
    against ``target``; ``keep`` collects the transferred images (for the supervised row)."""
    from fpc.core.expression.actor_examples import wearing_features

    rows = []
    for take in takes:
        for i in range(len(ds_b.identities)):
            worn = actor_take_images(ds_b, model, take, max_frames=100, identity=i)
            if keep is not None:
                keep.append(worn)
            rows.append(eq11([wearing_features(model, worn)], target, encode))
    return {h: float(np.mean([r[h] for r in rows])) for h in HALVES}


def detected_landmarks(images: np.ndarray, size: int) -> np.ndarray:
    """FPC's face mesh -> 68 points on each image, scaled to a ``size`` px image;
    NaN where no face is found."""
    import cv2

    from fpc.core.take.face_mesh import FaceMeshDetector

    out = np.full((len(images), 68, 2), np.nan, np.float32)
    with FaceMeshDetector(video_mode=False, max_faces=1) as mesh:
        for j, image in enumerate(images):
            scale = size / image.shape[0]
            if image.shape[0] < 256:  # the detector wants a face of a few hundred px
                image = cv2.resize(image, (256, 256), interpolation=cv2.INTER_CUBIC)
                scale = size / 256
            found = mesh.detect_rgb(np.ascontiguousarray(image))
            if found is not None:
                out[j] = found.ibug68() * scale
    return out


def supervised_rows(ds_a: Dataset, ds_b: Dataset, worn: list[np.ndarray], schedule) -> dict:
    """Columns 1 and 2 for the face-mesh landmarks: an exact-landmark encoder trained on
    the 6 identities' projected landmarks; queries detected on the held-out renders (and
    on Ours's transfers), the target as projected (as ``fpc capture`` does)."""
    exact_a = dataset_features(ds_a, ft.EXACT)
    bundle = train_expression_encoders(exact_a, schedule)
    target_lm = ds_a.landmarks()[0]
    out, found = {}, {}
    for column, image_sets in (
        ("range", [np.stack([ds_b.load_image(i, s) for s in range(ds_b.num_samples)])
                   for i in range(len(ds_b.identities))]),
        ("transfer", worn),
    ):  # fmt: skip
        rows, rates = [], []
        for images in image_sets:
            lms = detected_landmarks(images, ds_b.image_size)
            ok = np.isfinite(lms).all(axis=(1, 2))
            rates.append(ok.mean())
            if ok.sum() < 10:
                continue
            query = landmark_features(lms[ok])
            target = landmark_features(target_lm[ok])
            rows.append(eq11([query], target, bundle.encode))
        found[column] = float(np.mean(rates)) if rates else 0.0
        out[column] = {h: float(np.mean([r[h] for r in rows])) for h in HALVES} if rows else None
    out["found"] = found
    return out


def capture_scores(out: Path, name: str, blend: Path, clips: list[Path], takes, judge, extra):
    """Column 3: ``fpc capture`` of each clip, scored against the judge: clip -> r."""
    from fpc.core.solve.export import read_weights_json
    from fpc.fpc_addon.cli import main as cli

    folder = out / "solves" / f"{name}-v{SOLVE_PATH_VERSION}"
    folder.mkdir(parents=True, exist_ok=True)
    scores = {}
    for video in clips:
        weights_path = folder / f"{video.stem}.json"
        if not weights_path.is_file():
            code = cli.main(
                ["capture", "--blend", str(blend), "--video", str(video)]
                + ["--take", str(takes[video.stem]), "--json", str(weights_path)]
                + ["--cache", str(out / "cache"), "--overwrite", *extra]
            )
            if code != 0:
                scores[video.stem] = None
                continue
        names, _start, _fps, weights = read_weights_json(weights_path)
        scores[video.stem] = score(
            weights, names, judge.cached_video_landmarks(video, out / "judge" / f"{video.stem}.npy")
        )
    return scores


def footing_scores(out: Path, name: str, blend: Path, clips: list[Path], takes, judge, encoder):
    """Each clip prepared once as ``fpc capture`` prepares it (``api.prepare`` with the
    rig's cache in ``out/cache``; ``encoder`` None: the rig's face-mesh encoder), then
    solved with each part of :data:`FOOTING`: part -> clip -> r, and clip -> seconds of
    the preparations made in this run."""
    from dataclasses import replace

    from fpc import api

    api.open_blend(blend)
    target = api.target_rig(None)
    folder = out / "footing" / f"{name}-v{SOLVE_PATH_VERSION}"
    scores: dict[str, dict] = {part: {} for part, _, _ in FOOTING}
    seconds = {}
    for video in clips:
        saved = folder / video.stem
        if not (saved / "solve_inputs.json").is_file():
            t0 = time.monotonic()
            inputs = api.prepare(takes[video.stem], target, encoder, cache=out / "cache")
            seconds[video.stem] = time.monotonic() - t0
            inputs.save(saved)
        inputs = SolveInputs.load(saved)
        bare = replace(inputs, example_codes=None, example_weights=None, fit_basis=None)
        lms = judge.cached_video_landmarks(video, out / "judge" / f"{video.stem}.npy")
        for part, examples, share in FOOTING:
            solved = solve_dense(inputs if examples else bare, fit_share=share).weights
            scores[part][video.stem] = score(np.asarray(solved), inputs.key_names, lms)
    return scores, seconds


def capture_speed(out: Path, blend: Path, clips: list[Path], encoder: Path) -> dict:
    """Seconds of ``fpc capture`` of each clip as a new user runs it (the video
    preprocessed into a new take each time) on a rig whose caches are warm (the face-mesh
    encoder; the landmark model's keypoints of the rig): the face-mesh path, then
    ``encoder`` with the shifted detector and with direct keypoints, in turn, each
    :data:`SPEED_REPEATS` times (the cores are shared: the fastest run counts). Returns
    clip -> path -> seconds."""
    from fpc.fpc_addon.cli import main as cli

    paths = {
        "face mesh": [],
        "landmark model": ["--encoder", str(encoder)],
        "landmark model, direct keypoints": ["--encoder", str(encoder), "--direct-keypoints"],
    }
    times: dict[str, dict[str, float]] = {}
    for video in clips:
        times[video.stem] = {}
        for path, extra in [*paths.items()] * SPEED_REPEATS:
            with tempfile.TemporaryDirectory() as tmp:
                argv = ["capture", "--blend", str(blend), "--video", str(video)]
                argv += ["--take", str(Path(tmp) / "take.fpctake"), "--cache", str(out / "cache")]
                argv += ["--json", str(Path(tmp) / "weights.json"), *extra]
                t0 = time.monotonic()
                if cli.main(argv) != 0:
                    raise SystemExit(f"fpc capture of {video.name} ({path}) failed")
                seconds = time.monotonic() - t0
                times[video.stem][path] = min(seconds, times[video.stem].get(path, seconds))
    return times


def mean_scores(scores: dict, clips=None) -> dict:
    rows = [r for c, r in scores.items() if r is not None and (clips is None or c in clips)]
    return {s: float(np.nanmean([r[s] for r in rows])) if rows else float("nan") for s in SIGNALS}


def fmt_r(row: dict) -> str:
    return " ".join(f"{row[s]:5.2f}" for s in SIGNALS)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_out/table1"))
    parser.add_argument("--data", type=Path, default=None, help="shared data (FPC_BENCH_DATA)")
    parser.add_argument(
        "--iterations", type=int, default=CPU_ITERATIONS, help="motion steps (cpu preset)"
    )
    parser.add_argument(
        "--rows",
        default="ours,supervised,combined,no-seg,no-extra,fomm",
        help="rows, comma-separated (supervised and combined need ours)",
    )
    parser.add_argument("--samples", type=int, default=200, help="rendered poses per identity")
    parser.add_argument("--schedule-scale", type=float, default=0.2, help="encoder schedule")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument(
        "--image-size", type=int, default=None, help="motion models' px (default: the preset's)"
    )
    parser.add_argument(
        "--no-extras",
        action="store_true",
        help="Ours's range, transfer and held-out recordings only (no direct keypoints, "
        "training recordings, equal-footing parts or speed): to compare trainings",
    )
    args = parser.parse_args(argv)
    data = args.data or Path(os.environ.get("FPC_BENCH_DATA", HERE.parent.parent / "shared/data"))
    if not (data / "videos").is_dir():
        print("bench_table1: no shared data (give --data or set FPC_BENCH_DATA); skipped")
        return 0
    try:
        judge = Judge()
    except JudgeUnavailable as exc:
        print(f"bench_table1: {exc}; skipped")
        return 0
    os.environ.setdefault("FPC_BENCH_DATA", str(data))
    torch.set_num_threads(args.threads)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine_line()}; torch {torch.__version__}", flush=True)

    videos = [p for p in (data / "videos").iterdir() if p.suffix.lower() in VIDEO_SUFFIXES]
    training, held = split_clips(videos)
    blend = make_rig(out)
    path_a, path_b = render_sets(out, blend, args.samples)
    ds_a, ds_b = Dataset.open(path_a), Dataset.open(path_b)
    takes = make_takes(out, sorted(videos))
    train_takes = [takes[v.stem] for v in training]
    held_takes = [takes[v.stem] for v in held]
    clips = {"A": ds_a, "B": ds_b, "training": training, "held": held}
    talking = {v.stem for v in held if v.stem.startswith("grid_")}
    print(f"training recordings: {', '.join(v.stem for v in training)}")
    print(f"held-out recordings: {', '.join(v.stem for v in held)}", flush=True)

    def ours_transfers() -> list[np.ndarray]:
        worn: list[np.ndarray] = []
        model = MotionModel.load(out / "models" / "ours.pt", device="cpu")
        bundle = EncoderBundle.load(out / "models" / "ours_encoder.pt")
        target = dataset_features(ds_a, ft.MOTION, model)[0]
        transfer_eq11(model, ds_b, held_takes[::2], bundle.encode, target, worn)
        return worn

    results: dict[str, dict] = {}
    worn_ours: list[np.ndarray] = []
    for row in args.rows.split(","):
        t0 = time.monotonic()
        if row == "supervised":
            key = f"exact v{SOLVE_PATH_VERSION}"
        elif row == "combined":
            model_path = out / "models" / "ours.pt"
            if not model_path.is_file():
                raise SystemExit("bench_table1: --rows combined needs Ours (--rows ours) first")
            key = read_status(model_path)["checksum"] + f" v{SOLVE_PATH_VERSION} combined"
        else:
            model_path = train_motion(out, row, path_a, train_takes, args)
            encoder = train_encoder(out, row, model_path, path_a, train_takes, args)
            key = read_status(model_path)["checksum"] + f" {encoder.stat().st_mtime_ns}"
            key += f" v{SOLVE_PATH_VERSION}" + (" no-extras" if args.no_extras else "")
        cached = out / "rows" / f"{row}.json"
        if cached.is_file() and json.loads(cached.read_text()).get("key") == key:
            results[row] = json.loads(cached.read_text())
            continue
        if row == "supervised":
            schedule = Schedule().scaled(args.schedule_scale)
            res = supervised_rows(ds_a, ds_b, worn_ours or ours_transfers(), schedule)
            res["recordings"] = capture_scores(out, row, blend, held, takes, judge, [])
            res["seen"] = capture_scores(out, row, blend, training, takes, judge, [])
        elif row == "combined":
            clip_sets = {"held-out": held, "training": training}
            res = combined_scores(
                out, blend, clip_sets, takes, judge, model_path, ds_a, ds_b, args.schedule_scale
            )
        else:
            res = motion_row(
                out, row, model_path, encoder, blend, clips, takes, judge, worn_ours,
                extras=not args.no_extras,
            )  # fmt: skip
        res["key"] = key
        results[row] = res
        cached.parent.mkdir(exist_ok=True)
        cached.write_text(json.dumps(res, indent=1))
        print(f"  {NAMES[row]}: done in {time.monotonic() - t0:.0f} s", flush=True)
    speed = None
    if (
        "ours" in results and not args.no_extras
    ):  # timed afresh on every run (its caches are warm by now)
        encoder = out / "models" / "ours_encoder.pt"
        speed = capture_speed(out, blend, held[::SPEED_STEP], encoder)
    (out / "table1.json").write_text(json.dumps({**results, "speed": speed}, indent=1))
    _print(results, talking, args, speed)
    return 0


def motion_row(
    out, row, model_path, encoder, blend, clips, takes, judge, worn_ours, extras: bool = True
) -> dict:
    """Columns 1-3 of one motion-model row (and Ours's extra solves, unless not ``extras``)."""
    ds_a, ds_b, training, held = clips["A"], clips["B"], clips["training"], clips["held"]
    model = MotionModel.load(model_path, device="cpu")
    bundle = EncoderBundle.load(encoder)
    feats_a = dataset_features(ds_a, ft.MOTION, model)
    feats_b = dataset_features(ds_b, ft.MOTION, model)
    actors = [takes[v.stem] for v in held[::2]]  # every other held-out actor
    keep = worn_ours if row == "ours" else None
    with_encoder = ["--encoder", str(encoder)]
    res = {
        "iterations": model.iteration,
        "range": eq11(feats_b, feats_a[0], bundle.encode),
        "transfer": transfer_eq11(model, ds_b, actors, bundle.encode, feats_a[0], keep),
        "recordings": capture_scores(out, row, blend, held, takes, judge, with_encoder),
    }
    if row == "ours" and extras:
        res["direct"] = capture_scores(
            out, "ours_direct", blend, held, takes, judge, [*with_encoder, "--direct-keypoints"]
        )
        res["seen"] = capture_scores(out, row, blend, training, takes, judge, with_encoder)
        # Issue 22: what each part of equal footing adds, on both paths.
        res["footing"], res["footing_seconds"] = footing_scores(
            out, row, blend, held, takes, judge, encoder
        )
        res["footing_mesh"], _ = footing_scores(out, "supervised", blend, held, takes, judge, None)
    return res


def _print(results: dict, talking: set[str], args, speed: dict | None) -> None:
    print(
        f"\nTable 1 (ICT rig; motion models {args.iterations} steps, cpu preset; encoders "
        f"at {args.schedule_scale} of the paper's schedule)"
    )
    signals = " ".join(f"{s:>5s}" for s in SIGNALS)
    print(
        f"{'':16s} {'range of motion':^22s} | {'transfer onto actors':^22s} | "
        f"{'held-out recordings r':^23s} | {'talking (GRID) r':^23s}"
    )
    print(
        f"{'row':16s} {'full  upper  lower':^22s} | {'full  upper  lower':^22s} | {signals} | {signals}"
    )
    for row, res in results.items():
        if row == "combined":
            continue  # its own table, below
        rng = fmt(res["range"]) if res.get("range") else f"{'n/a':^22s}"
        tra = fmt(res["transfer"]) if res.get("transfer") else f"{'n/a':^22s}"
        rec = mean_scores(res["recordings"])
        talk = mean_scores(res["recordings"], talking)
        print(f"{NAMES[row]:16s} {rng:22s} | {tra:22s} | {fmt_r(rec)} | {fmt_r(talk)}")
    sup = results.get("supervised", {})
    if "found" in sup:
        found = sup["found"]
        print(
            f"(Supervised: the face mesh found a face on {found['range']:.0%} of the held-out "
            f"renders and {found['transfer']:.0%} of the transfers; eq. 11 on those)"
        )
    ours = results.get("ours")
    if ours and "footing" in ours:
        head = " ".join(f"{s:>5s}" for s in SIGNALS)
        print(f"\nEqual footing (issue 22): held-out recordings, mean r {head}")
        for path, parts in (
            ("landmark model", ours["footing"]),
            ("face mesh", ours["footing_mesh"]),
        ):
            for part, _, _ in FOOTING:
                print(f"  {path + ', ' + part:50s} {fmt_r(mean_scores(parts[part]))}")
        made = list((ours.get("footing_seconds") or {}).values())
        if made:
            print(
                f"  landmark model's prepare of a clip (`api.prepare`, the rig's keypoints "
                f"read or rendered): {min(made):.1f}-{max(made):.1f} s"
            )
    if speed:
        paths = list(next(iter(speed.values())))
        print("\nfpc capture from the video on a rig with warm caches, seconds (x face mesh):")
        print(f"  {'clip':24s} " + " | ".join(f"{p:>32s}" for p in paths))
        for clip, times in speed.items():
            cells = [f"{times[p]:22.1f} s ({times[p] / times[paths[0]]:4.2f}x)" for p in paths]
            print(f"  {clip:24s} " + " | ".join(cells))
    if "combined" in results:
        print_table(results["combined"], mean_scores, fmt, SIGNALS[:6])  # no iris or pose
    if ours and sup and "seen" in ours:
        print("\nOurs on real recordings, mean r " + " ".join(f"{s:>5s}" for s in SIGNALS))
        print(f"{'  held out, shifted detector':44s} {fmt_r(mean_scores(ours['recordings']))}")
        print(f"{'  held out, direct keypoints':44s} {fmt_r(mean_scores(ours['direct']))}")
        print(f"{'  training recordings, shifted':44s} {fmt_r(mean_scores(ours['seen']))}")
        print(f"{'  Supervised, held out':44s} {fmt_r(mean_scores(sup['recordings']))}")
        print(f"{'  Supervised, training recordings':44s} {fmt_r(mean_scores(sup['seen']))}")
        print("\nper clip (Ours shifted | Supervised)")
        for clip in sorted(ours["recordings"]) + sorted(ours["seen"]):
            a = ours["recordings"].get(clip) or ours["seen"].get(clip)
            b = sup["recordings"].get(clip) or sup["seen"].get(clip)
            held = "held out" if clip in ours["recordings"] else "training"
            if a and b:
                print(f"  {clip:30s} {held:9s} {fmt_r(a)} | {fmt_r(b)}")


if __name__ == "__main__":
    raise SystemExit(main())
