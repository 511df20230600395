"""Ground truth of the whole face: renders of unseen ICT-FaceKit actors performing real
captures, captured back with ``fpc capture`` onto the ICT rig and the sample head.

1. **Actors.** ICT-FaceKit identities built with seed :data:`ACTOR_SEED` (the capture
   rig, as bench_real's, is ``build_ict_identities(npz, 6)`` with seed 0; identity 0 of
   every build is the generic face, so actors are identities 1 and 2 of their build),
   and a sample-head identity of seed :data:`ACTOR_SEED` (the sample rig's are seed 0).
   The ICT-FaceKit eyeLook keys move only the lids, so the actors' keys also turn the
   eyeballs, by the sample head's angles (:func:`add_eye_rotation`).
2. **Performance** (``bench/performance.py``). ``fpc capture`` of real recordings of the
   shared data onto the ICT rig gives per-frame weights and head rotations; the busiest
   window of each clip is replayed as the truth, then head turns (yaw +-30, pitch +-20,
   roll +-15 degrees and all three) over more replay, gaze sweeps (eyeLook keys), 3-frame
   blinks and a 0 -> 1 -> 0 sweep of every key alone (the ICT renders share the sweeps
   out, so together they sweep every key once; the sample-head actor sweeps them all).
   The source captures are made once per ``--out`` and frozen there (``source/``): a
   later, better solve does not change the truth of that folder.
3. **Renders.** Workbench, ``--size`` px (512), FXAA, the camera fixed in front of the
   unturned head; three lightings: ``studio`` (the renderer's studio light), ``side``
   (studio.sl turned 70 degrees in world space: a hard side light) and ``dim`` (rim.sl,
   exposure -0.5 and sensor noise); renders: ictA studio and side, ictB dim, sampleA
   studio. Kept in ``renders/``; a rerun renders only what is missing or whose truth or
   recipe (:data:`RENDER_VERSION`) changed.
4. **Capture** of each render folder (a folder of PNGs is a 25 fps video) with ``fpc
   capture`` onto (a) the ICT rig and (b) the sample head (8 identities), keys matched by
   name (base + side). The take of a folder is shared by both rigs and kept.
5. **Scores** (``bench/groundtruth_scores.py``) over all renders of a rig together: per
   key and per group r and MAE, weight error vs all-neutral, false activation, head-pose
   error, jitter; the bars of issue 18 with PASS/FAIL; per render and per segment kind.
   ``groundtruth.json`` in ``--out``.

``--rescore`` re-runs only capture + scores on the cached renders and takes (about 20 s
a rig on 2 cores); ``--fresh-takes`` also redoes the face mesh of each take. ``--quick``:
one render (ictA, studio light) of 216 frames, in its own folders.

Usage: ``OMP_NUM_THREADS=1 python bench/bench_groundtruth.py [--out DIR] [--data DIR]
[--quick] [--size 512] [--rig ict|sample|both] [--rescore] [--fresh-takes]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import groundtruth_scores as gs  # noqa: E402
import performance as pf  # noqa: E402
from run_all import machine_line  # noqa: E402

ACTOR_SEED = 1000
# name -> (head, identity index in build_ict_identities / build_sample_rig with ACTOR_SEED)
ACTORS = {"ictA": ("ict", 1), "ictB": ("ict", 2), "sampleA": ("sample", 1)}
RIG_IDENTITIES, SAMPLE_IDENTITIES = 6, 8
CLIPS = ("liveportrait_d3", "liveportrait_d10", "liveportrait_d14", "liveportrait_d18",
         "grid_bbaf2n")  # fmt: skip
QUICK_CLIPS = ("liveportrait_d10", "grid_bbaf2n")
RENDERS = (("ictA", "studio"), ("ictA", "side"), ("ictB", "dim"), ("sampleA", "studio"))
QUICK_RENDERS = (("ictA", "studio"),)
LIGHTINGS = {
    # name: (studio light or None for the renderer's own, z rotation rad, exposure, noise)
    "studio": (None, 0.0, 0.0, 0.0),
    "side": ("studio.sl", 1.2, 0.0, 0.0),
    "dim": ("rim.sl", 0.0, -0.5, 3.0),
}
# Bump when the renders of the same truth change (actors, materials, lights, engine).
RENDER_VERSION = 2  # 2: eyeLook keys turn the actors' eyeballs
VIDEO_SUFFIXES = (".mp4", ".mpg", ".flv", ".avi", ".mov")


def find_data(data: str | Path | None) -> Path | None:
    """The shared data folder: ``--data``, ``$FPC_BENCH_DATA`` or ``../shared/data``."""
    import ict_rig

    npz = ict_rig.find_npz(data)
    return None if npz is None else npz.parent.parent


def render_name(actor: str, lighting: str, quick: bool) -> str:
    """The folder name of a render (quick renders hold another, shorter performance)."""
    return f"{actor}-{lighting}{'-quick' if quick else ''}"


def _video(data: Path, clip: str) -> Path | None:
    for suffix in VIDEO_SUFFIXES:
        path = data / "videos" / f"{clip}{suffix}"
        if path.is_file():
            return path
    return None


def _capture(blend: Path, video: Path, json_path: Path, take: Path, cache: Path) -> float:
    """``fpc capture`` of ``video`` onto ``blend``; seconds taken (raises on failure)."""
    from fpc.fpc_addon.cli import main as cli

    started = time.perf_counter()
    json_path.parent.mkdir(parents=True, exist_ok=True)
    code = cli.main(
        ["capture", "--blend", str(blend), "--video", str(video), "--json", str(json_path)]
        + ["--take", str(take), "--cache", str(cache), "--overwrite"]
    )
    if code:
        raise RuntimeError(f"fpc capture of {video} onto {blend.name} failed (status {code})")
    return time.perf_counter() - started


# ---------------------------------------------------------------------------------------
# rigs, sources, actors


def make_rigs(out: Path, npz: Path, rigs: list[str]) -> dict[str, Path]:
    """The capture rigs' .blend files (made once): ICT 6 identities seed 0, sample 8."""
    import bpy

    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig

    paths = {}
    for rig in rigs:
        blend = out / "rigs" / f"{rig}.blend"
        paths[rig] = blend
        if blend.is_file():
            continue
        blend.parent.mkdir(parents=True, exist_ok=True)
        if rig == "sample":
            save_sample_rig(blend, identities=SAMPLE_IDENTITIES)
            continue
        from ict_rig import build_ict_identities

        bpy.ops.wm.read_factory_settings(use_empty=True)
        for i, obj in enumerate(build_ict_identities(npz, RIG_IDENTITIES, seed=0)):
            obj["fpc_identity"] = i
        bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    return paths


