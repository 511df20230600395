"""The landmark model's keypoints of a take, timed: fp32 against bf16, one stream against
one per core (issue 22's capture speed on long clips).

For each clip (preprocessed once into ``--out/takes``) the take's keypoints are read
through the shifted detector (Sec. 5.4, the capture's default) and directly, in each
precision and stream count, one after the other, the fastest of ``--repeats`` runs. It
prints milliseconds a frame, the speed-up over fp32 in one stream, and how far the bf16
keypoints lie from the fp32 ones: the RMS difference over the keypoints' own spread
across the take, per region. For scale, the same figure for fp32 on frames changed by
one grey level at random (a sensor's least noise).

``--model``: a trained landmark model (``fpc train-motion``; default
``bench_out/table1/models/ours.pt`` when it exists). Without one, an untrained ``cpu``
preset network is timed (the same convolutions, so the same speed), and its keypoint
differences say little.

Usage: ``python bench/bench_keypoint_speed.py [--model M.pt] [--clips NAME ...]``
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_motion_matching import fpc  # noqa: E402
from run_all import machine_line  # noqa: E402

from fpc.core.motion.config import make_config  # noqa: E402
from fpc.core.motion.inference import MotionModel, native_bf16  # noqa: E402
from fpc.core.motion.model import MotionNetwork  # noqa: E402
from fpc.core.pipeline.takes import take_motion_features  # noqa: E402
from fpc.core.take.store import Take  # noqa: E402

CLIPS = ("liveportrait_d18", "liveportrait_d10")  # 216 and 448 frames


def spread_ratio(exact: dict, other: dict) -> dict[str, float]:
    """Region -> RMS of ``other - exact`` keypoints over the spread (std across frames) of
    ``exact``, both region -> ``(kp (T, k, 2), jac)``."""
    out = {}
    for region, (kp, _jac) in exact.items():
        diff = np.sqrt(((other[region][0] - kp) ** 2).mean(0)).mean()
        out[region] = float(diff / max(kp.std(0).mean(), 1e-12))
    return out


@contextlib.contextmanager
def grey_level_noise(seed: int = 0):
    """Every take frame the landmark model reads changed by -1, 0 or +1 grey level."""
    from fpc.core.motion import data

    rng, plain = np.random.default_rng(seed), data.iter_take_frames

    def noisy(*args, **kwargs):
        for frames, images, masks in plain(*args, **kwargs):
            step = rng.integers(-1, 2, images.shape)
            yield frames, np.clip(images.astype(np.int16) + step, 0, 255).astype(np.uint8), masks

    data.iter_take_frames = noisy
    try:
        yield
    finally:
        data.iter_take_frames = plain


def timed(
    take: Take, net: MotionNetwork, precision: str, streams: int, shifted: bool, repeats: int
):
    """(ms a frame, features): the fastest of ``repeats`` runs."""
    model = MotionModel(net, precision=precision)
    best, feats = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        frames, feats = take_motion_features(take, model, shifted=shifted, streams=streams)
        best = min(best, (time.perf_counter() - t0) / len(frames) * 1e3)
    return best, feats


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_out/keypoint_speed"))
    parser.add_argument("--data", type=Path, default=None, help="shared data (FPC_BENCH_DATA)")
    parser.add_argument("--model", type=Path, default=Path("bench_out/table1/models/ours.pt"))
    parser.add_argument("--clips", nargs="*", default=list(CLIPS))
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(argv)
    data = args.data or Path(os.environ.get("FPC_BENCH_DATA", HERE.parent.parent / "shared/data"))
    videos = {p.stem: p for p in (data / "videos").glob("*")} if (data / "videos").is_dir() else {}
    clips = [videos[c] for c in args.clips if c in videos]
    if not clips:
        print("bench_keypoint_speed: no shared clips (give --data or set FPC_BENCH_DATA); skipped")
        return 0
    torch.set_num_threads(args.threads)
    print(f"machine: {machine_line()}; torch {torch.__version__}, {args.threads} threads")
    if args.model.is_file():
        net = MotionModel.load(args.model, "cpu").net
        print(f"model: {args.model}")
    else:
        torch.manual_seed(0)
        net = MotionNetwork(make_config("cpu")).eval()
        print(f"model: none at {args.model}; an untrained cpu-preset network (speed only)")
    precisions = ["fp32", "bf16"] if native_bf16() else ["fp32"]
    if len(precisions) == 1:
        print("this CPU has no native bf16: fp32 only")
    runs = [(p, s) for p in precisions for s in (1, args.threads) if s == 1 or args.threads > 1]
    print(f"{'clip':18s} {'detector':9s} {'precision':9s} {'streams':>7s} {'ms/frame':>8s} "
          f"{'speed-up':>8s}  bf16 keypoints off by (RMS / spread): face mouth eyes")  # fmt: skip
    for video in clips:
        take_path = args.out / "takes" / f"{video.stem}.fpctake"
        if not (take_path / "take.json").is_file():
            fpc("preprocess", "--video", str(video), "--out", str(take_path))
        take = Take.open(take_path)
        for shifted in (True, False):
            base, exact = None, None
            for precision, streams in runs:
                ms, feats = timed(take, net, precision, streams, shifted, args.repeats)
                base, exact = (ms, feats) if base is None else (base, exact)
                off = ""
                if precision != "fp32":
                    r = spread_ratio(exact, feats)
                    eyes = (r["left_eye"] + r["right_eye"]) / 2
                    off = f"  {r['face']:.4f} {r['mouth']:.4f} {eyes:.4f}"
                kind = "shifted" if shifted else "direct"
                print(f"{video.stem:18s} {kind:9s} {precision:9s} {streams:7d} {ms:8.1f} "
                      f"{base / ms:7.2f}x{off}", flush=True)  # fmt: skip
            with grey_level_noise():
                _ms, feats = timed(take, net, "fp32", args.threads, shifted, 1)
            r = spread_ratio(exact, feats)
            eyes = (r["left_eye"] + r["right_eye"]) / 2
            print(f"{'':18s} {kind:9s} fp32, input +-1 grey level: keypoints off by "
                  f"{r['face']:.4f} {r['mouth']:.4f} {eyes:.4f}", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
