"""Stage 2 of ``make demo``: solve a known performance of a held-out identity automatically.

:func:`run_solve_demo` trains the expression encoders on the dataset's exact landmarks
(training identities only), renders a 6 s take of a held-out identity with a known
animation (:func:`acted_performance`: expressions that build from neutral, hold and
release), solves it with no user input (about one keyframe per second snapped to held
expressions, top proposal per half, GP with the neutral anchor) and reports eq. 11 and
the weight MAE against the known animation, beside all-neutral, linear-in-time and the
GP fed the TRUE weights at the same keyframes (interpolation error without matching
error), for the paper's plain eq. 7-8 too. It writes ``performance_vs_solve.mp4``
(performance | solved target rig), ``weights_plot.png`` (true vs solved weights of the
performed expressions' main keys), ``solved_weights.csv``, ``true_weights.csv``,
``solve_inputs/`` (codes and library, to re-solve with other keyframes) and
``summary.json``.

One module on purpose: the demo harness (performance, scoring, plots, video) is not part
of the method and is kept out of the packages that are.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from ..core.common.fileio import atomic_output, atomic_write_json
from ..core.common.images import read_png, write_png
from ..core.common.progress import Progress, cli_progress
from ..core.common.regions import HALF_REGIONS, REGION_LANDMARKS
from ..core.expression.matching import matching_accuracy, neutral_normalised
from ..core.expression.training import Schedule, train_expression_encoders
from ..core.pipeline.feature_sets import dataset_features, landmark_features
from ..core.pipeline.solving import filter_settings
from ..core.rig.dataset import Dataset
from ..core.rig.poses import augment
from ..core.solve import dense
from ..core.solve import gp as gp_solve
from ..core.solve import keyframes as kf
from ..core.solve.export import write_weights_csv
from ..core.solve.inputs import SolveInputs
from ..core.solve.proposals import neutral_index
from .bpy_io.poses import resolve_pose_library
from .render.library import project_landmarks
from .render.scene import frame_camera, render_poses

FPS = 24


def acted_performance(
    library: np.ndarray,
    seconds: float = 6.0,
    fps: int = FPS,
    seed: int = 0,
    skip: tuple[int, ...] = (),
) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """A known performance ``(T, m)`` shaped like an actor's take: from neutral, each
    expression builds (0.3-0.6 s smoothstep) to 70-100 % of a library pose, holds 0.5-1 s
    and is released to neutral (rest 0.2-0.5 s) or, one time in three, blends straight
    into the next expression. Library rows in ``skip`` (e.g. the neutral pose) are never
    chosen. Returns the weights and ``(pose index, hold start, hold end)`` per expression.
    """
    rng = np.random.default_rng(seed)
    frames = int(round(seconds * fps))
    m = library.shape[1]
    choices = [i for i in range(len(library)) if i not in set(skip)]
    if not choices:
        raise ValueError("the pose library has no expression to perform")
    current = np.zeros(m)
    out: list[np.ndarray] = [current] * int(rng.uniform(0.2, 0.4) * fps)
    events: list[tuple[int, int, int]] = []

    def move_to(target: np.ndarray, duration: float) -> None:
        s = np.linspace(0, 1, max(2, int(duration * fps)) + 1)[1:]
        s = s * s * (3 - 2 * s)
        out.extend(current[None] * (1 - s[:, None]) + target[None] * s[:, None])

    while len(out) < frames:
        pose = int(rng.choice(choices))
        target = library[pose] * rng.uniform(0.7, 1.0)
        move_to(target, rng.uniform(0.3, 0.6))
        current = target
        start = len(out)
        out.extend([current] * int(rng.uniform(0.5, 1.0) * fps))
        events.append((pose, start, len(out) - 1))
        if rng.random() < 2 / 3:
            move_to(np.zeros(m), rng.uniform(0.3, 0.6))
            current = np.zeros(m)
            out.extend([current] * int(rng.uniform(0.2, 0.5) * fps))
    weights = np.clip(np.asarray(out[:frames], np.float32), 0.0, 1.0)
    return weights, [e for e in events if e[1] < frames]


def _mae(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.asarray(a, np.float64) - b).mean())


def _plot_keys(
    library: np.ndarray, events: list[tuple[int, int, int]], weights: np.ndarray, count: int = 4
) -> list[int]:
    """Keys to plot: the strongest key of each performed expression (distinct), then the
    keys that move most."""
    keys: list[int] = []
    for pose, _, _ in events:
        for j in np.argsort(-library[pose]):
            if library[pose, j] <= 0 or len(keys) == count:
                break
            if int(j) not in keys:
                keys.append(int(j))
                break
    for j in np.argsort(-weights.std(0)):
        if len(keys) == count:
            break
        if int(j) not in keys:
            keys.append(int(j))
    return keys


def _raw_baseline(
    target_lm: np.ndarray, query_lm: np.ndarray, t_neutral, q_neutral, half: str
) -> float:
    idx = [i for r in HALF_REGIONS[half] for i in REGION_LANDMARKS[r]]
    a = neutral_normalised(query_lm[:, idx], q_neutral[idx])
    b = neutral_normalised(target_lm[:, idx], t_neutral[idx])
    return matching_accuracy(a, b)


def _plot(
    true: np.ndarray, solved: np.ndarray, names: list[str], keyframes: list[int], path: Path
) -> None:
    """True (grey) vs solved (colour) curves of the given keys, one strip each, with cv2."""
    strip_h, width, pad = 90, 720, 40
    img = np.full((strip_h * len(names) + pad, width, 3), 255, np.uint8)
    t = len(true)
    xs = (pad + np.arange(t) * (width - 2 * pad) / max(t - 1, 1)).astype(np.int32)
    colours = [(200, 60, 40), (40, 120, 200), (40, 160, 60), (160, 60, 160)]
    for k, name in enumerate(names):
        top = k * strip_h + 10
        bottom = top + strip_h - 25
        cv2.rectangle(img, (pad, top), (width - pad, bottom), (220, 220, 220), 1)
        for f in keyframes:
            cv2.line(img, (int(xs[f]), top), (int(xs[f]), bottom), (170, 170, 170), 1)
        for series, colour, thick in (
            (true[:, k], (150, 150, 150), 3),
            (solved[:, k], colours[k % 4], 2),
        ):
            ys = (bottom - np.clip(series, 0, 1) * (bottom - top)).astype(np.int32)
            cv2.polylines(img, [np.stack([xs, ys], 1)], False, colour, thick, cv2.LINE_AA)
        cv2.putText(
            img,
            name,
            (pad + 4, top + 14),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    cv2.putText(
        img,
        "grey: true   colour: solved   vertical: keyframes",
        (pad, img.shape[0] - 12),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    write_png(path, img)


def _video(left_dir: Path, right_dir: Path, frames: int, path: Path, fps: int = FPS) -> None:
    first = read_png(left_dir / "00000.png")
    h, w = first.shape[:2]
    with atomic_output(path) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (2 * w, h))
        if not writer.isOpened():
            raise RuntimeError(f"{path}: OpenCV cannot write mp4 here")
        try:
            for t in range(frames):
                pair = np.concatenate(
                    [read_png(left_dir / f"{t:05d}.png"), read_png(right_dir / f"{t:05d}.png")], 1
                )
                cv2.putText(
                    pair, "performance", (4, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1
                )
                cv2.putText(
                    pair,
                    "solved rig",
                    (w + 4, 12),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.35,
                    (255, 255, 255),
                    1,
                )
                writer.write(cv2.cvtColor(pair, cv2.COLOR_RGB2BGR))
        finally:
            writer.release()


def _dense_figures(
    take_codes,
    encode,
    library_weights,
    rig,
    target,
    keys,
    framing,
    neutral_lm,
    weights_true,
    seed,
    count=1000,
) -> dict:
    """Weight MAE of the dense solve (:mod:`core.solve.dense`) on the demo performance, with
    the library poses alone and with ``count`` Sec. 4.3 augmented poses as examples."""
    extra, _ = augment(library_weights, rig, count, seed=seed)
    poses = np.vstack([np.zeros((1, len(keys)), np.float32), library_weights, extra])
    lms = project_landmarks([target], poses, keys, 256, framing)[0]
    np.testing.assert_allclose(lms[0], neutral_lm, atol=1e-3)
    feats = landmark_features(lms, rest_frame=0)  # relative to the neutral, as the take
    ex_codes = encode(feats)
    n_lib = 1 + len(library_weights)
    lib_only = dense.dense_solve(
        take_codes, {h: c[:n_lib] for h, c in ex_codes.items()}, poses[:n_lib], rig.halves
    )
    augmented = dense.dense_solve(take_codes, ex_codes, poses, rig.halves)
    return {
        "k": dense.DEFAULT_K,
        "examples": count,
        "library_only_mae": _mae(lib_only, weights_true),
        "augmented_mae": _mae(augmented, weights_true),
        "augmented_filtered_mae": _mae(
            dense.filter_weights(augmented, FPS, *filter_settings(keys)), weights_true
        ),
    }


HEAD_TURNS = ((0, 0, 0), (20, 0, 0), (-20, 0, 0), (0, 15, 0), (0, -15, 0), (0, 0, 10),
              (0, 0, -10), (15, 10, 5), (-15, -10, -5))  # fmt: skip


def _head_pose_figures(actor, folder: Path, size: int = 192) -> dict:
    """Mean absolute error (degrees) of the head pose read from renders of ``actor`` turned
    by :data:`HEAD_TURNS` (yaw, pitch, roll), relative to its frontal render."""
    from ..core.take import face_mesh, head_pose
    from .render.turned_head import render_turned

    if not face_mesh.available():
        return {"skipped": "MediaPipe is not installed"}
    with face_mesh.FaceMeshDetector(video_mode=False, max_faces=1) as detector:
        found = render_turned(actor, HEAD_TURNS, [{}] * len(HEAD_TURNS), size, folder, detector)
    truth = np.asarray(HEAD_TURNS, np.float64)
    ok = np.isfinite(found.points[:, 0, 0])
    if not ok[0]:
        return {"skipped": "no face found on the frontal render"}
    pose = head_pose.estimate_head_pose(found.points, reference=found.points[0])
    err = np.abs(pose.euler[ok] - truth[ok])
    return {
        "renders": len(HEAD_TURNS),
        "faces_found": int(ok.sum()),
        "mean_abs_error_deg": dict(
            zip(("yaw", "pitch", "roll"), err.mean(0).round(2).tolist(), strict=False)
        ),
        "max_abs_error_deg": float(err.max().round(2)),
    }


def run_solve_demo(
    out_dir: str | Path,
    objects: list,
    dataset_dir: str | Path,
    held_out: list,
    seconds: float = 6.0,
    size: int = 96,
    schedule_scale: float = 0.1,
    seed: int = 0,
    report: Callable[[str], None] = lambda _line: None,
) -> dict:
    """Solve a known performance of ``held_out[0]`` onto the target rig; returns the summary
    (its headline figures also go to ``report``, one line each).

    Args:
        objects: identity meshes of the sample rig; the target is the one named like the
            dataset's first identity (else ``objects[0]``).
        dataset_dir: dataset rendered from the training identities (stage 1).
        held_out: identity objects not in the dataset; the first one performs.
        schedule_scale: fraction of the paper's 60k-iteration schedule (0.1 keeps the
            stage within ~3 minutes on 2 cores).
    """
    started = time.monotonic()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dataset = Dataset.open(dataset_dir)
    keys = list(dataset.rig.key_names)
    by_name = {o.name: o for o in objects}
    target = by_name.get(dataset.identities[0], objects[0])
    actor = held_out[0]
    timings = {}

    t0 = time.monotonic()
    feats = dataset_features(dataset, "exact")
    schedule = Schedule(seed=seed).scaled(schedule_scale)
    bundle = train_expression_encoders(
        feats,
        schedule,
        progress=cli_progress("demo: train encoder"),
        config_extra={"features": "exact", "image_size": 256},
    )
    bundle.save(out / "encoder.pt")
    timings["train_s"] = time.monotonic() - t0

    library, _ = resolve_pose_library("builtin", keys)
    rest = neutral_index(library.weights)
    weights_true, events = acted_performance(
        library.weights, seconds, FPS, seed, skip=() if rest is None else (rest,)
    )
    frames = len(weights_true)
    t0 = time.monotonic()
    framing = frame_camera(target)
    perf_lm = render_poses(
        [actor],
        weights_true,
        keys,
        out / "performance",
        size=size,
        camera=framing,
        progress=Progress(frames, cli_progress("demo: render performance")),
        name_pattern="{:05d}.png",
    )[0]
    timings["render_performance_s"] = time.monotonic() - t0

    zero = np.zeros((1, len(keys)), np.float32)
    lib_lm = project_landmarks(
        [target, actor], np.vstack([zero, library.weights]), keys, 256, framing
    )
    neutral_t, neutral_a = lib_lm[0, 0], lib_lm[1, 0]
    lib_t, lib_a = lib_lm[0, 1:], lib_lm[1, 1:]
    lib_feats_t = landmark_features(lib_t)
    lib_feats_a = landmark_features(lib_a)
    # The take starts at rest: the actor's neutral face at frame 0 is the reference (as a
    # user sets with --rest-frame), not the median face of a take full of expressions.
    perf_feats = landmark_features(perf_lm, rest_frame=0)
    halves = ("upper", "lower")
    codes = {h: bundle.encode(perf_feats, h) for h in halves}
    lib_codes = {h: bundle.encode(lib_feats_t, h) for h in halves}

    # eq. 11: library poses on the held-out actor matched against the target rig
    eq11 = {}
    for half in ("full", "upper", "lower"):
        query = bundle.encode(lib_feats_a, half)
        cands = bundle.encode(lib_feats_t, half)
        eq11[half] = {
            "encoder": matching_accuracy(query, cands),
            "raw_landmarks_nn": _raw_baseline(lib_t, lib_a, neutral_t, neutral_a, half),
        }

    masks = {h: dataset.rig.half_mask(h) for h in halves}
    neutral = None if rest is None else {h: lib_codes[h][rest] for h in halves}
    both = np.concatenate([codes["upper"], codes["lower"]], 1)
    suggestions = {
        "uniform_1_per_s_unsnapped": kf.uniform_keyframes(frames, FPS, 1.0),
        "uniform_1_per_s": kf.suggest_keyframes(codes, FPS, "uniform", 1.0, neutral),
        "farthest_point": kf.farthest_point_keyframes(
            both,
            count=int(np.ceil(frames / FPS)) + 1,
            fps=FPS,
            reference=None if neutral is None else np.concatenate([neutral[h] for h in halves]),
        ),
    }
    solvers = {
        "default": {"neutral": neutral},
        "paper_eq7_8": {},
    }
    err: dict = {"all_neutral_mae": float(np.abs(weights_true).mean())}
    runs = {}
    for method, key_frames in suggestions.items():
        keyframes = kf.auto_keyframes(
            key_frames, codes, lib_codes, library.weights, library.names, masks
        )
        true_keys = [
            kf.Keyframe(int(f), {h: kf.Pick("truth", weights_true[f]) for h in halves})
            for f in key_frames
        ]
        linear = gp_solve.linear_in_time(key_frames, weights_true[key_frames], frames)
        row: dict = {
            "keyframes": [int(f) for f in key_frames],
            "true_keys_linear_in_time_mae": _mae(linear, weights_true),
        }
        for name, options in solvers.items():
            auto = gp_solve.solve(codes, keyframes, dataset.rig, **options)
            oracle = gp_solve.solve(codes, true_keys, dataset.rig, **options)
            row[name] = {
                "auto_mae": _mae(auto.weights, weights_true),
                "true_keys_gp_mae": _mae(oracle.weights, weights_true),
                "keyframe_pick_mae": _mae(auto.weights[key_frames], weights_true[key_frames]),
                "sigma": auto.sigma,
            }
            runs[method, name] = (key_frames, keyframes, auto)
        err[method] = row
    err["dense"] = _dense_figures(
        codes,
        lambda f: {h: bundle.encode(f, h) for h in halves},
        library.weights,
        dataset.rig,
        target,
        keys,
        framing,
        neutral_t,
        weights_true,
        seed,
    )
    head = _head_pose_figures(actor, out / "head_pose")
    key_frames, keyframes, result = runs["uniform_1_per_s", "default"]
    solved = result.weights
    write_weights_csv(out / "solved_weights.csv", keys, solved, 1, FPS)
    write_weights_csv(out / "true_weights.csv", keys, weights_true, 1, FPS)
    SolveInputs(
        key_names=keys,
        halves=list(dataset.rig.halves),
        take_codes=codes,
        library_codes=lib_codes,
        library_weights=library.weights,
        library_names=list(library.names),
        fps=FPS,
        take_name="demo_performance",
    ).save(out / "solve_inputs")

    t0 = time.monotonic()
    render_poses(
        [target],
        solved,
        keys,
        out / "solved",
        size=size,
        camera=framing,
        progress=Progress(frames, cli_progress("demo: render solve")),
        name_pattern="{:05d}.png",
    )
    timings["render_solve_s"] = time.monotonic() - t0
    _video(out / "performance", out / "solved", frames, out / "performance_vs_solve.mp4")
    active = _plot_keys(library.weights, events, weights_true)
    _plot(
        weights_true[:, active],
        solved[:, active],
        [keys[i] for i in active],
        list(key_frames),
        out / "weights_plot.png",
    )

    summary = {
        "format": "fpc-demo-solve",
        "version": 1,
        "target": target.name,
        "actor": actor.name,
        "training_identities": dataset.identities,
        "frames": frames,
        "rest_frame": 0,
        "fps": FPS,
        "keyframes": [int(f) for f in key_frames],
        "picks": [{h: p.pose for h, p in k.picks.items()} for k in keyframes],
        "performed": [{"pose": library.names[p], "hold_frames": [a, b]} for p, a, b in events],
        "eq11_library_poses_actor_vs_target": eq11,
        "weight_error": err,
        "head_pose": head,
        "schedule_iterations": schedule.iterations,
        "final_loss": bundle.extra["final_loss"],
        "timings_s": {k: round(v, 1) for k, v in timings.items()},
        "seconds": round(time.monotonic() - started, 1),
    }
    atomic_write_json(out / "summary.json", summary)
    report(
        "demo solve: eq.11 (actor -> target, lower is better, 0.5 chance) "
        + ", ".join(
            f"{h} {v['encoder']:.3f} (raw NN {v['raw_landmarks_nn']:.3f})" for h, v in eq11.items()
        )
    )
    for method in suggestions:
        row = err[method]
        report(
            f"demo solve: {method} ({len(row['keyframes'])} keyframes) weight MAE: auto "
            f"{row['default']['auto_mae']:.4f} (paper eq. 7-8 {row['paper_eq7_8']['auto_mae']:.4f})"
            f", GP with true key weights {row['default']['true_keys_gp_mae']:.4f} (paper "
            f"{row['paper_eq7_8']['true_keys_gp_mae']:.4f}), linear in time with true key "
            f"weights {row['true_keys_linear_in_time_mae']:.4f}, all-neutral "
            f"{err['all_neutral_mae']:.4f}"
        )
    d = err["dense"]
    report(
        f"demo solve: dense (every frame, k = {d['k']}) weight MAE: library poses only "
        f"{d['library_only_mae']:.4f}, + {d['examples']} augmented poses "
        f"{d['augmented_mae']:.4f}, filtered {d['augmented_filtered_mae']:.4f}"
    )
    if "mean_abs_error_deg" in head:
        e = head["mean_abs_error_deg"]
        report(
            f"demo solve: head pose from {head['faces_found']}/{head['renders']} turned renders "
            f"of the actor: mean error yaw {e['yaw']:.1f}, pitch {e['pitch']:.1f}, roll "
            f"{e['roll']:.1f} degrees (max {head['max_abs_error_deg']:.1f})"
        )
    else:
        report(f"demo solve: head pose skipped ({head['skipped']})")
    report(f"demo solve: {summary['seconds']:.0f} s -> {out}")
    return summary