def load_sources(out: Path, data: Path, clips: tuple[str, ...], ict_blend: Path) -> list:
    """Real captures onto the ICT rig (``source/<clip>.json``, made once and kept)."""
    from fpc.core.solve.export import read_head_euler, read_weights_json

    sources = []
    for clip in clips:
        path = out / "source" / f"{clip}.json"
        if not path.is_file():
            video = _video(data, clip)
            if video is None:
                print(f"groundtruth: source clip {clip} not in {data / 'videos'}; left out")
                continue
            seconds = _capture(
                ict_blend, video, path, out / "source" / f"{clip}.fpctake", out / "cache" / "ict"
            )
            print(f"groundtruth: source {clip} captured onto the ICT rig in {seconds:.1f} s")
        names, _, fps, weights = read_weights_json(path)
        sources.append(pf.Source(clip, names, weights, fps, read_head_euler(path)))
    return sources


def build_actors(npz: Path, names: list[str]) -> dict:
    """The actor objects in a fresh scene (identities of the ACTOR_SEED builds)."""
    import bpy
    from ict_rig import build_ict_identities

    from fpc.fpc_addon.bpy_io.sample_rig import build_sample_rig

    bpy.ops.wm.read_factory_settings(use_empty=True)
    actors = {}
    for head in ("ict", "sample"):
        mine = [n for n in names if ACTORS[n][0] == head]
        if not mine:
            continue
        count = max(ACTORS[n][1] for n in mine) + 1
        if head == "ict":
            objects = build_ict_identities(npz, count, seed=ACTOR_SEED)
        else:
            objects = build_sample_rig(count, seed=ACTOR_SEED, origin=(0.0, 2.0, 0.0))
        for n in mine:
            actors[n] = objects[ACTORS[n][1]]
            if head == "ict":
                add_eye_rotation(actors[n], npz)
    return actors


