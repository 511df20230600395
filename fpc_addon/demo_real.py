"""The first stage of ``make demo``: a real recording captured onto the sample head.

:func:`run_real_demo` runs :func:`fpc.api.capture` on the short GRID clip shipped in
``demo_data/`` (CC BY 4.0, see NOTICE) with the demo's sample rig, then shows what came
out: ``actor_vs_rig.mp4`` (the actor's face | the rig posed with the captured weights,
480 px tall, at the clip's rate), ``weights_plot.png`` (the main keys and those that move
most, over time), ``strip.png`` (five moments, actor above rig: the README's picture) and
``summary.json`` (frames, timings, how far each key moved).

One module on purpose: the demo's pictures are not part of the method.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from ..core.common.fileio import atomic_output, atomic_write_json
from ..core.common.images import read_png, write_png
from ..core.common.progress import Progress, cli_progress
from ..core.take.face_masks import crop_image
from ..core.take.video import open_video

SAMPLE_VIDEO = Path(__file__).with_name("demo_data") / "grid_pwij3p.mpg"
SAMPLE_CREDIT = "GRID corpus (Cooke et al. 2006), CC BY 4.0"
HEIGHT = 480  # px of each half of the side-by-side video
STRIP_FRAMES = 5
STRIP_SIZE = 128  # px of each strip tile (the README picture stays small)
PLOT_KEYS = 6
CONTEXT = 1.35  # the actor's crop: the take's median face box grown by this


def actor_box(crop_boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """One square box ``(4,)`` x0, y0, x1, y1 px around the actor's face for the whole
    clip: the median of the take's ``crop_boxes (T, 4)`` grown by :data:`CONTEXT`, kept
    inside a ``width`` x ``height`` frame where it fits."""
    boxes = np.asarray(crop_boxes, np.float64)
    boxes = boxes[np.isfinite(boxes).all(1)]
    if not len(boxes):
        raise ValueError("the take has no face crops")
    x0, y0, x1, y1 = np.median(boxes, 0)
    side = min(max(x1 - x0, y1 - y0) * CONTEXT, max(width, height))
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    cx = float(np.clip(cx, side / 2, width - side / 2)) if side <= width else width / 2
    cy = float(np.clip(cy, side / 2, height - side / 2)) if side <= height else height / 2
    half = round(side / 2)
    return np.array([round(cx) - half, round(cy) - half, round(cx) + half, round(cy) + half])


MAIN_KEYS = ("jawOpen", "eyeBlink_L", "mouthSmile_L", "browInnerUp")  # plotted when present


def plotted_keys(weights: np.ndarray, names: list[str], count: int = PLOT_KEYS) -> list[int]:
    """Indices of the keys to plot: :data:`MAIN_KEYS` the rig has, then those whose weights
    ``(T, m)`` move most (largest range), one of each left/right pair, ``count`` in all."""
    chosen = [names.index(k) for k in MAIN_KEYS if k in names][:count]
    seen = {names[j].removesuffix("_L").removesuffix("_R") for j in chosen}
    for j in np.argsort(-np.ptp(weights, axis=0)):
        if len(chosen) == count:
            break
        base = names[j].removesuffix("_L").removesuffix("_R")
        if base not in seen:
            seen.add(base)
            chosen.append(int(j))
    return chosen


def strip_frames(weights: np.ndarray, count: int = STRIP_FRAMES) -> list[int]:
    """``count`` frames that show the take: spread over it, each moved to the frame of
    its stretch whose weights differ most from the take's mean."""
    t = len(weights)
    edges = np.linspace(0, t, count + 1).astype(int)
    distance = np.abs(weights - weights.mean(0)).sum(1)
    return [int(a + np.argmax(distance[a:b])) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def plot_weights(weights: np.ndarray, names: list[str], fps: float, path: Path) -> Path:
    """One strip per key of ``weights (T, k)`` (0..1) over time, seconds marked; cv2 only."""
    strip_h, width, pad = 70, 900, 40
    t = len(weights)
    img = np.full((strip_h * len(names) + pad, width, 3), 255, np.uint8)
    xs = (pad + np.arange(t) * (width - 2 * pad) / max(t - 1, 1)).astype(np.int32)
    colours = [(200, 60, 40), (40, 120, 200), (40, 160, 60), (160, 60, 160), (200, 140, 0)]
    font = cv2.FONT_HERSHEY_SIMPLEX
    for k, name in enumerate(names):
        top = k * strip_h + 10
        bottom = top + strip_h - 20
        cv2.rectangle(img, (pad, top), (width - pad, bottom), (220, 220, 220), 1)
        for second in range(int(t / fps) + 1):
            x = int(xs[min(int(second * fps), t - 1)])
            cv2.line(img, (x, top), (x, bottom), (235, 235, 235), 1)
        ys = (bottom - np.clip(weights[:, k], 0, 1) * (bottom - top)).astype(np.int32)
        colour = colours[k % len(colours)]
        cv2.polylines(img, [np.stack([xs, ys], 1)], False, colour, 2, cv2.LINE_AA)
        cv2.putText(img, name, (pad + 4, top + 14), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    note = f"captured weights (0..1) over {t / fps:.1f} s; grid lines: seconds"
    cv2.putText(img, note, (pad, img.shape[0] - 12), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return write_png(path, img)


def _label(image: np.ndarray, text: str) -> None:
    cv2.putText(image, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(
        image, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA
    )


def side_by_side(actor: list[np.ndarray], rig: list[np.ndarray], fps: float, path: Path) -> Path:
    """``actor | rig`` frames (RGB, same size) as an mp4 at ``fps``."""
    h, w = actor[0].shape[:2]
    with atomic_output(path) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (2 * w, h))
        if not writer.isOpened():
            raise RuntimeError(f"{path}: OpenCV cannot write mp4 here")
        try:
            for a, r in zip(actor, rig, strict=True):
                pair = np.concatenate([a, r], 1)
                _label(pair[:, :w], "actor (GRID corpus, CC BY 4.0)")
                _label(pair[:, w:], "FPC: sample head")
                writer.write(cv2.cvtColor(pair, cv2.COLOR_RGB2BGR))
        finally:
            writer.release()
    return path


def strip(actor: list[np.ndarray], rig: list[np.ndarray], frames: list[int], path: Path) -> Path:
    """A PNG of ``frames``: the actor's face above the rig's, :data:`STRIP_SIZE` px tiles."""
    size = (STRIP_SIZE, STRIP_SIZE)
    columns = [
        np.concatenate(
            [
                cv2.resize(actor[f], size, interpolation=cv2.INTER_AREA),
                cv2.resize(rig[f], size, interpolation=cv2.INTER_AREA),
            ],
            0,
        )  # fmt: skip
        for f in frames
    ]
    gap = np.full((2 * STRIP_SIZE, 4, 3), 255, np.uint8)
    row = columns[0]
    for column in columns[1:]:
        row = np.concatenate([row, gap, column], 1)
    return write_png(path, row)


def run_real_demo(
    blend: Path,
    out_dir: Path,
    video: Path = SAMPLE_VIDEO,
    report: Callable[[str], None] = print,
    height: int = HEIGHT,
    schedule_scale: float | None = None,
) -> dict:
    """Capture ``video`` onto the sample rig in ``blend`` with :func:`fpc.api.capture` and
    write the pictures of the module doc into ``out_dir`` (the video ``height`` px tall;
    ``schedule_scale``: the rig encoder's, default the capture's); returns the summary."""
    from .. import api
    from .render.scene import frame_camera, render_poses

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    result = api.capture(
        video,
        blend=blend,
        take=out_dir / f"{video.stem}.fpctake",
        cache=out_dir / "cache",
        overwrite=True,  # the take folder is the demo's own
        **({} if schedule_scale is None else {"schedule_scale": schedule_scale}),
        progress=cli_progress("demo: capture"),
        notify=lambda m: report(f"demo: {m}"),
    )
    capture_s = time.monotonic() - started
    take = result.take
    with open_video(video) as source:
        frames = dict(source.iter_frames())
    first = frames[min(frames)]
    box = actor_box(take.crop_boxes, first.shape[1], first.shape[0])
    actor = [crop_image(frames[t], box, height) for t in range(result.frame_count)]
    t0 = time.monotonic()
    target = result.target
    with tempfile.TemporaryDirectory(prefix="fpc-demo-") as tmp:
        render_poses(
            [target],
            result.weights,
            result.key_names,
            tmp,
            size=height,
            camera=frame_camera(target),
            progress=Progress(result.frame_count, cli_progress("demo: rig frames")),
            name_pattern="{:05d}.png",
        )
        rig = [read_png(Path(tmp) / f"{t:05d}.png") for t in range(result.frame_count)]
    render_s = time.monotonic() - t0
    video_path = side_by_side(actor, rig, result.fps, out_dir / "actor_vs_rig.mp4")
    keys = plotted_keys(result.weights, result.key_names)
    plot_path = plot_weights(
        result.weights[:, keys], [result.key_names[j] for j in keys], result.fps,
        out_dir / "weights_plot.png",
    )  # fmt: skip
    strip_path = strip(actor, rig, strip_frames(result.weights), out_dir / "strip.png")
    summary = {
        "video": str(video),
        "credit": SAMPLE_CREDIT,
        "frames": result.frame_count,
        "fps": result.fps,
        "rig": target.name,
        "action": result.action.name,
        "capture_seconds": round(capture_s, 1),
        "capture_timings": {k: round(v, 2) for k, v in result.timings.items()},
        "render_seconds": round(render_s, 1),
        "key_range": {
            result.key_names[j]: round(float(np.ptp(result.weights[:, j])), 3) for j in keys
        },
        "side_by_side": str(video_path),
        "plot": str(plot_path),
        "strip": str(strip_path),
    }
    atomic_write_json(out_dir / "summary.json", summary)
    moved = ", ".join(f"{k} {v:.2f}" for k, v in summary["key_range"].items())
    report(
        f"demo: real recording {video.name} ({result.frame_count} frames) captured onto "
        f"{target.name} in {capture_s:.1f} s; plotted keys' range: {moved}"
    )
    report(f"demo: {video_path} (actor | rig), {plot_path}, {strip_path}")
    return summary
