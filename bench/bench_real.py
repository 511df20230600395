"""Real recordings: does the default ``fpc capture`` follow the actor?

For each clip in ``--videos`` (default: the shared videos), ``fpc capture`` solves it on a
rig (the built-in sample head, or ``--rig ict`` the ICT-FaceKit identities from the shared
data), and the solved weights are compared frame by frame (Pearson r) with what an
independent detector (dlib's 68 points, :mod:`judge`, not used by FPC) measures on the
same video: ``jawOpen`` with the lip gap, ``eyeBlink`` with lid closure, brow keys with
brow height, ``mouthSmile`` with mouth width. A flat or unrelated animation scores 0.

Also printed: the same geometric signals measured on FPC's own face-mesh landmarks
(the ceiling the landmarks allow), and the capture's timings.

Usage: ``python bench/bench_real.py [--videos DIR] [--rig sample|ict] [--out DIR]``
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from judge import REPORT_NAMES, Judge, JudgeUnavailable, correlation, score, signals  # noqa: E402
from run_all import machine_line  # noqa: E402

VIDEO_SUFFIXES = (".mp4", ".mpg", ".flv", ".avi", ".mov", ".mkv", ".webm")


def _videos(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)


def _default_videos() -> Path | None:
    env = os.environ.get("FPC_BENCH_DATA")
    for base in ([Path(env)] if env else []) + [HERE.parent.parent / "shared" / "data"]:
        if (base / "videos").is_dir():
            return base / "videos"
    return None


def _rig(out: Path, kind: str) -> Path:
    """A .blend with the bench rig (made once)."""
    blend = out / f"rig_{kind}.blend"
    if blend.is_file():
        return blend
    import bpy

    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig

    if kind == "sample":
        save_sample_rig(blend, identities=8)
        return blend
    from ict_rig import build_ict_identities, find_npz

    npz = find_npz()
    if npz is None:
        raise SystemExit("--rig ict needs the shared ICT-FaceKit npz (FPC_BENCH_DATA)")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    objects = build_ict_identities(npz, 6)
    for i, obj in enumerate(objects):
        obj["fpc_identity"] = i
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    return blend


def _mesh_ceiling(take_dir: Path, judge_lm: np.ndarray) -> dict:
    """r between the judge's signals and the same signals on FPC's own landmarks."""
    from fpc.core.pipeline.takes import take_motion
    from fpc.core.take.store import Take

    own = signals(take_motion(Take.open(take_dir)).landmarks)
    ref = signals(judge_lm)
    n = min(len(judge_lm), len(own["lip_gap"]))
    return {REPORT_NAMES[k]: correlation(ref[k][:n], own[k][:n]) for k in ref}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--videos", type=Path, default=None)
    parser.add_argument("--rig", choices=("sample", "ict"), default="sample")
    parser.add_argument("--out", type=Path, default=Path("bench_out/real"))
    parser.add_argument(
        "--extra", default="", help='extra `fpc capture` options, one string: "--no-filter"'
    )
    args = parser.parse_args(argv)
    folder = args.videos or _default_videos()
    if folder is None or not folder.is_dir():
        print("bench_real: no videos (give --videos DIR or set FPC_BENCH_DATA); skipped")
        return 0
    try:
        judge = Judge()
    except JudgeUnavailable as exc:
        print(f"bench_real: {exc}; skipped")
        return 0
    from fpc.core.solve.export import read_weights_json
    from fpc.fpc_addon.cli import main as cli

    args.out.mkdir(parents=True, exist_ok=True)
    blend = _rig(args.out.resolve(), args.rig)
    print(f"machine: {machine_line()}")
    print(f"rig: {args.rig}; videos: {folder}")
    rows = {}
    for video in _videos(folder):
        clip = video.stem
        weights_path = args.out / f"{clip}.json"
        started = time.monotonic()
        code = cli.main(
            ["capture", "--blend", str(blend), "--video", str(video), "--json", str(weights_path)]
            + ["--take", str(args.out / f"{clip}.fpctake"), "--cache", str(args.out / "cache")]
            + ["--overwrite"]  # the bench's own outputs of an earlier run
            + shlex.split(args.extra)
        )
        seconds = time.monotonic() - started
        if code != 0:
            rows[clip] = {"error": code}
            continue
        names, _start, _fps, weights = read_weights_json(weights_path)
        judge_lm = judge.cached_video_landmarks(video, args.out / f"{clip}.judge.npy")
        rows[clip] = {
            "frames": int(len(weights)),
            "judge_faces": int(np.isfinite(judge_lm[:, 0, 0]).sum()),
            "solve": score(weights, names, judge_lm),
            "landmarks": _mesh_ceiling(args.out / f"{clip}.fpctake", judge_lm),
            "capture_s": round(seconds, 1),
        }
    _print(rows)
    (args.out / f"real_{args.rig}.json").write_text(json.dumps(rows, indent=1))
    return 0


def _print(rows: dict) -> None:
    cols = list(REPORT_NAMES.values())
    print("\nr with the independent detector (solve | same signals on FPC's landmarks)")
    print(f"{'clip':32s} " + " ".join(f"{c:>13s}" for c in cols) + "  capture")
    means = {c: [] for c in cols}
    ceil = {c: [] for c in cols}
    for clip, row in rows.items():
        if "error" in row:
            print(f"{clip:32s} failed (exit {row['error']})")
            continue
        cells = []
        for c in cols:
            r, g = row["solve"][c], row["landmarks"][c]
            means[c].append(r)
            ceil[c].append(g)
            cells.append(f"{r:6.2f} |{g:5.2f}")
        print(
            f"{clip:32s} " + " ".join(f"{x:>13s}" for x in cells) + f"  {row['capture_s']:5.1f} s"
        )
    print(
        f"{'mean':32s} "
        + " ".join(
            f"{np.nanmean(means[c]):6.2f} |{np.nanmean(ceil[c]):5.2f}".rjust(13) for c in cols
        )
    )


if __name__ == "__main__":
    raise SystemExit(main())
