"""Real recordings: does the default ``fpc capture`` follow the actor's whole face?

For each clip in ``--videos`` (default: the shared videos), ``fpc capture`` solves it on a
rig: the built-in sample head, ``--rig ict`` the ICT-FaceKit identities from the shared
data, or ``--rig arkit`` a rig FPC was not made on (:func:`ict_rig.build_arkit_rig`: one
identity of another topology with ARKit's 52 key names, marked by *Find Landmarks*). An independent judge (:mod:`judge`: dlib's 68 points, a PnP head pose on a generic
3-D face and an iris locator inside dlib's eye contours; never MediaPipe, which FPC uses)
measures the actor frame by frame: jaw (lip gap), blink (lid closure), brow (brow height
in the frontalised face), smile (mouth width), pucker (mouth narrower than its median),
press (less red of the lips showing), gaze (horizontal iris position), and head yaw,
pitch and roll. A flat or unrelated animation scores 0.

Three Pearson r per signal and clip:

- **solve**: the solved weights (or the capture's head_euler) against the judge;
- **ceiling**: the same signal measured on FPC's own frontalised face-mesh landmarks
  (head pose: the take's own head_euler; gaze: the take's gaze weights) against the
  judge: what the landmarks allow;
- **own**: the solved weights against that signal on FPC's own landmarks: the solve's
  loss alone, without the two detectors' disagreement.

Then the means over clips, over two halves of the clips (alternate clips in name order:
choices made on one half can be checked on the other) and the issue's bars: solve >=
0.95 x ceiling for every signal, own >= 0.80 for jaw, brow, smile and pucker.

``--found-landmarks``: the rig's landmark vertices are first found by *Find Landmarks*
(``fpc_addon/render/landmark_finder.py``) in place of its own marks (the outputs go to
``<rig>_found/``), to measure a rig that a user brings unmarked.

``--scale S``: FPC captures each clip shrunk to S of its size (area-averaged, as a face
further from a webcam or a smaller camera), while the judge still reads the clip as it
is (outputs in ``<rig>_x<S>/``): how much of each signal survives a small face, and
whether what is lost is lost by the landmarks (ceiling) or by the solve (own).

Usage: ``python bench/bench_real.py [--videos DIR] [--rig sample|ict|arkit] [--out DIR]
[--clips PATTERN,...] [--rescore] [--draw N] [--extra "CAPTURE OPTIONS"]
[--found-landmarks] [--scale S]``

Under ``--out``: ``<rig>/<clip>.json`` and ``<rig>/<clip>.fpctake`` (the captures, which
``--rescore`` reuses), ``judge/<clip>.npz`` (the judge's versioned cache),
``judge_eyes/<clip>.png`` (``--draw``), ``cache/`` (the rig's encoder) and
``real_<rig>.json`` (every figure printed).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from judge import (  # noqa: E402
    POSE_SIGNALS,
    REPORT_NAMES,
    SIGNALS,
    Judge,
    JudgeUnavailable,
    Measurements,
    correlation,
    draw_eyes,
    face_signals,
    key_signal,
    signals,
    solve_signals,
)
from run_all import machine_line  # noqa: E402

VIDEO_SUFFIXES = (".mp4", ".mpg", ".flv", ".avi", ".mov", ".mkv", ".webm")
MEASURES = ("solve", "ceiling", "own")
MEASURE_TITLES = {
    "solve": "solve vs judge",
    "ceiling": "ceiling: FPC's landmarks vs judge",
    "own": "solve vs FPC's own landmarks",
}
CEILING_FRACTION = 0.95  # bar: solve >= this x ceiling
OWN_BAR = 0.80  # bar: solve vs own landmarks, for OWN_BAR_SIGNALS
OWN_BAR_SIGNALS = ("jaw", "brow", "smile", "pucker")
RIGS = ("sample", "ict", "arkit")


def _videos(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES)


def _default_videos() -> Path | None:
    env = os.environ.get("FPC_BENCH_DATA")
    for base in ([Path(env)] if env else []) + [HERE.parent.parent / "shared" / "data"]:
        if (base / "videos").is_dir():
            return base / "videos"
    return None


def select_clips(videos: list[Path], patterns: str | None) -> list[Path]:
    """The videos whose name (without suffix) matches one of the comma-separated
    ``patterns``: a shell pattern (``grid_*``) or any part of the name (``d10``)."""
    if not patterns:
        return videos
    pats = [p.strip() for p in patterns.split(",") if p.strip()]
    return [v for v in videos if any(fnmatch.fnmatch(v.stem, p) or p in v.stem for p in pats)]


def _rig(out: Path, kind: str, found: bool = False) -> Path:
    """A .blend with the bench rig (made once); ``found``: its landmarks found anew on the
    target and given to every identity (``rig_<kind>_found.blend``)."""
    if found:
        blend = out / f"rig_{kind}_found.blend"
        if not blend.is_file():
            _find_landmarks(_rig(out, kind), blend)
        return blend
    blend = out / f"rig_{kind}.blend"
    if blend.is_file():
        return blend
    import bpy

    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig

    if kind == "sample":
        save_sample_rig(blend, identities=8)
        return blend
    from ict_rig import build_arkit_rig, build_ict_identities, find_npz

    npz = find_npz()
    if npz is None:
        raise SystemExit(f"--rig {kind} needs the shared ICT-FaceKit npz (FPC_BENCH_DATA)")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if kind == "arkit":
        build_arkit_rig(npz)
        bpy.ops.wm.save_as_mainfile(filepath=str(blend))
        return blend
    objects = build_ict_identities(npz, 6)
    for i, obj in enumerate(objects):
        obj["fpc_identity"] = i
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    return blend


def _find_landmarks(marked: Path, blend: Path) -> None:
    """``marked``'s rig with the landmarks *Find Landmarks* gives it, saved as ``blend``."""
    import bpy

    from fpc import api

    api.open_blend(marked)
    found = api.find_landmarks(replace=True)
    print(f"bench_real: {api.target_rig().name}: {found.summary()}")
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))


