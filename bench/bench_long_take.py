"""Long takes: ``fpc capture`` of the shipped GRID clip looped to ``--minutes`` of 1080p
video, one length after another: frames per second, peak resident memory of the capture
process and its growth per frame between the lengths, measured side by side.

The clip (75 frames, 360x288) is played forward and back and scaled into a 1920x1080
frame (letterboxed). A short warm-up capture trains the sample rig's encoder first, so the
measured runs all read it from the cache. The default is the issue's hour at 25 fps
(90,000 frames on 2 cores: about 17 minutes to write the video once, 1.5 GB, kept for the
next run; about 20 minutes to capture it, with 0.6 GB of take); ``--minutes 2 6`` gives a
quick look at the growth.

usage: python bench/bench_long_take.py --out DIR [--minutes 60 ...] [--fps 25]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

SIZE = (1920, 1080)


def looped_frames(count: int, size: tuple[int, int] = SIZE):
    """``count`` BGR frames of the shipped clip, played forward and back, scaled into
    ``size`` (width, height; default 1080p), letterboxed."""
    import cv2
    import numpy as np

    from fpc.fpc_addon.demo_real import SAMPLE_VIDEO

    source = cv2.VideoCapture(str(SAMPLE_VIDEO))
    clip = []
    while True:
        ok, frame = source.read()
        if not ok:
            break
        clip.append(frame)
    height = size[1]
    width = round(clip[0].shape[1] * height / clip[0].shape[0])
    pad = (size[0] - width) // 2
    big = []
    for frame in clip:
        canvas = np.zeros((size[1], size[0], 3), np.uint8)
        canvas[:, pad : pad + width] = cv2.resize(frame, (width, height), cv2.INTER_LINEAR)
        big.append(canvas)
    cycle = big + big[-2:0:-1]
    for t in range(count):
        yield cycle[t % len(cycle)]


def write_take(path: Path, frames: int, fps: float, size: tuple[int, int] = SIZE) -> Path:
    """An mp4 of ``frames`` looped frames at ``size`` (default 1080p; kept and reused when
    it is complete)."""
    import cv2

    if path.is_file():
        check = cv2.VideoCapture(str(path))
        if int(check.get(cv2.CAP_PROP_FRAME_COUNT)) == frames:
            return path
    tmp = path.with_suffix(".partial.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    for frame in looped_frames(frames, size):
        writer.write(frame)
    writer.release()
    os.replace(tmp, path)
    return path


def capture(video: Path, rig: Path, out: Path) -> dict:
    """``fpc capture`` of ``video`` in a child process, its take made afresh: wall
    seconds, the child's peak resident memory and the step timings it printed."""
    import shutil

    shutil.rmtree(out / f"{video.stem}.fpctake", ignore_errors=True)
    command = [sys.executable, "-m", "fpc.fpc_addon.cli", "capture", "--blend", str(rig)]
    command += ["--video", str(video), "--json", str(out / f"{video.stem}.json")]
    command += ["--take", str(out / f"{video.stem}.fpctake"), "--cache", str(out / "cache")]
    command += ["--overwrite"]
    env = dict(os.environ, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "2"))
    started = time.monotonic()
    child = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    output = child.stdout.read().decode(errors="replace")
    _, status, usage = os.wait4(child.pid, 0)
    seconds = time.monotonic() - started
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"fpc capture of {video} failed:\n{output[-2000:]}")
    timings = {k: float(v) for k, v in re.findall(r"(\w+) ([\d.]+) s", output.splitlines()[-1])}
    return {"seconds": seconds, "peak_rss_mb": usage.ru_maxrss / 1024, "timings": timings}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_out/long_take"))
    parser.add_argument("--minutes", type=float, nargs="+", default=[60.0])
    parser.add_argument("--fps", type=float, default=25.0)
    args = parser.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    rig = out / "sample_rig.blend"
    if not rig.is_file():
        from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig

        save_sample_rig(rig, identities=8)
    warm = write_take(out / "warmup.mp4", 25, args.fps)
    capture(warm, rig, out)  # trains and caches the rig's encoder
    rows = []
    for minutes in sorted(args.minutes):
        frames = round(minutes * 60 * args.fps)
        video = write_take(out / f"take_{frames}.mp4", frames, args.fps)
        run = capture(video, rig, out)
        run.update(minutes=minutes, frames=frames, fps=frames / run["seconds"])
        rows.append(run)
        print(
            f"long_take: {minutes:g} min ({frames} frames 1080p): {run['seconds']:.0f} s, "
            f"{run['fps']:.1f} frames/s, peak {run['peak_rss_mb']:.0f} MB "
            f"(preprocess {run['timings'].get('preprocess', float('nan')):.0f} s, solve "
            f"{run['timings'].get('solve', float('nan')):.1f} s)",
            flush=True,
        )
    print("\n| minutes | frames | frames/s | peak RSS (MB) | growth (kB a frame) |")
    print("|---|---|---|---|---|")
    for i, run in enumerate(rows):
        growth = ""
        if i:
            first = rows[0]
            kb = (
                1024
                * (run["peak_rss_mb"] - first["peak_rss_mb"])
                / (run["frames"] - first["frames"])
            )
            growth = f"{kb:.1f}"
        print(
            f"| {run['minutes']:g} | {run['frames']} | {run['fps']:.1f} | "
            f"{run['peak_rss_mb']:.0f} | {growth} |"
        )
    (out / "long_take.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
