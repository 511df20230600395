"""Rendering throughput: images per second of ``render_poses`` per rig and engine.

Renders augmented built-in poses on the sample rig (``fpc_addon.sample_rig``) and on
the ICT-FaceKit rig (``bench/ict_rig.py``; skipped when the shared data is absent),
with Workbench and Cycles, and prints one table row per (rig, engine): the first
image's latency (scene/shader set-up included) and the steady rate over the rest.

Usage: ``python bench/bench_render.py [--out DIR] [--data DIR] [--size 256] [--images 16]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run_all import machine_line  # noqa: E402


def _sample_rig(identities: int):
    try:
        from fpc.fpc_addon.bpy_io.sample_rig import build_sample_rig
    except ImportError:
        return None, "fpc_addon.sample_rig not available"
    return build_sample_rig(identities=identities, seed=0), ""


def _ict_rig(identities: int, data: str | None):
    import ict_rig

    npz = ict_rig.find_npz(data)
    if npz is None:
        return None, "ICT-FaceKit data not found (set FPC_BENCH_DATA or --data)"
    return ict_rig.build_ict_identities(npz, identities), ""


def _bench(objects, engine: str, args, out: Path) -> dict:
    from fpc.core.rig.poses import augment
    from fpc.fpc_addon.bpy_io import rig as rig_io
    from fpc.fpc_addon.bpy_io.poses import resolve_pose_library
    from fpc.fpc_addon.render.scene import frame_camera, render_poses

    spec = rig_io.rig_spec_from_object(objects[0])
    library, _ = resolve_pose_library("builtin", spec.key_names)
    count = max(args.images // len(objects), 2)
    poses, _ = augment(library.weights, spec, count, seed=0)
    framing = frame_camera(objects[0])
    kw = dict(size=args.size, engine=engine, camera=framing, cycles_samples=args.cycles_samples)
    t0 = time.perf_counter()
    render_poses(
        objects[:1], poses[:1], spec.key_names, out / "first", name_pattern="{:05d}.png", **kw
    )
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    lm = render_poses(objects, poses, spec.key_names, out / engine, **kw)
    elapsed = time.perf_counter() - t0
    n = len(objects) * len(poses)
    inside = np.isfinite(lm) & (lm >= 0) & (lm <= args.size)
    return {
        "engine": engine,
        "images": n,
        "first_s": first,
        "rate": n / elapsed,
        "s_per_image": elapsed / n,
        "landmarks_inside": float(inside.all(axis=-1).mean()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="keep the images here")
    parser.add_argument("--data", default=None, help="shared data folder (FPC_BENCH_DATA)")
    parser.add_argument("--size", type=int, default=256, help="image side in px")
    parser.add_argument("--images", type=int, default=16, help="images per rig and engine")
    parser.add_argument("--identities", type=int, default=2, help="identities per rig")
    parser.add_argument("--cycles-samples", type=int, default=16)
    parser.add_argument("--engines", default="workbench,cycles")
    parser.add_argument("--skip-ict", action="store_true")
    args = parser.parse_args(argv)

    import bpy

    print(f"machine: {machine_line()}")
    print(
        f"render bench: {args.size} px, {args.images} images per row, "
        f"{args.identities} identities, Cycles {args.cycles_samples} samples (CPU, no denoise)"
    )
    rigs = [("sample", lambda: _sample_rig(args.identities))]
    if not args.skip_ict:
        rigs.append(("ict-facekit", lambda: _ict_rig(args.identities, args.data)))
    header = f"{'rig':<12} {'verts':>7} {'engine':<10} {'images':>6} {'first s':>8} {'img/s':>7} {'s/img':>7} {'lm in':>6}"
    rows = []
    with tempfile.TemporaryDirectory(prefix="fpc-bench-render-") as tmp:
        out_root = args.out or Path(tmp)
        for name, build in rigs:
            bpy.ops.wm.read_factory_settings(use_empty=True)
            t0 = time.perf_counter()
            objects, why = build()
            if objects is None:
                rows.append(f"{name:<12} skipped: {why}")
                continue
            build_s = time.perf_counter() - t0
            verts = len(objects[0].data.vertices)
            print(f"{name}: built {len(objects)} identities in {build_s:.1f} s", flush=True)
            for engine in args.engines.split(","):
                r = _bench(objects, engine, args, out_root / name)
                rows.append(
                    f"{name:<12} {verts:>7} {engine:<10} {r['images']:>6} {r['first_s']:>8.2f} "
                    f"{r['rate']:>7.2f} {r['s_per_image']:>7.3f} {r['landmarks_inside']:>6.2f}"
                )
                print(rows[-1], flush=True)
    print()
    print(header)
    for row in rows:
        print(row)
    print("first s: first image incl. set-up; img/s and s/img: steady rate over the rest;")
    print("lm in: fraction of landmarks inside the image")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