def own_signals(take_dir: Path, size: tuple[int, int]) -> dict[str, np.ndarray]:
    """The judge's signals measured on FPC's own take: its frontalised 68 landmarks, its
    head_euler and its gaze weights (the ceiling of each signal)."""
    from fpc.core.pipeline.takes import take_motion
    from fpc.core.take.store import Take

    motion = take_motion(Take.open(take_dir))
    own = signals(motion.landmarks, size)
    for name in POSE_SIGNALS:
        own.pop(name)
    if motion.head_euler is not None:
        head = np.asarray(motion.head_euler, np.float64)
        for j, name in enumerate(POSE_SIGNALS):
            own[name] = head[:, j]
    if motion.gaze:
        names = list(motion.gaze)
        gaze = key_signal(np.stack([motion.gaze[k] for k in names], 1), names, "gaze_h")
        if gaze is not None:
            own["gaze_h"] = gaze
    return own


def pose_coupling(found: Measurements, ref: dict, own: dict) -> dict[str, float]:
    """How much head pose leaks into the judge's brow and smile signals, in the image and
    in the frontalised face: r of the brow height with the take's pitch, and of the mouth
    width with the take's |yaw| (its turn either way). The take's pose (FPC's), not the
    judge's own, so that the judge's shared landmark noise does not count."""
    if "head_pitch" not in own:
        return {}
    flat = face_signals(found.landmarks)
    turn = np.abs(own["head_yaw"] - np.nanmedian(own["head_yaw"]))
    return {
        "brow_2d~pitch": correlation(flat["brow"], own["head_pitch"]),
        "brow~pitch": correlation(ref["brow"], own["head_pitch"]),
        "width_2d~|yaw|": correlation(flat["mouth_width"], turn),
        "width~|yaw|": correlation(ref["mouth_width"], turn),
    }


def clip_scores(judge_signals: dict, own: dict, solve: dict) -> dict[str, dict[str, float]]:
    """``measure -> report name -> r`` (:data:`MEASURES`) of one clip."""
    nan = float("nan")
    out = {m: {} for m in MEASURES}
    for name in SIGNALS:
        ref, mine, theirs = judge_signals.get(name), own.get(name), solve.get(name)
        pairs = {"solve": (theirs, ref), "ceiling": (mine, ref), "own": (theirs, mine)}
        for m, (a, b) in pairs.items():
            out[m][REPORT_NAMES[name]] = nan if a is None or b is None else correlation(a, b)
    return out


