"""Expression matching accuracy (eq. 11) on ICT-FaceKit identities held out of training.

Exact 68 landmarks come straight from the ICT npz in numpy (neutral + identity modes +
expression deltas at the landmark vertices, orthographic front view, a fixed camera for
all identities). Identity 0 is the generic face (the target rig); identities 1.. draw
their 100 PCA weights from N(0, 1). Poses are random sparse combinations of 2-7 keys.
The encoders train on the first identities; eq. 11 is measured for every held-out
identity (queries) against the target (candidates), with Gaussian landmark noise
(``--noise-px``, default 1 px of 256: without it the ICT rig's shared expression deltas
make every method near-perfect), beside nearest neighbour on raw
landmarks (each identity centred and scaled by its own neutral: a strong baseline on
exact geometry) and on the same median-relative features the encoder sees.

Usage: ``python bench/bench_matching.py [--out DIR] [--data DIR] [--scale 0.2]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run_all import machine_line  # noqa: E402


def ict_landmarks(npz: Path, identities: int, poses: int, seed: int = 0, size: int = 256):
    """``(names, weights (S, 53), landmarks (I, S+1, 68, 2) px)``; sample 0 is neutral."""
    with np.load(npz, allow_pickle=False) as data:
        idx = data["landmarks68"]
        neutral = data["neutral"][idx].astype(np.float64)
        expr = data["expression_deltas"][:, idx].astype(np.float64)
        ident = data["identity_deltas"][:, idx].astype(np.float64)
        names = [str(n) for n in data["expression_names"]]
    rng = np.random.default_rng(seed)
    m = len(names)
    weights = np.zeros((poses, m))
    for s in range(poses):
        keys = rng.choice(m, size=int(rng.integers(2, 8)), replace=False)
        weights[s, keys] = rng.uniform(0.2, 1.0, len(keys))
    weights = np.vstack([np.zeros((1, m)), weights])
    lo, hi = neutral[:, :2].min(0), neutral[:, :2].max(0)
    centre, scale = (lo + hi) / 2, 0.55 * size / float((hi - lo).max())
    out = []
    for i in range(identities):
        w_id = np.zeros(len(ident)) if i == 0 else rng.normal(0, 1, len(ident))
        shape = neutral + np.einsum("k,kvd->vd", w_id, ident)
        verts = shape[None] + np.einsum("sm,mvd->svd", weights, expr)
        px = np.stack(
            [
                (verts[..., 0] - centre[0]) * scale + size / 2,
                -(verts[..., 1] - centre[1]) * scale + size / 2,
            ],
            -1,
        )
        out.append(px.astype(np.float32))
    return names, weights[1:].astype(np.float32), np.stack(out)


def main(argv: list[str] | None = None) -> int:
    import torch

    from fpc.core.common.regions import HALF_REGIONS, REGION_LANDMARKS
    from fpc.core.expression import features as ft
    from fpc.core.expression.matching import matching_accuracy, neutral_normalised
    from fpc.core.expression.training import Schedule, train_expression_encoders
    from fpc.core.rig.spec import RigSpec

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--data", default=None)
    parser.add_argument("--train", type=int, default=14, help="training identities")
    parser.add_argument("--held-out", type=int, default=4)
    parser.add_argument("--poses", type=int, default=1000)
    parser.add_argument("--scale", type=float, default=0.15, help="fraction of the 60k schedule")
    parser.add_argument(
        "--noise-px",
        type=float,
        default=1.0,
        help="Gaussian noise (px of 256) on every landmark, as a detector would add",
    )
    parser.add_argument(
        "--latent-weight",
        type=float,
        default=Schedule.latent_weight,
        help="weight of eq. 5's latent term (1: the paper; 0: reconstruction only, the default)",
    )
    args = parser.parse_args(argv)
    import ict_rig

    npz = ict_rig.find_npz(args.data)
    print(f"machine: {machine_line()}")
    if npz is None:
        print("skipped: ICT-FaceKit data not found (set FPC_BENCH_DATA or --data)")
        return 0
    torch.set_num_threads(1)
    n_id = args.train + args.held_out
    names, weights, lms = ict_landmarks(npz, n_id, args.poses)
    noise = np.random.default_rng(7).normal(0.0, args.noise_px, lms.shape).astype(np.float32)
    lms = lms + noise
    rig = RigSpec.from_names(names)
    # drop the neutral sample 0 from the sequences (it is only the baseline's reference)
    feats = [
        ft.relative_to_median(ft.features_from_landmarks(ft.crop_landmarks(lm[1:]), 256))
        for lm in lms
    ]
    held = range(args.train, n_id)
    rows = []
    for jitter in (True, False):
        schedule = Schedule(jitter=jitter, latent_weight=args.latent_weight).scaled(args.scale)
        started = time.monotonic()
        bundle = train_expression_encoders(feats[: args.train], schedule)
        seconds = time.monotonic() - started
        for half in ("full", "upper", "lower"):
            subset = np.arange(args.poses)
            if half != "full":  # poses that move this half (others are all-equal there)
                subset = np.flatnonzero(np.abs(weights[:, rig.half_mask(half)]).sum(1) > 0.1)
            codes = [bundle.encode(ft.select(f, subset), half) for f in feats]
            enc = np.mean([matching_accuracy(codes[q], codes[0]) for q in held])
            idx = [i for r in HALF_REGIONS[half] for i in REGION_LANDMARKS[r]]
            raw = [neutral_normalised(lm[1:][subset][:, idx], lm[0, idx]) for lm in lms]
            base = np.mean([matching_accuracy(raw[q], raw[0]) for q in held])
            rel = [ft.flatten_features(ft.select(f, subset), HALF_REGIONS[half]) for f in feats]
            base_rel = np.mean([matching_accuracy(rel[q], rel[0]) for q in held])
            rows.append(
                (jitter, schedule.iterations, seconds, half, len(subset), enc, base, base_rel)
            )
    print(
        f"eq. 11 (mean normalised rank, lower is better, chance 0.5): {args.held_out} held-out "
        f"ICT identities -> generic target, {args.train} training identities, {args.poses} "
        f"random poses of 2-7 keys, exact 68 landmarks + N(0, {args.noise_px} px) noise"
    )
    print(
        f"{'jitter':>6} {'iters':>6} {'train s':>8} {'model':>6} {'poses':>6} {'encoder':>8} {'raw NN':>7} {'rel NN':>7}"
    )
    for j, it, sec, half, n, enc, base, rel in rows:
        print(
            f"{str(j):>6} {it:>6} {sec:>8.1f} {half:>6} {n:>6} {enc:>8.3f} {base:>7.3f} {rel:>7.3f}"
        )
    print(
        "raw NN: landmarks centred/scaled by each identity's true neutral; rel NN: the encoder's input"
    )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        keys = ("jitter", "iterations", "train_s", "model", "poses", "encoder", "raw_nn", "rel_nn")
        (args.out / "matching.json").write_text(
            json.dumps([dict(zip(keys, r, strict=True)) for r in rows], indent=1)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
