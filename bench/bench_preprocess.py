"""Take preprocessing throughput: frames per second, face mesh vs Haar, helmet vs free.

Runs ``core.take.preprocess.preprocess_take`` on the shared recordings (``videos/`` of
``$FPC_BENCH_DATA`` or ``--data``; skipped cleanly when absent) with the default face
mesh and with the Haar fallback, in both modes, and prints one row per (clip, detector,
mode): frames, faces detected / examined, preprocessing
frames per second (detection + crops + masks, whole take), and the rate of
``iter_faces`` (re-reading the video into 256 px masked model inputs). Contact sheets
with mask outlines go to ``--out``.

Usage: ``python bench/bench_preprocess.py [--out DIR] [--data DIR] [--clips N] [--threads 1]``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run_all import machine_line  # noqa: E402


def _videos(data: str | None) -> list[Path]:
    roots = [Path(data)] if data else []
    if os.environ.get("FPC_BENCH_DATA"):
        roots.append(Path(os.environ["FPC_BENCH_DATA"]))
    roots.append(HERE.parent.parent / "shared" / "data")
    for root in roots:
        folder = root / "videos"
        if folder.is_dir():
            return sorted(
                p for p in folder.iterdir() if p.suffix.lower() in (".mp4", ".mpg", ".flv")
            )
    return []


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="folder for takes and sheets")
    parser.add_argument("--data", default=None, help="shared data folder (has videos/)")
    parser.add_argument("--clips", type=int, default=0, help="only the first N clips (0: all)")
    parser.add_argument("--threads", type=int, default=1, help="OpenCV threads")
    args = parser.parse_args(argv)
    import cv2

    from fpc.core.common.images import write_png
    from fpc.core.take.preprocess import preprocess_take
    from fpc.core.take.store import contact_sheet, iter_faces

    cv2.setNumThreads(args.threads)
    print(f"machine: {machine_line()}; OpenCV threads {args.threads}")
    videos = _videos(args.data)
    if not videos:
        print("skipped: shared recordings not found (set FPC_BENCH_DATA or --data)")
        return 0
    if args.clips:
        videos = videos[: args.clips]
    out = args.out or Path(tempfile.mkdtemp(prefix="fpc-bench-preprocess-"))
    out.mkdir(parents=True, exist_ok=True)
    header = (
        f"{'clip':32} {'detect':6} {'mode':6} {'frames':>6} {'faces':>9} {'prep fps':>9} "
        f"{'iter fps':>9}"
    )
    print(header)
    print("-" * len(header))
    runs = [(d, m) for d in ("mesh", "haar") for m in ("helmet", "free")]
    totals: dict[tuple[str, str], list[float]] = {run: [0, 0.0] for run in runs}
    for video in videos:
        for detector, mode in runs:
            folder = out / f"{video.stem}.{detector}.{mode}.fpctake"
            for stale in ("take.json", "take.npz", "detect.partial.npz"):
                (folder / stale).unlink(missing_ok=True)
            started = time.perf_counter()
            take = preprocess_take(video, folder, helmet=mode == "helmet", detector=detector)
            prep = time.perf_counter() - started
            started = time.perf_counter()
            streamed = sum(len(idx) for idx, _, _ in iter_faces(take, batch=32))
            stream = time.perf_counter() - started
            s = take.summary
            print(
                f"{video.name:32} {detector:6} {mode:6} {take.frame_count:6d} "
                f"{s['detected']:>4}/{s['examined']:<4} {take.frame_count / prep:9.1f} "
                f"{streamed / max(stream, 1e-9):9.1f}",
                flush=True,
            )
            totals[detector, mode][0] += take.frame_count
            totals[detector, mode][1] += prep
            write_png(out / f"{video.stem}.{detector}.{mode}.png", contact_sheet(take, count=8))
    fps = {run: frames / seconds for run, (frames, seconds) in totals.items()}
    for (detector, mode), (frames, seconds) in totals.items():
        print(
            f"overall {detector} {mode}: {frames:.0f} frames in {seconds:.1f} s = "
            f"{fps[detector, mode]:.1f} fps"
        )
    print(
        f"face mesh / Haar speed, free camera: {fps['mesh', 'free'] / fps['haar', 'free']:.2f}x; "
        f"takes and sheets in {out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