def _capture(args, blend: Path, video: Path, weights_path: Path, take: Path) -> int:
    from fpc.fpc_addon.cli import main as cli

    return cli.main(
        ["capture", "--blend", str(blend), "--video", str(video), "--json", str(weights_path)]
        + ["--take", str(take), "--cache", str(args.out / "cache")]
        + ["--overwrite"]  # the bench's own outputs of an earlier run
        + shlex.split(args.extra)
    )


def scaled_video(video: Path, scale: float, folder: Path) -> Path:
    """``video`` shrunk to ``scale`` of its width and height (area-averaged, even sizes,
    at its frame rate) as ``folder/<clip>.mp4``, made once."""
    import cv2

    path = folder / f"{video.stem}.mp4"
    if path.is_file():
        return path
    folder.mkdir(parents=True, exist_ok=True)
    cap = cv2.VideoCapture(str(video))
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    size = None
    partial = path.with_suffix(".partial.mp4")
    writer = None
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        if size is None:
            h, w = frame.shape[:2]
            size = (max(2, round(w * scale / 2) * 2), max(2, round(h * scale / 2) * 2))
            writer = cv2.VideoWriter(str(partial), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        writer.write(cv2.resize(frame, size, interpolation=cv2.INTER_AREA))
    cap.release()
    if writer is None:
        raise SystemExit(f"bench_real: {video}: no frames to scale")
    writer.release()
    partial.replace(path)
    return path


def _draw(video: Path, found: Measurements, count: int, path: Path) -> None:
    """``count`` frames of ``video`` spread over the clip, eyes with the judge's contours
    and irises, stacked in one PNG."""
    import cv2

    faces = np.flatnonzero(np.isfinite(found.landmarks).all(axis=(1, 2)))
    if not len(faces) or count <= 0:
        return
    wanted = set(faces[np.linspace(0, len(faces) - 1, count).round().astype(int)].tolist())
    cap = cv2.VideoCapture(str(video))
    images, t = [], 0
    while wanted:
        ok, frame = cap.read()
        if not ok:
            break
        if t in wanted:
            wanted.discard(t)
            img = draw_eyes(frame, found.landmarks[t], found.iris[t])
            cv2.putText(img, f"{video.stem} {t}", (6, 18), 0, 0.55, (0, 255, 255), 1, cv2.LINE_AA)
            images.append(img)
        t += 1
    cap.release()
    if images:
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), np.concatenate(images, 0))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--videos", type=Path, default=None)
    parser.add_argument(
        "--rig",
        choices=RIGS,
        default="sample",
        help="sample: the built-in head, 8 identities; ict: 6 ICT-FaceKit identities; "
        "arkit: another topology, one identity, ARKit's 52 names, its landmarks found",
    )
    parser.add_argument("--out", type=Path, default=Path("bench_out/real"))
    parser.add_argument(
        "--extra", default="", help='extra `fpc capture` options, one string: "--no-filter"'
    )
    parser.add_argument(
        "--clips", default=None, help="only these clips: comma-separated names, parts or globs"
    )
    parser.add_argument(
        "--rescore",
        action="store_true",
        help="judge the capture outputs already in --out (<rig>/<clip>.json and .fpctake) "
        "instead of capturing again; clips without them are captured",
    )
    parser.add_argument(
        "--draw",
        type=int,
        default=0,
        metavar="N",
        help="write N frames a clip with the judge's eye contours and irises "
        "(<out>/judge_eyes/<clip>.png)",
    )
    parser.add_argument(
        "--found-landmarks",
        action="store_true",
        help="find the rig's landmark vertices anew (Find Landmarks) instead of its own marks",
    )
    parser.add_argument(
        "--scale",
        type=float,
        default=None,
        metavar="S",
        help="capture each clip shrunk to S (0-1) of its size; the judge reads it as it is",
    )
    args = parser.parse_args(argv)
    if args.scale is not None and not 0.0 < args.scale <= 1.0:
        parser.error(f"--scale {args.scale}: give a factor in (0, 1]")
    if args.rig == "arkit":
        args.found_landmarks = True  # it has no marks: a user's rig is marked by Find Landmarks
    folder = args.videos or _default_videos()
    if folder is None or not folder.is_dir():
        print("bench_real: no videos (give --videos DIR or set FPC_BENCH_DATA); skipped")
        return 0
    try:
        judge = Judge()
    except JudgeUnavailable as exc:
        print(f"bench_real: {exc}; skipped")
        return 0
    from fpc.core.solve.export import read_head_euler, read_weights_json

    every = _videos(folder)
    videos = select_clips(every, args.clips)
    if not videos:
        print(f"bench_real: no clip of {folder} matches --clips {args.clips}; skipped")
        return 0
    started_all = time.monotonic()
    args.out.mkdir(parents=True, exist_ok=True)
    # outputs of each rig in their own folder: --rescore must not judge the other rig's
    out = args.out / (
        args.rig
        + ("_found" if args.found_landmarks else "")
        + (f"_x{args.scale:g}" if args.scale is not None else "")
    )
    out.mkdir(exist_ok=True)
    blend = None
    print(f"machine: {machine_line()}")
    print(f"rig: {args.rig}; videos: {folder}; {'rescore' if args.rescore else 'capture'}")
    rows = {}
    for video in videos:
        clip = video.stem
        weights_path, take = out / f"{clip}.json", out / f"{clip}.fpctake"
        seconds = None
        if not (args.rescore and weights_path.is_file() and take.is_dir()):
            if blend is None:
                blend = _rig(args.out.resolve(), args.rig, args.found_landmarks)
            source = video
            if args.scale is not None:
                source = scaled_video(video, args.scale, args.out / f"videos_x{args.scale:g}")
            started = time.monotonic()
            code = _capture(args, blend, source, weights_path, take)
            seconds = round(time.monotonic() - started, 1)
            if code != 0:
                rows[clip] = {"error": code}
                continue
        names, _start, _fps, weights = read_weights_json(weights_path)
        head = read_head_euler(weights_path)
        found = judge.cached_video(video, args.out / "judge" / f"{clip}.npz")
        ref = signals(found.landmarks, found.size, found.iris)
        own = own_signals(take, _take_size(take, found.size))
        if head is not None and "head_yaw" in own:
            # the JSON writes frames without a face as 0: leave them out as the take does
            head = np.where(np.isfinite(np.stack([own[n] for n in POSE_SIGNALS], 1)), head, np.nan)
        solve = solve_signals(weights, names, head)
        rows[clip] = {
            "frames": int(len(weights)),
            "judge_faces": int(np.isfinite(found.landmarks[:, 0, 0]).sum()),
            **clip_scores(ref, own, solve),
            "pose_sd": {
                who: {REPORT_NAMES[n]: float(np.nanstd(sig[n])) for n in POSE_SIGNALS if n in sig}
                for who, sig in (("judge", ref), ("take", own))
            },
            "gaze_sd": float(np.nanstd(ref["gaze_h"])),
            "coupling": pose_coupling(found, ref, own),
            "capture_s": seconds,
        }
        if args.draw:
            _draw(video, found, args.draw, args.out / "judge_eyes" / f"{clip}.png")
    summary = summarise(rows, [v.stem for v in every])
    print_tables(rows, summary)
    print(f"\nbench_real: {len(rows)} clips in {time.monotonic() - started_all:.0f} s")
    report = {"rig": out.name, "clips": rows, "summary": summary}
    (args.out / f"real_{out.name}.json").write_text(json.dumps(report, indent=1))
    return 0


