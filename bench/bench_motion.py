"""Landmark (motion) model: speed, held-out reconstruction and keypoint pictures.

1. Training iterations/s and inference frames/s of the ``cpu`` and ``paper`` presets on
   the CPU (and CUDA when available). The paper preset is timed on one region with a
   small batch on the CPU (a full step takes minutes there); the table says so.
2. Short trainings (``--seconds`` each, cpu preset) of every Table-1 ablation on
   sample-rig renders (``fpc render-dataset`` on ``fpc_addon.sample_rig``; synthetic
   faces when bpy is missing) plus recorded takes from the shared videos (``fpc
   preprocess``; skipped without the shared data): held-out reconstruction error (mean
   |pixel| on the face, 0-255), heatmap mass on background (L_bg) and the share of
   keypoints off the face, for renders and recordings separately.
3. ``keypoints.png``: keypoints of every ablation on held-out renders and recordings.
4. The perceptual-loss choice: the default ``pyramid`` loss against a fixed random VGG19
   (``random-vgg``) at equal wall time.
5. ``earlier losses``: the paper's eq. 2 / eq. 3 (the default) against FPC's earlier
   reading (eq. 2 without 1/(h w), a hinge for eq. 3, a warm-up) at equal wall time.

Usage: ``python bench/bench_motion.py [--out DIR] [--data DIR] [--seconds 50] [--quick] [--threads 1]
[--skip-speed] [--runs none "earlier losses" ...]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run_all import machine_line  # noqa: E402

from fpc.core.common import regions as R  # noqa: E402
from fpc.core.common.images import contact_sheet, write_png  # noqa: E402
from fpc.core.motion.config import ABLATIONS, TINY_OVERRIDES, make_config  # noqa: E402
from fpc.core.motion.data import (  # noqa: E402
    RECORDING,
    RENDER,
    FrameGroup,
    TrainingData,
    group_from_take,
    groups_from_dataset,
)
from fpc.core.motion.inference import MotionModel  # noqa: E402
from fpc.core.motion.losses import background_loss  # noqa: E402
from fpc.core.motion.synthetic import synthetic_groups, write_synthetic_dataset  # noqa: E402
from fpc.core.motion.train import Trainer, choose_device, images_to_tensor  # noqa: E402

# The short trainings use the cpu preset at 32 px with 8-32 channels: on a shared 2-core
# machine the full cpu preset manages only a dozen steps in a minute.
SHORT = dict(TINY_OVERRIDES)
# FPC's losses before the paper's text was read (the "earlier losses" run): eq. 2 without
# its 1/(h w), a hinge for eq. 3, the extra terms ramped in.
EARLIER_LOSSES = dict(bg_form="mass", dist_form="hinge", warmup=30)
VIDEOS = ("grid_bbaf2n.mpg", "liveportrait_d18.mp4", "cremad_1001_DFA_HAP_XX.flv")
COLOURS = {
    R.FACE: (255, 255, 255),
    R.MOUTH: (255, 60, 60),
    R.LEFT_EYE: (60, 255, 60),
    R.RIGHT_EYE: (80, 160, 255),
}


def _fpc(*args: str) -> bool:
    proc = subprocess.run(
        [sys.executable, "-m", "fpc.fpc_addon.cli.main", *args], capture_output=True, text=True
    )
    if proc.returncode != 0:
        print(f"  ({' '.join(args[:1])} failed: {proc.stderr.strip().splitlines()[-1:] or '?'})")
    return proc.returncode == 0


def render_groups(work: Path, size: int, samples: int) -> tuple[list[FrameGroup], str]:
    ds = work / "renders"
    try:
        code = (
            "from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig\n"
            f"save_sample_rig({str(work / 'sample.blend')!r}, identities=4, seed=0)\n"
        )
        ok = subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0
        ok = ok and _fpc(
            "render-dataset", "--blend", str(work / "sample.blend"), "--out", str(ds),
            "--samples", str(samples), "--size", "128",
        )  # fmt: skip
        if ok:
            return groups_from_dataset(ds, size, 400), "sample-rig renders (Workbench, 128 px)"
    except (OSError, ValueError) as exc:
        print(f"  (sample-rig renders failed: {exc})")
    write_synthetic_dataset(work / "synthetic", 4, samples, 128)
    return groups_from_dataset(work / "synthetic", size, 400), "synthetic faces (no bpy renders)"


def recording_groups(work: Path, data: Path | None, size: int) -> list[FrameGroup]:
    if data is None:
        return []
    groups = []
    for name in VIDEOS:
        video = data / "videos" / name
        take = work / (video.stem + ".fpctake")
        if video.is_file() and _fpc("preprocess", "--video", str(video), "--out", str(take)):
            try:
                groups.append(group_from_take(take, size, 300))
            except ValueError as exc:
                print(f"  ({name}: {exc})")
    return groups


def split(groups: list[FrameGroup]) -> tuple[list[FrameGroup], list[FrameGroup]]:
    """Hold out the last render identity and the last fifth of every take."""
    train, held = [], []
    renders = [g for g in groups if g.kind == RENDER]
    train += renders[:-1]
    held += renders[-1:]
    for g in (g for g in groups if g.kind == RECORDING):
        cut = int(len(g) * 0.8)
        train.append(
            FrameGroup(g.kind, g.name, g.images[:cut], {r: m[:cut] for r, m in g.masks.items()})
        )
        held.append(
            FrameGroup(g.kind, g.name, g.images[cut:], {r: m[cut:] for r, m in g.masks.items()})
        )
    return train, held


# ------------------------------------------------------------------------ speed


def bench_speed(device: torch.device, quick: bool):
    """Yield one table row per preset."""
    for preset in ("cpu", "paper"):
        on_cpu = device.type == "cpu"
        small = preset == "paper" and on_cpu
        cfg = make_config(preset, "full" if small else "all")
        if small:
            cfg.batch_size = 1
        data = TrainingData(synthetic_groups(2, 8, cfg.image_size), 0.5)
        trainer = Trainer(cfg, device)
        if not small:  # a paper-size step on the CPU takes minutes: time the first one
            trainer.step(data)  # warm-up (allocations, kernel selection)
        steps = 1 if small or quick else 4
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        for _ in range(steps):
            trainer.step(data)
        if device.type == "cuda":
            torch.cuda.synchronize()
        it_s = steps / (time.perf_counter() - start)
        model = MotionModel(trainer.net)
        frames = data.by_kind[RENDER][0].images[: 4 if small else 8]
        model.keypoints(frames[:2])
        start = time.perf_counter()
        model.keypoints(frames)
        if device.type == "cuda":
            torch.cuda.synchronize()
        fps = len(frames) / (time.perf_counter() - start)
        what = f"{len(cfg.regions)} region(s), batch {cfg.batch_size}"
        yield (
            f"{preset:6s} {str(device):5s} {cfg.image_size:4d}px {what:22s} train {it_s:7.3f} it/s "
            f"({it_s * cfg.batch_size:6.2f} pairs/s)   keypoints {fps:7.1f} frames/s ({len(cfg.regions)} region(s))"
        )
        del trainer, model


# ------------------------------------------------------------------------ quality


def train_for(cfg, data: TrainingData, seconds: float, device) -> Trainer:
    trainer = Trainer(cfg, device)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        trainer.step(data)
    return trainer


@torch.no_grad()
def evaluate(trainer: Trainer, held: list[FrameGroup]) -> dict[str, tuple[float, float, float]]:
    """kind -> (reconstruction |error| on the face 0-255, L_bg mass, keypoints off face)."""
    model = MotionModel(trainer.net)
    out = {}
    for kind in (RENDER, RECORDING):
        groups = [g for g in held if g.kind == kind and len(g) > 1]
        if not groups:
            continue
        errs, bgs, offs = [], [], []
        for g in groups:
            n = min(len(g), 16)
            face = g.masks[R.FACE][:n]
            recon = model.reconstruct(
                g.images[0], g.images[:n], {r: m[:n] for r, m in g.masks.items()}
            )
            diff = np.abs(recon.astype(np.float32) - g.images[:n].astype(np.float32)).mean(-1)
            errs.append(float(diff[face].mean()))
            x = images_to_tensor(g.images[:n], trainer.device)
            for region, net in trainer.net.models.items():
                kp = net.detector(x)
                mask = torch.from_numpy(g.masks[region][:n]).float().to(trainer.device)
                # Heatmap mass on the background: eq. 2 times h w (before its weight).
                hw = kp["heatmap"].shape[-1] * kp["heatmap"].shape[-2]
                bgs.append(background_loss(kp["heatmap"], 1 - mask).item() * hw)
                px = (
                    ((kp["value"].cpu().numpy() + 1) * g.images.shape[1] / 2)
                    .astype(int)
                    .clip(0, g.images.shape[1] - 1)
                )
                inside = [g.masks[region][b][px[b, :, 1], px[b, :, 0]] for b in range(n)]
                offs.append(1.0 - float(np.mean(inside)))
        out[kind] = (float(np.mean(errs)), float(np.mean(bgs)), float(np.mean(offs)))
    return out


def draw_keypoints(model: MotionModel, image: np.ndarray, scale: int = 5) -> np.ndarray:
    feats = model.keypoints(image[None])
    big = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    size = big.shape[0]
    for region, (kp, _) in feats.items():
        for x, y in R.normalised_to_pixels(kp[0], size):
            cv2.circle(big, (int(x), int(y)), 2, COLOURS[region], -1, cv2.LINE_AA)
    return big


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_out/motion"))
    parser.add_argument(
        "--data", type=Path, default=None, help="shared data folder (FPC_BENCH_DATA)"
    )
    parser.add_argument("--seconds", type=float, default=50.0, help="training time per ablation")
    parser.add_argument("--quick", action="store_true", help="fewer timing steps, 20 s trainings")
    parser.add_argument("--skip-speed", action="store_true")
    parser.add_argument(
        "--runs", nargs="+", default=None, help="only these trainings (default: all of them)"
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (1: the machine is shared)"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    seconds = 20.0 if args.quick else args.seconds
    args.out.mkdir(parents=True, exist_ok=True)
    data_dir = args.data or (
        Path(os.environ["FPC_BENCH_DATA"]) if os.environ.get("FPC_BENCH_DATA") else None
    )
    if data_dir is None and (HERE.parent.parent / "shared" / "data").is_dir():
        data_dir = HERE.parent.parent / "shared" / "data"
    print(
        f"machine: {machine_line()}; torch {torch.__version__}, {torch.get_num_threads()} threads"
    )

    if not args.skip_speed:
        print("\n-- speed (synthetic frames) --")
        devices = [torch.device("cpu")]
        if choose_device().type != "cpu":
            devices.append(choose_device())
        for device in devices:
            for row in bench_speed(device, args.quick):
                print(row, flush=True)

    print(f"\n-- short trainings: {seconds:.0f} s each, cpu preset narrowed to {SHORT} --")
    device = choose_device()
    size = SHORT["image_size"]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        renders, what = render_groups(work, size, 40 if args.quick else 80)
        recordings = recording_groups(work, data_dir, size)
    print(
        f"data: {what}: {sum(map(len, renders))} frames; recordings: {sum(map(len, recordings))} frames "
        f"from {len(recordings)} takes"
    )
    train_groups, held = split(renders + recordings)
    default = make_config("cpu")  # the preset's pair augmentation, the same for every run
    data = TrainingData(train_groups, 0.5, default.flip_probability, default.colour_jitter)
    picks = [g.images[len(g) // 2] for g in held if g.kind == RENDER][:1] + [
        g.images[len(g) // 2] for g in held if g.kind == RECORDING
    ][:3]
    sheet_rows, labels = [], []
    print(
        f"{'run':16s} {'iters':>6s} | {'render err':>10s} {'L_bg':>6s} {'off':>5s} | {'rec. err':>8s} {'L_bg':>6s} {'off':>5s}"
    )
    runs = [(ab, make_config("cpu", ablation=ab, **SHORT)) for ab in ABLATIONS]
    runs.append(("random-vgg", make_config("cpu", perceptual="random-vgg", **SHORT)))
    runs.append(("earlier losses", make_config("cpu", **SHORT, **EARLIER_LOSSES)))
    runs.append(("paper, bg mass", make_config("cpu", **SHORT, bg_form="mass")))
    runs.append(("paper, eq. 2", make_config("cpu", **SHORT, bg_form="paper")))
    if args.runs:
        unknown = set(args.runs) - {name for name, _ in runs}
        if unknown:
            raise SystemExit(
                f"--runs: unknown {sorted(unknown)}; choose from {[n for n, _ in runs]}"
            )
        runs = [(name, cfg) for name, cfg in runs if name in args.runs]
    for name, cfg in runs:
        trainer = train_for(cfg, data, seconds, device)
        res = evaluate(trainer, held)
        r = res.get(RENDER, (float("nan"),) * 3)
        c = res.get(RECORDING, (float("nan"),) * 3)
        print(
            f"{name:16s} {trainer.iteration:6d} | {r[0]:10.2f} {r[1]:6.3f} {r[2]:5.2f} | {c[0]:8.2f} {c[1]:6.3f} {c[2]:5.2f}",
            flush=True,
        )
        if name != "random-vgg":
            model = MotionModel(trainer.net)
            sheet_rows.append([draw_keypoints(model, im) for im in picks])
            labels.append(name)
    if sheet_rows:
        path = write_png(args.out / "keypoints.png", contact_sheet(sheet_rows, row_labels=labels))
        print(f"\nkeypoints picture: {path} (columns: held-out render, then recordings)")
    print("err: mean |pixel| (0-255) of the reconstruction on the face; L_bg: heatmap mass on the")
    print(
        "region's background; off: share of keypoints outside their region mask (held-out frames)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
