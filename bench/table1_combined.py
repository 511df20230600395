"""Issue 22's combined path, measured: the face mesh's 68 landmarks and the landmark
model's keypoints read together (``bench_table1.py --rows combined``, after ``ours``).

Two ways of reading both, beside each alone, all solved as ``fpc capture`` solves a
face-mesh take (the rig's 1,000 augmented examples, gaze, and the landmark fit):

* **One feature set per region** (:func:`core.expression.features.combine`): expression
  encoders trained alike on dataset A's 6 identities (the row's schedule, no actor takes)
  on the landmarks, on the keypoints, and on both (input jitter off, and on as the
  landmark encoders have it). The take's landmarks are read as ``fpc capture`` reads them
  (frontalised, each half from its rest face); its keypoints through the shifted detector
  (Sec. 5.4), from their median; the rig's examples are projected (landmarks) and read
  from the landmark model's renders of the rig (keypoints; the same poses).
* **Both codes side by side**: the rig's own face-mesh encoder (the default path) and the
  keypoint encoder, each scaled to unit spread over the examples, the keypoints' weighed
  ``LATE_WEIGHTS`` in the matching's distances.

Each is solved with the matching alone (fit share 0) and with the landmark fit (the
default shares), on the 8 held-out recordings and on the 8 training recordings (the
motion model saw these, none of the encoders did); eq. 11 of the held-out identities'
renders is given for the dataset encoders.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from bench_motion_matching import eq11
from judge import score

from fpc.core.common.regions import HALVES
from fpc.core.expression import features as ft
from fpc.core.expression.encoder import EncoderBundle
from fpc.core.expression.training import Schedule, train_expression_encoders
from fpc.core.motion.status import read_status
from fpc.core.pipeline.feature_sets import dataset_features, landmark_features, load_motion_model
from fpc.core.pipeline.solving import solve_dense
from fpc.core.rig.dataset import Dataset
from fpc.core.solve.inputs import SolveInputs

PARTS = ("landmarks", "keypoints", "both")
# encoder name -> (its part, input jitter)
ENCODERS = {
    "landmarks": ("landmarks", True),
    "keypoints": ("keypoints", False),
    "both": ("both", False),
    "both, jitter": ("both", True),
}
LATE_WEIGHTS = (0.5, 1.0)
SOLVES = (("matching alone", 0.0), ("+ landmark fit", None))


def with_both(landmarks: ft.Features, keypoints: ft.Features) -> dict[str, ft.Features]:
    """Part -> features of the same frames: each source alone and the two combined."""
    return {
        "landmarks": landmarks,
        "keypoints": keypoints,
        "both": ft.combine(landmarks, keypoints),
    }


def dataset_parts(dataset: Dataset, model) -> list[dict[str, ft.Features]]:
    """Each identity's :func:`with_both` of its projected landmarks and ``model``'s
    keypoints of its renders (both from their median)."""
    exact = dataset_features(dataset, ft.EXACT)
    motion = dataset_features(dataset, ft.MOTION, model)
    return [with_both(a, b) for a, b in zip(exact, motion, strict=True)]


def train_encoders(
    out: Path, model_path: Path, parts: list[dict[str, ft.Features]], schedule_scale: float
) -> dict[str, EncoderBundle]:
    """:data:`ENCODERS` trained on ``parts`` (kept in ``out/models``, keyed on the model)."""
    tag = read_status(model_path)["checksum"][:12]
    bundles = {}
    for name, (part, jitter) in ENCODERS.items():
        path = out / "models" / f"combined_{name.replace(', ', '_')}_{tag}.pt"
        if not path.is_file():
            schedule = replace(Schedule().scaled(schedule_scale), jitter=jitter)
            feats = [p[part] for p in parts]
            train_expression_encoders(feats, schedule, config_extra={"image_size": 256}).save(path)
        bundles[name] = EncoderBundle.load(path)
    return bundles


def rig_examples(target, model_path: Path, cache: Path) -> tuple[np.ndarray, dict]:
    """The face-mesh path's example poses on ``target`` (the neutral, the library, the
    augmented poses) and their :func:`with_both` features: projected landmarks from the
    neutral, and the landmark model's keypoints of the rig's renders (read from or kept in
    ``cache``, as ``fpc capture --encoder`` keeps them)."""
    from fpc import api
    from fpc.fpc_addon.bpy_io.rig import rig_spec_from_object
    from fpc.fpc_addon.render.library import DENSE_EXAMPLES, project_landmarks
    from fpc.fpc_addon.render.motion_library import rig_keypoints

    spec = rig_spec_from_object(target)
    library = api._library("builtin", spec.key_names, lambda _m: None)
    found = rig_keypoints(target, spec, library, model_path, cache, DENSE_EXAMPLES)
    rows = np.r_[0, 1 + found.keys : len(found.poses)]
    poses = found.poses[rows]
    landmarks = project_landmarks([target], poses, spec.key_names)[0]
    return poses, with_both(
        landmark_features(landmarks, rest_frame=0), ft.select(found.relative(), rows)
    )


def take_parts(take, model) -> dict[str, dict[str, ft.Features]]:
    """Half -> :func:`with_both` of a take: its landmarks as ``fpc capture`` reads them and
    its shifted-detector keypoints from their median, at every frame."""
    from fpc.core.pipeline import takes as tk
    from fpc.core.pipeline.calibration import face_features

    landmarks, cal, _filled = tk._calibrated_landmarks(take, None, tk.take_motion(take), print)
    frames, raw = tk.take_motion_features(take, model, shifted=True)
    keypoints = ft.features_at_frames(frames, ft.relative_to_rest(raw, None), take.frame_count)
    return {h: with_both(f, keypoints) for h, f in face_features(landmarks, cal).items()}


def _spread(codes: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(codes - codes.mean(axis=0)))))


def variants(
    inputs: SolveInputs, take: dict, examples: dict, bundles: dict[str, EncoderBundle]
) -> dict[str, SolveInputs]:
    """Name -> the face-mesh path's ``inputs`` with the codes of each way of reading the
    take and the examples (the rig's own encoder: ``inputs`` as they are)."""
    count = len(inputs.library_weights)

    def coded(take_codes: dict, example_codes: dict) -> SolveInputs:
        library = {h: c[1 : 1 + count] for h, c in example_codes.items()}
        return replace(
            inputs, take_codes=take_codes, example_codes=example_codes, library_codes=library
        )

    out = {"the rig's face-mesh encoder (the default)": inputs}
    for name, (part, _jitter) in ENCODERS.items():
        bundle = bundles[name]
        out[f"dataset encoder, {name}"] = coded(
            {h: bundle.encode(take[h][part], h) for h in HALVES},
            {h: bundle.encode(examples[part], h) for h in HALVES},
        )
    keys = bundles["keypoints"]
    key_take = {h: keys.encode(take[h]["keypoints"], h) for h in HALVES}
    key_examples = {h: keys.encode(examples["keypoints"], h) for h in HALVES}
    for weight in LATE_WEIGHTS:
        take_codes, example_codes = {}, {}
        for h in HALVES:
            own, kp = _spread(inputs.example_codes[h]), _spread(key_examples[h])
            take_codes[h] = np.hstack([inputs.take_codes[h] / own, weight * key_take[h] / kp])
            example_codes[h] = np.hstack(
                [inputs.example_codes[h] / own, weight * key_examples[h] / kp]
            )
        out[f"rig encoder + keypoint codes x{weight:g}"] = coded(take_codes, example_codes)
    return out


def combined_scores(
    out: Path,
    blend: Path,
    clip_sets: dict[str, list[Path]],
    takes: dict[str, Path],
    judge,
    model_path: Path,
    ds_a: Dataset,
    ds_b: Dataset,
    schedule_scale: float,
) -> dict:
    """The combined path's ablation: ``range`` (encoder -> eq. 11 per half) and
    ``recordings``: for each of ``clip_sets`` (name -> clips), variant -> solve -> clip ->
    judge r."""
    from fpc import api
    from fpc.core.take.store import Take

    model = load_motion_model(model_path)
    parts_a = dataset_parts(ds_a, model)
    bundles = train_encoders(out, model_path, parts_a, schedule_scale)
    parts_b = dataset_parts(ds_b, model)
    res: dict = {"range": {}, "recordings": {}}
    for name, (part, _jitter) in ENCODERS.items():
        held_ids = [p[part] for p in parts_b]
        res["range"][name] = eq11(held_ids, parts_a[0][part], bundles[name].encode)
    api.open_blend(blend)
    target = api.target_rig(None)
    poses, examples = rig_examples(target, model_path, out / "cache")
    for set_name, clips in clip_sets.items():
        scores: dict[str, dict] = {}
        for video in clips:
            take = Take.open(takes[video.stem])
            inputs = api.prepare(take, target, None, cache=out / "cache")
            if not np.allclose(inputs.example_weights, poses):
                raise SystemExit("the face-mesh path's example poses differ from the rig's renders")
            lms = judge.cached_video_landmarks(video, out / "judge" / f"{video.stem}.npy")
            ways = variants(inputs, take_parts(take, model), examples, bundles)
            for name, way in ways.items():
                for solve, share in SOLVES:
                    weights = np.asarray(solve_dense(way, fit_share=share).weights)
                    cell = scores.setdefault(name, {}).setdefault(solve, {})
                    cell[video.stem] = score(weights, inputs.key_names, lms)
            print(f"  combined: {set_name} {video.stem}", flush=True)
        res["recordings"][set_name] = scores
    return res


def print_table(res: dict, mean_scores, fmt, signals) -> None:
    """The ablation as printed by ``bench_table1.py`` (``signals``: the judge's columns)."""
    print("\nCombined path (issue 22): eq. 11 of the held-out identities, full / upper / lower")
    for name, row in res["range"].items():
        print(f"  dataset encoder, {name:28s} {fmt(row)}")
    head = " ".join(f"{s:>6s}" for s in signals)
    for set_name, ways in res["recordings"].items():
        print(f"\nCombined path, {set_name} recordings, mean r {head}")
        for name, solves in ways.items():
            for solve, clips in solves.items():
                means = mean_scores(clips)
                print(
                    f"  {name + ', ' + solve:68s} " + " ".join(f"{means[s]:6.3f}" for s in signals)
                )