def _take_size(take: Path, size: tuple[int, int]) -> tuple[int, int]:
    """The frame size ``(width, height)`` px FPC's take was read at (a scaled clip's),
    else ``size``."""
    from fpc.core.take.store import Take

    meta = Take.open(take).meta
    width, height = meta.get("width"), meta.get("height")
    return (int(width), int(height)) if width and height else size


def _mean(values: list[float]) -> float:
    v = np.asarray(values, np.float64)
    return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")


def summarise(rows: dict, order: list[str] | None = None) -> dict:
    """Means over clips, over each half and the bars. The halves alternate in ``order``
    (all the folder's clips in name order, default ``rows``'s), so that a clip stays in
    its half whatever ``--clips`` picks: A is the 1st, 3rd, ..., B the 2nd, 4th, ...."""
    done = [c for c in sorted(rows) if "error" not in rows[c]]
    order = sorted(rows) if order is None else list(order)
    first = set(order[0::2])
    halves = {
        "all": done,
        "A": [c for c in done if c in first],
        "B": [c for c in done if c not in first],
    }
    cols = list(REPORT_NAMES.values())
    means = {
        part: {m: {c: _mean([rows[k][m][c] for k in clips]) for c in cols} for m in MEASURES}
        for part, clips in halves.items()
    }
    bars = {}
    for part in halves:
        mean = means[part]
        bars[part] = {
            c: {
                "ceiling": bool(mean["solve"][c] >= CEILING_FRACTION * mean["ceiling"][c])
                if np.isfinite(mean["solve"][c]) and np.isfinite(mean["ceiling"][c])
                else None,
                "own": bool(mean["own"][c] >= OWN_BAR)
                if c in OWN_BAR_SIGNALS and np.isfinite(mean["own"][c])
                else None,
            }
            for c in cols
        }
    coupling = [rows[c]["coupling"] for c in done if rows[c].get("coupling")]
    leak = {k: _mean([c[k] for c in coupling]) for k in coupling[0]} if coupling else {}
    return {"halves": halves, "means": means, "bars": bars, "coupling": leak}