def eye_rotation_deltas(basis: np.ndarray, eyes: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per eyeLook key, the ``(V, 3)`` offsets that turn the eyeballs as the sample head's
    keys do at weight 1 (FPC axes: +X the subject's left, looking -Y, +Z up).

    ``eyes``: ``"L"`` / ``"R"`` -> the vertex indices of that eyeball (iris and sclera);
    each turns about its centroid. Out and in are away from and towards the nose.
    """
    from fpc.core.sample_head.keys import EYE_LOOK_HORIZONTAL, EYE_LOOK_VERTICAL

    def about_z(a: float) -> np.ndarray:  # turns the front (-Y) towards +X for a > 0
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def about_x(a: float) -> np.ndarray:  # turns the front (-Y) up (+Z) for a < 0
        c, s = np.cos(a), np.sin(a)
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])

    out = {}
    for side, idx in eyes.items():
        outward = 1.0 if side == "L" else -1.0  # the subject's left eye looks out to +X
        turns = {
            "Out": about_z(outward * EYE_LOOK_HORIZONTAL),
            "In": about_z(-outward * EYE_LOOK_HORIZONTAL),
            "Up": about_x(-EYE_LOOK_VERTICAL),
            "Down": about_x(EYE_LOOK_VERTICAL),
        }
        p = basis[idx].astype(np.float64)
        centre = p.mean(0)
        for direction, rot in turns.items():
            delta = np.zeros_like(basis, dtype=np.float64)
            delta[idx] = (p - centre) @ rot.T + centre - p
            out[f"eyeLook{direction}_{side}"] = delta
    return out


def add_eye_rotation(obj, npz: Path) -> None:
    """Make the actor's eyeLook keys turn its eyeballs: the ICT-FaceKit keys move only
    the lids (the eyes turn in the model's engine), so without this a gaze truth would
    not be seen in the renders."""
    data = np.load(npz)
    mats = [str(m) for m in data["material_names"]]
    faces, material = data["faces"], data["face_material"]
    eyes = {}
    for side, word in (("L", "Left"), ("R", "Right")):
        sel = np.isin(material, [mats.index(f"M_Iris{word}"), mats.index(f"M_Sclera{word}")])
        idx = np.unique(faces[sel])
        eyes[side] = idx[idx >= 0]
    blocks = obj.data.shape_keys.key_blocks
    basis = np.empty(len(obj.data.vertices) * 3, np.float32)
    blocks["Basis"].data.foreach_get("co", basis)
    basis = basis.reshape(-1, 3)
    for key, delta in eye_rotation_deltas(basis, eyes).items():
        co = np.empty(basis.size, np.float32)
        blocks[key].data.foreach_get("co", co)
        blocks[key].data.foreach_set("co", (co.reshape(-1, 3) + delta).astype(np.float32).ravel())


# ---------------------------------------------------------------------------------------
# rendering


def _apply_lighting(scene, lighting: str) -> float:
    """Set the Workbench light of ``lighting``; returns the noise sigma (8-bit levels)."""
    light, rotate, exposure, noise = LIGHTINGS[lighting]
    shading = scene.display.shading
    if light is not None:
        shading.studio_light = light
    shading.use_world_space_lighting = rotate != 0.0
    shading.studiolight_rotate_z = rotate
    scene.view_settings.exposure = exposure
    scene.display.render_aa = "FXAA"
    return noise


def render_performance(obj, perf: pf.Performance, folder: Path, size: int, lighting: str) -> int:
    """Render every frame of ``perf`` missing from ``folder`` (``{t:05d}.png``); returns
    how many were rendered."""
    import bpy
    import cv2
    from mathutils import Matrix

    from fpc.core.common.fileio import atomic_output
    from fpc.core.common.quiet import quiet_descriptor
    from fpc.fpc_addon.bpy_io.rig import shape_key_names
    from fpc.fpc_addon.render.scene import SceneRenderer, frame_camera
    from fpc.fpc_addon.render.turned_head import MARGIN, camera_rotation, head_pivot

    todo = [t for t in range(len(perf)) if not (folder / f"{t:05d}.png").is_file()]
    if not todo:
        return 0
    folder.mkdir(parents=True, exist_ok=True)
    names = shape_key_names(obj)
    cols = [perf.key_names.index(k) if k in perf.key_names else -1 for k in names]
    framing = frame_camera(obj, margin=MARGIN)
    pivot = head_pivot(obj)
    base = obj.matrix_world.copy()
    to_pivot, from_pivot = Matrix.Translation(pivot.tolist()), Matrix.Translation((-pivot).tolist())
    scene = bpy.context.scene
    saved = {
        "light": scene.display.shading.studio_light,
        "world": scene.display.shading.use_world_space_lighting,
        "rotate": scene.display.shading.studiolight_rotate_z,
    }
    rng = np.random.default_rng(len(perf))
    try:
        with SceneRenderer([obj], framing, size=size) as renderer:
            renderer.show(0)  # the camera stays in front of the unturned head
            noise = _apply_lighting(scene, lighting)
            for t in todo:
                w = np.array([perf.weights[t, c] if c >= 0 else 0.0 for c in cols], np.float32)
                renderer.pose(0, w, names)
                rot = Matrix(camera_rotation(perf.euler[t]).tolist()).to_4x4()
                obj.matrix_world = base @ to_pivot @ rot @ from_pivot
                bpy.context.view_layer.update()
                with atomic_output(folder / f"{t:05d}.png") as tmp:
                    scene.render.filepath = str(tmp)
                    with quiet_descriptor(1):
                        bpy.ops.render.render(write_still=True)
                    if noise > 0:
                        img = cv2.imread(str(tmp)).astype(np.float32)
                        img += rng.normal(0.0, noise, img.shape)
                        cv2.imwrite(str(tmp), np.clip(img, 0, 255).astype(np.uint8))
    finally:
        obj.matrix_world = base
        shading = scene.display.shading
        shading.studio_light = saved["light"]
        shading.use_world_space_lighting = saved["world"]
        shading.studiolight_rotate_z = saved["rotate"]
    return len(todo)


def prepare_renders(args, out: Path, npz: Path, sources: list, renders) -> dict:
    """Truth and frames of every (actor, lighting); returns timings. A render whose truth
    changed is redone (and its take dropped)."""
    key_names = [str(k) for k in np.load(npz)["expression_names"]]
    plan = pf.QUICK_PLAN if args.quick else pf.Plan()
    sweeps = pf.sweep_keys(key_names)
    actors = None
    timings = {}
    for name, actor, lighting in renders:
        # the renders of one head share its sweeps out: together they sweep every key once
        same_head = [r for r in renders if ACTORS[r[1]][0] == ACTORS[actor][0]]
        part = [r[0] for r in same_head].index(name)
        i = [r[0] for r in renders].index(name)
        folder = out / "renders" / name
        truth_path = out / "renders" / f"{name}.truth.npz"
        perf = pf.build_performance(
            key_names, sources, plan, pf.split_sweeps(sweeps, len(same_head), part), seed=i
        )
        recipe = {"version": RENDER_VERSION, "actor": actor, "actor_seed": ACTOR_SEED,
                  "lighting": list(LIGHTINGS[lighting]), "size": args.size}  # fmt: skip
        recipe_path = out / "renders" / f"{name}.json"
        old = json.loads(recipe_path.read_text()) if recipe_path.is_file() else None
        if truth_path.is_file() and not pf.Performance.load(truth_path).same_as(perf):
            print(f"groundtruth: {name}: the truth changed; rendering it again")
            shutil.rmtree(folder, ignore_errors=True)
        elif old is not None and old != recipe:
            print(f"groundtruth: {name}: the render recipe changed; rendering it again")
            shutil.rmtree(folder, ignore_errors=True)
        perf.save(truth_path)
        recipe_path.write_text(json.dumps(recipe))
        missing = [t for t in range(len(perf)) if not (folder / f"{t:05d}.png").is_file()]
        if not missing:
            continue
        if actors is None:
            actors = build_actors(npz, sorted({r[1] for r in renders}))
        shutil.rmtree(out / "takes" / f"{name}.fpctake", ignore_errors=True)
        started = time.perf_counter()
        count = render_performance(actors[actor], perf, folder, args.size, lighting)
        seconds = time.perf_counter() - started
        timings[name] = {"frames": count, "render_s": round(seconds, 1)}
        print(
            f"groundtruth: rendered {count} frames of {name} at {args.size} px in "
            f"{seconds:.1f} s ({seconds / max(count, 1):.2f} s a frame)",
            flush=True,
        )
    return timings


# ---------------------------------------------------------------------------------------
# capture and scores


def capture_renders(out: Path, rig: str, blend: Path, renders) -> dict:
    """``fpc capture`` of every render folder onto ``blend``; seconds per render."""
    seconds = {}
    for name, _, _ in renders:
        seconds[name] = round(
            _capture(
                blend,
                out / "renders" / name,
                out / "captures" / rig / f"{name}.json",
                out / "takes" / f"{name}.fpctake",
                out / "cache" / rig,
            ),
            1,
        )
    return seconds


def _solved_in_truth_order(json_path: Path, truth_names: list[str]):
    """The capture's weights in ``truth_names`` order (0 for keys the rig lacks), its head
    rotation and the names that did not map."""
    from fpc.core.solve.export import read_head_euler, read_weights_json

    names, _, _, weights = read_weights_json(json_path)
    mapping = gs.match_names(truth_names, names)
    solved = np.zeros((len(weights), len(truth_names)), np.float32)
    for j, key in enumerate(truth_names):
        if key in mapping:
            solved[:, j] = weights[:, names.index(mapping[key])]
    unmapped = [k for k in truth_names if k not in mapping]
    return solved, read_head_euler(json_path), unmapped


def score_rig(out: Path, rig: str, renders) -> dict:
    """Scores of one rig over all renders together, per render and per segment kind."""
    truths, solveds, t_eul, s_eul, breaks, kinds = [], [], [], [], [], []
    per_render, unmapped = {}, set()
    names = None
    for name, _, _ in renders:
        perf = pf.Performance.load(out / "renders" / f"{name}.truth.npz")
        names = perf.key_names
        solved, head, missing = _solved_in_truth_order(
            out / "captures" / rig / f"{name}.json", names
        )
        unmapped.update(missing)
        n = min(len(solved), len(perf))
        if n < len(perf):
            print(f"groundtruth: {rig} {name}: {len(solved)} solved frames of {len(perf)}")
        head = np.zeros((n, 3)) if head is None else head[:n]
        sc = gs.score(perf.weights[:n], solved[:n], names, perf.euler[:n], head)
        per_render[name] = {k: v for k, v in sc.items() if k not in ("per_key",)}
        breaks.append(sum(len(t) for t in truths))
        truths.append(perf.weights[:n])
        solveds.append(solved[:n])
        t_eul.append(perf.euler[:n])
        s_eul.append(head)
        kinds.append(perf.labels()[:n])
    truth, solved = np.concatenate(truths), np.concatenate(solveds)
    report = gs.score(truth, solved, names, np.concatenate(t_eul), np.concatenate(s_eul), breaks)
    kind = np.concatenate(kinds)
    report["segments"] = {
        k: {
            "frames": int((kind == k).sum()),
            "mae": float(np.abs(solved[kind == k] - truth[kind == k]).mean()),
            "neutral_mae": float(np.abs(truth[kind == k]).mean()),
        }
        for k in dict.fromkeys(kind.tolist())
    }
    head_frames = kind == "head"
    if head_frames.any():
        report["head_segments"] = gs.head_pose_errors(
            np.concatenate(t_eul)[head_frames], np.concatenate(s_eul)[head_frames]
        )
    report["per_render"] = per_render
    report["unmapped_keys"] = sorted(unmapped)
    report["bars"] = gs.bars(report)
    return report


def take_landmark_motion(take_path: Path) -> np.ndarray:
    """``(T, F)`` what the solve reads of each frame of a take: both halves' landmark
    motion from the take's rest face (:func:`fpc.core.pipeline.takes.fit_offsets`) and the
    gaze weights measured from the irises."""
    from fpc.core.common.regions import HALVES
    from fpc.core.pipeline import takes
    from fpc.core.take.store import Take

    motion = takes.take_motion(Take.open(take_path))
    offsets = takes.fit_offsets(motion)
    parts = [offsets[h] for h in HALVES]
    if motion.gaze:
        parts.append(np.stack([motion.gaze[k] for k in sorted(motion.gaze)], 1))
    return np.hstack(parts).astype(np.float64)


def landmark_ceiling(out: Path, renders) -> dict | None:
    """Scores of :func:`groundtruth_scores.linear_read` over all renders: what a linear
    read of the takes' landmarks reaches when trained on the other actors' renders (None
    with fewer than two actors). It does not depend on the capture rig."""
    if len({actor for _, actor, _ in renders}) < 2:
        return None
    features, truths, actors, names = [], [], [], None
    for name, actor, _ in renders:
        perf = pf.Performance.load(out / "renders" / f"{name}.truth.npz")
        x = take_landmark_motion(out / "takes" / f"{name}.fpctake")
        n = min(len(x), len(perf))
        features.append(x[:n])
        truths.append(perf.weights[:n])
        actors += [actor] * n
        names = perf.key_names
    truth = np.concatenate(truths)
    read = gs.linear_read(np.concatenate(features), truth, actors)
    rep = gs.score(truth, read, names)
    rep.pop("per_key")
    return rep


# ---------------------------------------------------------------------------------------
# printing


def _f(x: float, spec: str = "5.2f") -> str:
    width = int(spec.split(".")[0])
    return f"{x:{spec}}" if x is not None and np.isfinite(x) else f"{'-':>{width}}"


def print_rig(rig: str, rep: dict) -> None:
    print(
        f"\n=== {rig} rig: {rep['frames']} frames, {rep['moving_keys']} of {rep['keys']} keys "
        "move in the truth ==="
    )
    print(f"{'group':<12} {'keys':>4} {'median r':>8} {'median MAE':>10}")
    for group, g in rep["groups"].items():
        print(
            f"{group:<12} {g['keys']:4d} {_f(g['median_r'], '8.3f')} {_f(g['median_mae'], '10.4f')}"
        )
    print("per key (moving in the truth): r / MAE")
    moving = [(k, v) for k, v in rep["per_key"].items() if v["moves"]]
    cells = [f"{k:<17} {_f(v['r'], '5.2f')} {_f(v['mae'], '6.3f')}" for k, v in moving]
    for i in range(0, len(cells), 3):
        print("   ".join(cells[i : i + 3]))
    still = [k for k, v in rep["per_key"].items() if not v["moves"]]
    if still:
        print(f"still in the truth: {', '.join(still)}")
    print(
        f"weight MAE {rep['mae']:.4f} (all-neutral {rep['neutral_mae']:.4f}, ratio "
        f"{rep['mae_ratio']:.2f}); false activation {rep['false_activation']:.4f} on "
        f"{100 * rep['zero_entries']:.0f}% of entries; jitter {rep['jitter']:.4f} "
        f"(truth {rep['truth_jitter']:.4f}, x{rep['jitter_ratio']:.2f})"
    )
    fast = rep.get("fast_events", {})
    print(
        "fast events, depth solved / truth: "
        + "; ".join(
            f"{label} {e['count']}: {_f(e['solved_depth'])} / {_f(e['truth_depth'])} "
            f"(kept {_f(e['kept'])})"
            for label, e in fast.items()
        )
    )
    print(
        "head pose mean abs error, deg (all frames / head segments), offset removed: "
        + ", ".join(
            f"{a} {_f(rep[f'head_mae_{a}'])} / {_f(rep.get('head_segments', {}).get(f'head_mae_{a}', float('nan')))}"
            f" (r {_f(rep[f'head_r_{a}'])}, offset {_f(rep[f'head_offset_{a}'], '5.1f')})"
            for a in gs.AXES
        )
    )
    print(f"{'segments':<10} {'frames':>6} {'MAE':>7} {'neutral':>7}")
    for kind, s in rep["segments"].items():
        print(f"{kind:<10} {s['frames']:6d} {s['mae']:7.4f} {s['neutral_mae']:7.4f}")
    print(
        f"{'render':<14} {'frames':>6} {'med r':>6} {'min grp':>7} {'MAE/neut':>8} {'false':>6} "
        f"{'yaw':>5} {'pitch':>5} {'roll':>5}"
    )
    for name, r in rep["per_render"].items():
        print(
            f"{name:<14} {r['frames']:6d} {_f(r['median_r'], '6.3f')} {_f(r['min_group_r'], '7.3f')} "
            f"{_f(r['mae_ratio'], '8.2f')} {_f(r['false_activation'], '6.3f')} "
            + " ".join(_f(r[f"head_mae_{a}"]) for a in gs.AXES)
        )
    if rep["unmapped_keys"]:
        print(f"truth keys the rig lacks (solved as 0): {', '.join(rep['unmapped_keys'])}")
    ceiling = rep.get("landmark_ceiling")
    if ceiling:
        print(
            "landmark ceiling (a linear read of the take's landmarks trained on the other "
            f"actors): median r {_f(ceiling['median_r'], '5.3f')}, groups "
            + " / ".join(
                f"{g} {_f(v['median_r'])}" for g, v in ceiling["groups"].items() if v["keys"]
            )
            + f"; weight error ratio {_f(ceiling['mae_ratio'])}, false activation "
            f"{_f(ceiling['false_activation'], '6.4f')}"
        )
    print("bars of issue 18:")
    for b in rep["bars"]:
        print(
            f"  {b['bar']:<36} {_f(b['value'], '7.3f')} {b['op']} {b['threshold']:.3f}  "
            f"{'PASS' if b['pass'] else 'FAIL'}"
        )


# ---------------------------------------------------------------------------------------
# main


def code_state() -> dict:
    """The commit measured and the files changed since (the solve is often measured
    uncommitted)."""
    import subprocess

    def git(*cmd: str) -> str:
        try:
            run = subprocess.run(["git", *cmd], cwd=HERE.parent, capture_output=True, text=True)
        except OSError:
            return ""
        return run.stdout if run.returncode == 0 else ""

    changed = [line[3:] for line in git("status", "--porcelain").splitlines() if line[3:]]
    return {"commit": git("rev-parse", "HEAD").strip(), "changed": changed}


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, float | np.floating):
        return None if not np.isfinite(x) else round(float(x), 5)
    if isinstance(x, np.integer | np.bool_):
        return x.item()
    return x


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_out/groundtruth"))
    parser.add_argument("--data", default=None, help="shared data folder (FPC_BENCH_DATA)")
    parser.add_argument("--quick", action="store_true", help="one render of 216 frames")
    parser.add_argument("--size", type=int, default=512, help="render side in px")
    parser.add_argument("--rig", choices=("ict", "sample", "both"), default="both")
    parser.add_argument(
        "--rescore", action="store_true", help="only capture + scores on the cached renders"
    )
    parser.add_argument(
        "--fresh-takes", action="store_true", help="redo the face mesh of every take"
    )
    args = parser.parse_args(argv)
    t_start = time.perf_counter()
    data = find_data(args.data)
    if data is None:
        print("bench_groundtruth: no ICT-FaceKit data (give --data or set FPC_BENCH_DATA); skipped")
        return 0
    from fpc.core.take import face_mesh

    if not face_mesh.available():
        print("bench_groundtruth: MediaPipe is not installed; skipped")
        return 0
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import ict_rig

    npz = ict_rig.find_npz(data)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    renders = [
        (render_name(a, lt, args.quick), a, lt)
        for a, lt in (QUICK_RENDERS if args.quick else RENDERS)
    ]
    rigs = ["ict", "sample"] if args.rig == "both" else [args.rig]
    print(f"machine: {machine_line()}")
    print(
        f"ground truth bench{' (quick)' if args.quick else ''}: renders "
        f"{', '.join(r[0] for r in renders)} at {args.size} px; rigs {', '.join(rigs)}"
    )
    report: dict = {"machine": machine_line(), "code": code_state(), "quick": args.quick,
                    "size": args.size, "timing": {}, "rigs": {}}  # fmt: skip
    blends = make_rigs(out, npz, sorted({"ict", *rigs}))
    if args.rescore:
        missing = [r[0] for r in renders if not (out / "renders" / f"{r[0]}.truth.npz").is_file()]
        if missing:
            print(f"bench_groundtruth: --rescore: no cached renders of {', '.join(missing)}")
            return 1
    else:
        t0 = time.perf_counter()
        sources = load_sources(out, data, QUICK_CLIPS if args.quick else CLIPS, blends["ict"])
        report["timing"]["sources_s"] = round(time.perf_counter() - t0, 1)
        report["sources"] = [s.name for s in sources]
        t0 = time.perf_counter()
        report["timing"]["renders"] = prepare_renders(args, out, npz, sources, renders)
        report["timing"]["render_s"] = round(time.perf_counter() - t0, 1)
    if args.fresh_takes:
        for name, _, _ in renders:
            shutil.rmtree(out / "takes" / f"{name}.fpctake", ignore_errors=True)
    for rig in rigs:
        t0 = time.perf_counter()
        report["timing"][f"capture_{rig}"] = capture_renders(out, rig, blends[rig], renders)
        report["rigs"][rig] = score_rig(out, rig, renders)
        report["timing"][f"capture_{rig}_s"] = round(time.perf_counter() - t0, 1)
    ceiling = landmark_ceiling(out, renders)
    for rig in rigs:
        report["rigs"][rig]["landmark_ceiling"] = ceiling
        print_rig(rig, report["rigs"][rig])
    report["total_s"] = round(time.perf_counter() - t_start, 1)
    print(f"\ntimings: {json.dumps(report['timing'])}; total {report['total_s']:.1f} s")
    name = "groundtruth_quick.json" if args.quick else "groundtruth.json"
    (out / name).write_text(json.dumps(_jsonable(report), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
