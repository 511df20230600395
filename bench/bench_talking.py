"""A rendered talking performance with known weights: dense solve vs keyframes + GP.

The built-in sample head's last identity performs 4 s of speech-like motion at 25 fps:
the jaw opens 5 times a second (with lip shapes between), two 3-frame blinks, a brow
raise and a smile. The rendered frames are the video. That identity is removed from
the rig before capture, so the encoder never saw it. Then:

- ``fpc capture`` (the dense solve: latent matching + landmark fit, One-Euro filter);
- ``fpc solve --method gp --keyframes auto``, the paper's one keyframe a second with
  automatic picks and the Gaussian process, on the same take and the same encoder;
- the all-neutral baseline.

Printed side by side: weight MAE over all keys, and Pearson r of ``jawOpen``, the blinks
and the smile against the truth.

Usage: ``python bench/bench_talking.py [--out DIR] [--seconds 4]``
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

FPS = 25


def performance(keys: list[str], seconds: float, seed: int = 0) -> np.ndarray:
    """``(T, m)`` weights: a jaw opening 5 times a second with varying depth, lip shapes,
    blinks of 3 frames, a brow raise and a smile."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * FPS)) / FPS
    w = np.zeros((len(t), len(keys)), np.float32)

    def key(name: str) -> int:
        return keys.index(name)

    depth = 0.4 + 0.4 * rng.random(int(seconds * 5) + 1)
    syllable = (t * 5).astype(int)
    w[:, key("jawOpen")] = depth[syllable] * np.clip(np.sin(np.pi * (t * 5 % 1)), 0, 1) ** 1.5
    w[:, key("mouthFunnel")] = 0.5 * (syllable % 3 == 1) * w[:, key("jawOpen")]
    w[:, key("mouthClose")] = 0.3 * (syllable % 4 == 2)
    for start in (int(0.8 * FPS), int(2.9 * FPS)):
        if start + 3 <= len(t):
            w[start : start + 3, key("eyeBlink_L")] = 1.0
            w[start : start + 3, key("eyeBlink_R")] = 1.0
    brow = np.clip(np.sin(np.pi * (t - 1.5) / 1.0), 0, 1) * (t > 1.5) * (t < 2.5)
    w[:, key("browInnerUp_L")] = 0.8 * brow
    w[:, key("browInnerUp_R")] = 0.8 * brow
    smile = np.clip(np.sin(np.pi * (t - 2.4) / 1.4), 0, 1) * (t > 2.4) * (t < 3.8)
    w[:, key("mouthSmile_L")] = 0.7 * smile
    w[:, key("mouthSmile_R")] = 0.7 * smile
    return np.clip(w, 0, 1)


def _r(a: np.ndarray, b: np.ndarray) -> float:
    if a.std() < 1e-9 or b.std() < 1e-9:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def scores(solved: np.ndarray, truth: np.ndarray, keys: list[str]) -> dict:
    """Weight MAE and r of the jaw, blinks and smile."""

    def cols(*names: str) -> np.ndarray:
        return np.mean([solved[:, keys.index(n)] for n in names], 0), np.mean(
            [truth[:, keys.index(n)] for n in names], 0
        )

    return {
        "mae": float(np.abs(solved - truth).mean()),
        "jaw_r": _r(*cols("jawOpen")),
        "blink_r": _r(*cols("eyeBlink_L", "eyeBlink_R")),
        "smile_r": _r(*cols("mouthSmile_L", "mouthSmile_R")),
        "brow_r": _r(*cols("browInnerUp_L", "browInnerUp_R")),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_out/talking"))
    parser.add_argument("--seconds", type=float, default=4.0)
    args = parser.parse_args(argv)
    import bpy

    from fpc.core.solve.export import read_weights_json
    from fpc.core.take import face_mesh
    from fpc.fpc_addon.bpy_io.rig import shape_key_names
    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig
    from fpc.fpc_addon.cli import main as cli
    from fpc.fpc_addon.render.scene import frame_camera, render_poses

    if not face_mesh.available():
        print("bench_talking: MediaPipe is not installed; skipped")
        return 0
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine_line()}")
    objects = save_sample_rig(out / "all.blend", identities=8)
    keys = shape_key_names(objects[0])
    truth = performance(keys, args.seconds)
    actor = objects[-1]
    started = time.perf_counter()
    render_poses(
        [actor], truth, keys, out / "frames", size=256, camera=frame_camera(actor),
        name_pattern="{:05d}.png", skip_existing=True,
    )  # fmt: skip
    print(f"rendered {len(truth)} frames of {actor.name} in {time.perf_counter() - started:.1f} s")
    bpy.data.objects.remove(actor)  # the performer is not one of the rig's identities
    rig = out / "rig.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(rig))

    common = ["--blend", str(rig)]
    take = out / "talk.fpctake"
    started = time.perf_counter()
    code = cli.main(
        ["capture", *common, "--video", str(out / "frames"), "--take", str(take)]
        + ["--json", str(out / "dense.json"), "--cache", str(out / "cache"), "--overwrite"]
    )
    if code:
        return code
    capture_s = time.perf_counter() - started
    (encoder,) = sorted((out / "cache").glob("encoder-*.pt"))
    code = cli.main(
        ["solve", *common, "--take", str(take), "--encoder", str(encoder), "--method", "gp"]
        + ["--thumbnails", "0", "--out", str(out / "gp.blend"), "--json", str(out / "gp.json")]
        + ["--overwrite"]  # the bench's own outputs of an earlier run
    )
    if code:
        return code
    rows = {
        "dense (fpc capture)": read_weights_json(out / "dense.json")[3],
        "keyframes 1/s + GP": read_weights_json(out / "gp.json")[3],
        "all-neutral": np.zeros_like(truth),
    }
    print(
        f"\ntalking performance: {len(truth)} frames at {FPS} fps, jaw 5 openings/s, "
        f"held-out identity; capture {capture_s:.1f} s"
    )
    print(f"{'solve':22s} {'MAE':>7s} {'jaw r':>7s} {'blink r':>8s} {'smile r':>8s} {'brow r':>7s}")
    results = {}
    for name, solved in rows.items():
        n = min(len(solved), len(truth))
        sc = scores(solved[:n], truth[:n], keys)
        results[name] = sc
        print(
            f"{name:22s} {sc['mae']:7.4f} {sc['jaw_r']:7.2f} {sc['blink_r']:8.2f} "
            f"{sc['smile_r']:8.2f} {sc['brow_r']:7.2f}"
        )
    (out / "talking.json").write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
