"""The solve: GP interpolation vs linear-in-time, and bulk F-curve writing vs per-key inserts.

1. Weight error on ICT-FaceKit (exact landmarks from the npz, see bench_matching): a
   held-out identity performs a random walk between random sparse poses and two acted
   takes (expressions that build from neutral, hold and release). For each keyframe
   suggestion (uniform 1/s, snapped, farthest point) the GP solves (eq. 7-8 as in the
   paper, with the neutral anchor, sigma factors, the linear trend) run with the TRUE
   weights at the keyframes (interpolation error alone) and with automatic picks,
   beside linear interpolation in time of the true keyframe weights. Encoders are
   trained on the training identities with a short schedule.
2. Writing 10,000 frames x 53 keys as shape-key F-curves in Blender 5:
   ``keyframe_points.add(n) + foreach_set("co")`` (``fpc_addon.fcurves``) against
   ``keyframe_points.insert`` per key (timed on a slice and extrapolated when slow).

Usage: ``python bench/bench_solve.py [--out DIR] [--data DIR]``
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


def _walk(poses: np.ndarray, frames: int, rng: np.random.Generator) -> np.ndarray:
    out: list[np.ndarray] = []
    a = poses[rng.integers(len(poses))]
    while len(out) < frames:
        b = poses[rng.integers(len(poses))]
        s = np.linspace(0, 1, int(rng.integers(10, 20)), endpoint=False)
        s = s * s * (3 - 2 * s)
        out.extend(a[None] * (1 - s[:, None]) + b[None] * s[:, None])
        out.extend([b] * int(rng.integers(3, 8)))
        a = b
    return np.asarray(out[:frames], np.float32)


def _legacy_sigma(codes: np.ndarray) -> float:
    """The sigma heuristic before it merged repeated keyframe codes (for the 'before' row)."""
    from fpc.core.expression.matching import pairwise_distances

    d = pairwise_distances(codes, codes)
    np.fill_diagonal(d, np.inf)
    nearest = d.min(axis=1)
    nearest = nearest[nearest > 1e-9]
    med = float(np.median(nearest)) if len(nearest) else 0.0
    return med if med > 1e-9 else 1.0


SOLVERS = {
    # name: (solve keyword arguments, sigma factor, legacy sigma)
    "before (eq.7-8, old sigma)": ({}, 1.0, True),
    "eq.7-8": ({}, 1.0, False),
    "eq.7-8 + neutral (default)": ({"neutral": True}, 1.0, False),
    "  sigma x0.5": ({"neutral": True}, 0.5, False),
    "  sigma x2": ({"neutral": True}, 2.0, False),
    "+ neutral + linear trend": ({"neutral": True, "trend": True}, 1.0, False),
}


def gp_vs_linear(npz: Path, scale: float) -> list[dict]:
    """Weight MAE per (keyframe suggestion, solver, key weights), averaged over
    performances of a held-out identity: an old-style random walk between poses and two
    acted takes (build, hold, release from neutral; fpc_addon.demo_solve)."""
    import torch
    from bench_matching import ict_landmarks

    from fpc.core.expression import features as ft
    from fpc.core.expression.training import Schedule, train_expression_encoders
    from fpc.core.rig.spec import RigSpec
    from fpc.core.solve import gp as gp_solve
    from fpc.core.solve import keyframes as kf
    from fpc.fpc_addon.demo import acted_performance

    torch.set_num_threads(1)
    rng = np.random.default_rng(1)
    train, frames, fps, halves = 10, 480, 24, ("upper", "lower")
    names, pose_bank, lms = ict_landmarks(npz, train + 1, 600)
    rig = RigSpec.from_names(names)

    def features(lm: np.ndarray):
        crop = ft.crop_landmarks(lm.astype(np.float32))
        return ft.relative_to_median(ft.features_from_landmarks(crop, 256))

    bundle = train_expression_encoders(
        [features(lm[1:]) for lm in lms[:train]], Schedule().scaled(scale)
    )
    with np.load(npz, allow_pickle=False) as data:
        expr = data["expression_deltas"][:, data["landmarks68"]].astype(np.float64)
    # the library: neutral + 40 poses on training identity 0 (the target rig)
    library = np.vstack([np.zeros((1, len(names))), pose_bank[:40]]).astype(np.float32)
    lib_feats = features(lms[0, :41])
    lib_codes = {h: bundle.encode(lib_feats, h) for h in halves}
    neutral = {h: lib_codes[h][0] for h in halves}
    masks = {h: rig.half_mask(h) for h in halves}
    # landmarks are linear in the weights, and bench_matching's projection is affine
    # (px = s * (x, -y) + offset, the same for every identity): build the performances
    # from the held-out identity's neutral landmarks
    neutral_px = lms[train, 0].astype(np.float64)
    s = _projection_scale(npz)
    performances = {"walk": _walk(pose_bank[:40], frames, rng)}
    for seed in (0, 1):
        performances[f"acted{seed}"] = acted_performance(pose_bank[:40], frames / fps, fps, seed)[0]
    table: dict[tuple, list[float]] = {}
    for truth in performances.values():
        perf = neutral_px[None] + np.einsum("tm,mvd->tvd", truth, expr[..., :2]) * np.array([s, -s])
        codes = {h: bundle.encode(features(perf), h) for h in halves}
        both = np.concatenate([codes[h] for h in halves], 1)
        suggestions = {
            "uniform 1/s": kf.uniform_keyframes(frames, fps),
            "uniform 1/s, snapped (default)": kf.suggest_keyframes(codes, fps, neutral=neutral),
            "farthest point (1/s)": kf.farthest_point_keyframes(
                both, frames // fps + 1, fps, reference=np.concatenate([neutral[h] for h in halves])
            ),
        }
        table.setdefault(("all-neutral", "", ""), []).append(float(np.abs(truth).mean()))
        for method, key_frames in suggestions.items():
            picked = kf.auto_keyframes(
                key_frames, codes, lib_codes, library, [str(j) for j in range(len(library))], masks
            )
            true_keys = [
                kf.Keyframe(int(f), {h: kf.Pick("truth", truth[f]) for h in halves})
                for f in key_frames
            ]
            lin = gp_solve.linear_in_time(key_frames, truth[key_frames], frames)
            table.setdefault((method, "linear in time", "true"), []).append(
                float(np.abs(lin - truth).mean())
            )
            for solver, (options, factor, legacy) in SOLVERS.items():
                options = {k: neutral if k == "neutral" else v for k, v in options.items()}
                for keys_kind, kfs in (("true", true_keys), ("auto", picked)):
                    sigma = {}
                    for h in halves:
                        kc = codes[h][key_frames]
                        if "neutral" in options:
                            kc = np.vstack([neutral[h][None], kc])
                        sigma[h] = factor * (
                            _legacy_sigma(kc) if legacy else gp_solve.default_sigma(kc)
                        )
                    w = gp_solve.solve(codes, kfs, rig, sigma, **options).weights
                    table.setdefault((method, solver, keys_kind), []).append(
                        float(np.abs(w - truth).mean())
                    )
    return [
        {
            "keyframes": k[0],
            "solver": k[1],
            "key_weights": k[2],
            "mae": float(np.mean(v)),
            "per_performance": v,
        }
        for k, v in table.items()
    ]


def _projection_scale(npz: Path, size: int = 256) -> float:
    with np.load(npz, allow_pickle=False) as data:
        neutral = data["neutral"][data["landmarks68"]].astype(np.float64)
    lo, hi = neutral[:, :2].min(0), neutral[:, :2].max(0)
    return 0.55 * size / float((hi - lo).max())


def fcurve_timing(frames: int = 10000, keys: int = 53, insert_frames: int = 200) -> dict:
    import bpy

    from fpc.fpc_addon.bpy_io.fcurves import write_shape_key_action

    bpy.ops.wm.read_factory_settings(use_empty=True)
    mesh = bpy.data.meshes.new("Bench")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("Bench", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.shape_key_add(name="Basis")
    names = [f"key_{j:02d}" for j in range(keys)]
    for n in names:
        obj.shape_key_add(name=n).value = 0.0
    key = obj.data.shape_keys
    weights = np.random.default_rng(0).random((frames, keys)).astype(np.float32)
    started = time.perf_counter()
    write_shape_key_action(key, names, weights, 1, "bulk")
    bulk = time.perf_counter() - started
    # per-key inserts on a slice of the frames (the full run takes far longer)
    started = time.perf_counter()
    for j, n in enumerate(names):
        block = key.key_blocks[n]
        for t in range(insert_frames):
            block.value = float(weights[t, j])
            block.keyframe_insert("value", frame=1 + t)
    sliced = time.perf_counter() - started
    return {
        "frames": frames,
        "keys": keys,
        "foreach_set_s": bulk,
        "insert_frames_timed": insert_frames,
        "insert_s_timed": sliced,
        "insert_s_extrapolated": sliced * frames / insert_frames,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--data", default=None)
    parser.add_argument("--scale", type=float, default=0.1, help="fraction of the 60k schedule")
    args = parser.parse_args(argv)
    import ict_rig

    print(f"machine: {machine_line()}")
    report: dict = {}
    npz = ict_rig.find_npz(args.data)
    if npz is None:
        print("GP vs linear: skipped (ICT-FaceKit data not found; set FPC_BENCH_DATA or --data)")
    else:
        rows = gp_vs_linear(npz, args.scale)
        print(
            "weight MAE vs truth (ICT, held-out identity performs; 480 frames @ 24 fps; mean "
            "over a random walk and two acted takes); key weights: true = the true weights at "
            "the keyframes (interpolation error only), auto = top proposal (eq. 6) per half"
        )
        print(f"{'keyframes':<32} {'solver':<28} {'keys':>5} {'MAE':>8}   per performance")
        for r in rows:
            per = " ".join(f"{v:.4f}" for v in r["per_performance"])
            print(
                f"{r['keyframes']:<32} {r['solver']:<28} {r['key_weights']:>5} {r['mae']:>8.4f}"
                f"   {per}"
            )
        report["gp_vs_linear"] = rows
    timing = fcurve_timing()
    report["fcurves"] = timing
    print(f"F-curves, {timing['frames']} frames x {timing['keys']} keys:")
    print(f"  keyframe_points.add + foreach_set: {timing['foreach_set_s']:.3f} s")
    print(
        f"  keyframe_insert per key: {timing['insert_s_timed']:.2f} s for {timing['insert_frames_timed']} "
        f"frames -> {timing['insert_s_extrapolated']:.1f} s extrapolated "
        f"({timing['insert_s_extrapolated'] / max(timing['foreach_set_s'], 1e-9):.0f}x slower)"
    )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "solve.json").write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