def _cell(r: float) -> str:
    return f"{r:6.2f}" if np.isfinite(r) else f"{'-':>6s}"


def _verdict(ok: bool | None) -> str:
    return "-" if ok is None else ("PASS" if ok else "FAIL")


def print_tables(rows: dict, summary: dict) -> None:
    cols = list(REPORT_NAMES.values())
    head = f"{'clip':24s}" + "".join(f"{c:>7s}" for c in cols)
    for m in MEASURES:
        print(f"\nr, {MEASURE_TITLES[m]}")
        print(head + ("  capture" if m == "solve" else ""))
        for clip in sorted(rows):
            row = rows[clip]
            if "error" in row:
                print(f"{clip:24s} failed (exit {row['error']})")
                continue
            line = f"{clip:24s}" + "".join(f" {_cell(row[m][c])}" for c in cols)
            if m == "solve":
                s = row["capture_s"]
                line += "  " + ("  cached" if s is None else f"{s:6.1f} s")
            print(line)
        for part in ("all", "A", "B"):
            label = {"all": "mean", "A": "mean A (1st, 3rd..)", "B": "mean B (2nd, 4th..)"}
            mean = summary["means"][part][m]
            print(f"{label[part]:24s}" + "".join(f" {_cell(mean[c])}" for c in cols))
    print(
        "\nhow much there is to follow: head pose sd over the clip (degrees, judge / take) "
        "and the judge's gaze sd (eye widths)"
    )
    print(f"{'clip':24s}" + "".join(f"{c:>12s}" for c in ("yaw", "pitch", "roll", "gaze")))
    for clip in sorted(rows):
        sd = rows[clip].get("pose_sd")
        if sd and sd["take"]:
            cells = [
                f"{sd['judge'][c]:5.1f} /{sd['take'][c]:5.1f}" for c in ("yaw", "pitch", "roll")
            ]
            cells.append(f"{rows[clip]['gaze_sd']:.3f}")
            print(f"{clip:24s}" + "".join(f"{x:>12s}" for x in cells))
    if summary["coupling"]:
        print("\npose leaking into the judge's signals, mean r over clips (the take's pose):")
        print("  " + ", ".join(f"{k} {v:.2f}" for k, v in summary["coupling"].items()))
    print(
        f"\nbars (means over clips): solve >= {CEILING_FRACTION} x ceiling; own >= {OWN_BAR} "
        f"for {', '.join(OWN_BAR_SIGNALS)}"
    )
    print(
        f"{'signal':8s} {'solve':>6s} {'ceil':>6s} {'own':>6s}  {'solve/ceil':>10s}  "
        f"{'ceiling bar':>11s} {'own bar':>8s}   halves A | B: ceiling bar, own bar"
    )
    for c in cols:
        mean = summary["means"]["all"]
        s, g, o = mean["solve"][c], mean["ceiling"][c], mean["own"][c]
        ratio = s / g if np.isfinite(s) and np.isfinite(g) and g > 0 else float("nan")
        bar = summary["bars"]
        halves = " | ".join(
            f"{_verdict(bar[p][c]['ceiling'])} {_verdict(bar[p][c]['own'])}" for p in ("A", "B")
        )
        print(
            f"{c:8s} {_cell(s)} {_cell(g)} {_cell(o)}  {_cell(ratio):>10s}  "
            f"{_verdict(bar['all'][c]['ceiling']):>11s} {_verdict(bar['all'][c]['own']):>8s}"
            f"   {halves}"
        )


if __name__ == "__main__":
    raise SystemExit(main())
