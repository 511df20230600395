"""Head pose, frontalisation and gaze from MediaPipe Face Mesh, on renders of known truth.

Renders the sample head (``fpc_addon.bpy_io.sample_rig``) and, when the shared data is
present, the ICT-FaceKit head (``bench/ict_rig.py``) with Workbench, runs
``core.take.face_mesh.FaceMeshDetector`` (static images) on every image and measures:

1. Head pose (``core.take.head_pose``): each head is turned (the mesh object rotates
   about the head's centre, the camera stays) by known (yaw, pitch, roll): one-axis
   sweeps to yaw +-30, pitch +-20, roll +-15 degrees, the 8 corners of that box and
   random combinations, each in a few expressions. Printed: the detection rate and the error
   of ``estimate_head_pose`` per axis (mean / max abs, degrees) and geodesic, for the
   frontal neutral render as the reference (depth 1.0 and ``ANGLE_DEPTH_SCALE``) and for
   the take's own levelled median reference (``absolute=True``, what a user gets).
2. Frontalisation: 2-D distances of the iBUG 68 points (``face_mesh.to_ibug68``) over the
   outer eye-corner distance (mouth width, lip gap, lid gaps, brow heights, mouth corner
   and chin to the nose), compared between every turned render and the frontal render
   of the same expression: mean abs change on the raw points and on the frontalised
   points (``head_pose.frontalise`` with the take's absolute pose), and their ratio, next
   to the expression signal (range of each distance over the frontal expressions).
3. Gaze (``core.solve.gaze``), sample head only: eyeLook keys at known horizontal and
   vertical weights, head frontal and slightly turned. Pearson r of the iris offsets
   (frontalised with the reference's eye corners, and raw image points) and of the signed
   ``gaze_weights`` with the true eye rotation (the effective angle of the linear-blend
   keys), per eye and for the mean of the eyes, plus the weights' MAE against the keys.

Default: 256 px, 5 expressions x 27 head poses per head plus 100 gaze renders (370
renders, under a minute on 2 cores); ``--quick``: 3 x 9 poses per head and 18 gaze
renders (72 renders, about 10 s).

Usage: ``OMP_NUM_THREADS=1 python bench/bench_head_pose.py [--out DIR] [--data DIR]
[--size 256] [--quick] [--skip-ict]`` (``--out`` gets ``head_pose.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from performance import gaze_key_weights  # noqa: E402
from run_all import machine_line  # noqa: E402

AXES = ("yaw", "pitch", "roll")

EXPRESSIONS: dict[str, dict[str, float]] = {
    "neutral": {},
    "jaw_open": {"jawOpen": 0.6, "mouthFunnel": 0.2},
    "brows_up": {
        "browInnerUp_L": 0.8,
        "browInnerUp_R": 0.8,
        "browOuterUp_L": 0.6,
        "browOuterUp_R": 0.6,
        "eyeWide_L": 0.5,
        "eyeWide_R": 0.5,
    },
    "smile": {
        "mouthSmile_L": 0.8,
        "mouthSmile_R": 0.8,
        "cheekSquint_L": 0.4,
        "cheekSquint_R": 0.4,
    },
    "frown_squint": {
        "browDown_L": 0.7,
        "browDown_R": 0.7,
        "eyeSquint_L": 0.6,
        "eyeSquint_R": 0.6,
        "noseSneer_L": 0.5,
        "noseSneer_R": 0.5,
        "mouthFrown_L": 0.5,
        "mouthFrown_R": 0.5,
    },
}
QUICK_EXPRESSIONS = ("neutral", "jaw_open", "brows_up")

# iBUG 68 distances (2-D), each over the outer eye-corner distance 36-45. An entry is a
# pair of point groups; a group's mean is the end of the distance.
FEATURES: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    "mouth width": ((48,), (54,)),
    "lip gap": ((62,), (66,)),
    "lid gap R": ((37, 38), (41, 40)),
    "lid gap L": ((43, 44), (47, 46)),
    "brow height R": ((19,), (36, 39)),
    "brow height L": ((24,), (42, 45)),
    "corner-nose R": ((48,), (33,)),
    "corner-nose L": ((54,), (33,)),
    "chin-nose": ((8,), (33,)),
}
IOD_POINTS = (36, 45)

GAZE_HEADS_FULL = ((0.0, 0.0, 0.0), (12.0, 0.0, 0.0), (-12.0, 0.0, 0.0), (-10.0, -6.0, 5.0))
GAZE_HEADS_QUICK = ((0.0, 0.0, 0.0), (12.0, 0.0, 0.0))
GAZE_LEVELS_FULL = (-1.0, -0.5, 0.0, 0.5, 1.0)
GAZE_LEVELS_QUICK = (-1.0, 0.0, 1.0)


@dataclass
class Spec:
    """One render: head rotation (yaw, pitch, roll) degrees and shape-key weights."""

    euler: tuple[float, float, float]
    weights: dict[str, float]
    expression: str = ""
    gaze: tuple[float, float] = (0.0, 0.0)  # (horizontal, vertical) eyeLook weight in [-1, 1]


@dataclass
class Rendered:
    """MediaPipe points of a rendered set and how long it took."""

    points: np.ndarray  # (N, 478, 3) px, NaN where no face was found
    render_s: float = 0.0
    detect_s: float = 0.0
    extra: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------
# specs


def pose_specs(quick: bool, seed: int = 0) -> list[Spec]:
    """Head poses x expressions: frontal, one-axis sweeps, corners and random combinations."""
    rng = np.random.default_rng(seed)
    if quick:
        poses = [(0, 0, 0), (-30, 0, 0), (30, 0, 0), (0, -20, 0), (0, 20, 0)]
        poses += [(0, 0, -15), (0, 0, 15)]
        corners, n_random = [], 2
        names = QUICK_EXPRESSIONS
    else:
        poses = [(0, 0, 0)]
        poses += [(y, 0, 0) for y in (-30, -15, 15, 30)]
        poses += [(0, p, 0) for p in (-20, -10, 10, 20)]
        poses += [(0, 0, r) for r in (-15, -7.5, 7.5, 15)]
        corners = [(y, p, r) for y in (-30, 30) for p in (-20, 20) for r in (-15, 15)]
        n_random = 6
        names = tuple(EXPRESSIONS)
    specs = []
    for name in names:
        rand = rng.uniform([-30, -20, -15], [30, 20, 15], size=(n_random, 3)).round(1)
        for e in [*poses, *corners, *map(tuple, rand.tolist())]:
            euler = (float(e[0]), float(e[1]), float(e[2]))
            specs.append(Spec(euler, EXPRESSIONS[name], expression=name))
    return specs


def gaze_specs(quick: bool) -> list[Spec]:
    """Every (h, v) gaze level in every head pose of the gaze set."""
    heads = GAZE_HEADS_QUICK if quick else GAZE_HEADS_FULL
    levels = GAZE_LEVELS_QUICK if quick else GAZE_LEVELS_FULL
    return [
        Spec(head, gaze_key_weights(h, v), gaze=(h, v))
        for head in heads
        for h in levels
        for v in levels
    ]


# ---------------------------------------------------------------------------------------
# rendering and detection


def render_and_detect(obj, specs: Sequence[Spec], size: int, tmp: Path, detector) -> Rendered:
    """Render ``specs`` of ``obj`` (Workbench, ``size`` px) and detect the face mesh in each."""
    from fpc.fpc_addon.render.turned_head import render_turned

    done = render_turned(
        obj, [s.euler for s in specs], [s.weights for s in specs], size, tmp, detector
    )
    return Rendered(done.points, done.render_s, done.detect_s)


# ---------------------------------------------------------------------------------------
# measurements


def _r(x: float, nd: int = 4) -> float | None:
    return None if not np.isfinite(x) else round(float(x), nd)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) < 1e-12 or np.std(b[ok]) < 1e-12:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def features(points: np.ndarray) -> np.ndarray:
    """``(N, F)`` :data:`FEATURES` of iBUG 68 points from mesh points, over the eye distance."""
    from fpc.core.take.face_mesh import to_ibug68

    xy = to_ibug68(points).astype(np.float64)
    iod = np.linalg.norm(xy[:, IOD_POINTS[1]] - xy[:, IOD_POINTS[0]], axis=-1)
    cols = []
    for a, b in FEATURES.values():
        pa, pb = xy[:, list(a)].mean(axis=1), xy[:, list(b)].mean(axis=1)
        cols.append(np.linalg.norm(pa - pb, axis=-1) / iod)
    return np.stack(cols, axis=-1)


def pose_errors(pose, truth: np.ndarray, ok: np.ndarray) -> dict:
    """Per-axis and geodesic errors (degrees) of ``pose`` against ``truth`` on rows ``ok``."""
    from fpc.core.take import head_pose as hp

    err = pose.euler[ok] - truth[ok]
    geo = hp.rotation_angle(pose.rotation[ok], hp.euler_to_rotation(truth[ok]))
    out: dict = {}
    for k, axis in enumerate(AXES):
        e = err[:, k]
        slope = np.polyfit(truth[ok, k], pose.euler[ok, k], 1)[0] if ok.sum() > 2 else np.nan
        out[axis] = {
            "mean_abs": _r(np.mean(np.abs(e)), 3),
            "max_abs": _r(np.max(np.abs(e)), 3),
            "bias": _r(np.mean(e), 3),
            "slope_est_vs_true": _r(slope, 3),
        }
    out["geodesic"] = {"mean": _r(np.mean(geo), 3), "max": _r(np.max(geo), 3)}
    return out


def measure_pose(points: np.ndarray, specs: Sequence[Spec]) -> dict:
    """Head-pose errors and the frontalised geometry change of one rig's pose renders."""
    from fpc.core.take import head_pose as hp

    truth = np.array([s.euler for s in specs], dtype=np.float64)
    expr = np.array([s.expression for s in specs])
    found = np.isfinite(points).all(axis=(1, 2))
    frontal = np.all(truth == 0, axis=1)
    result: dict = {"renders": len(specs), "detected": int(found.sum())}
    result["detection_rate"] = _r(found.mean())
    if found.sum() < 3:
        result["skipped"] = "fewer than 3 faces found"
        return result
    variants: dict[str, object] = {}
    ref = np.flatnonzero(frontal & (expr == "neutral") & found)
    if len(ref):
        reference = points[ref[0]]
        variants["ref = frontal neutral"] = hp.estimate_head_pose(points, reference)
        variants["  depth x0.8 (ANGLE_DEPTH_SCALE)"] = hp.estimate_head_pose(
            points, reference, depth_scale=hp.ANGLE_DEPTH_SCALE
        )
    take_pose = hp.estimate_head_pose(points, absolute=True)
    variants["ref = take median, absolute"] = take_pose
    result["pose"] = {
        name: pose_errors(pose, truth, found & pose.valid) for name, pose in variants.items()
    }
    # Expression geometry: each turned render against the frontal render of its expression.
    f_raw, f_front = features(points), features(hp.frontalise(points, take_pose))
    base = {e: np.flatnonzero(frontal & (expr == e) & found) for e in np.unique(expr)}
    rows = np.array(
        [not frontal[i] and found[i] and len(base[expr[i]]) > 0 for i in range(len(specs))]
    )
    base_idx = np.array([base[e][0] if len(base[e]) else 0 for e in expr])
    d_raw = np.abs(f_raw[rows] - f_raw[base_idx[rows]])
    d_front = np.abs(f_front[rows] - f_front[base_idx[rows]])
    fronts = np.array([f_raw[base[e][0]] for e in base if len(base[e])])
    signal = fronts.max(axis=0) - fronts.min(axis=0)
    geometry = {
        name: {
            "raw_mean": _r(d_raw[:, k].mean()),
            "frontalised_mean": _r(d_front[:, k].mean()),
            "ratio": _r(d_front[:, k].mean() / max(d_raw[:, k].mean(), 1e-12), 3),
            "raw_max": _r(d_raw[:, k].max()),
            "frontalised_max": _r(d_front[:, k].max()),
            "expression_signal": _r(signal[k]),
        }
        for k, name in enumerate(FEATURES)
    }
    geometry["all"] = {
        "raw_mean": _r(d_raw.mean()),
        "frontalised_mean": _r(d_front.mean()),
        "ratio": _r(d_front.mean() / max(d_raw.mean(), 1e-12), 3),
        "raw_max": _r(d_raw.max()),
        "frontalised_max": _r(d_front.max()),
        "expression_signal": _r(signal.mean()),
    }
    result["geometry_pairs"] = int(rows.sum())
    result["geometry"] = geometry
    return result


def true_angles(h: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Effective eye rotation (degrees) of the sample head's linear-blend eyeLook keys."""
    from fpc.core.sample_head.keys import EYE_LOOK_HORIZONTAL, EYE_LOOK_VERTICAL

    def effective(w: np.ndarray, theta: float) -> np.ndarray:
        return np.degrees(np.arctan2(w * np.sin(theta), 1.0 - np.abs(w) * (1.0 - np.cos(theta))))

    return effective(h, EYE_LOOK_HORIZONTAL), effective(v, EYE_LOOK_VERTICAL)


def _gaze_row(hv: np.ndarray, ang_h: np.ndarray, ang_v: np.ndarray, m: np.ndarray) -> dict:
    """Pearson r of ``hv`` (T, 2 eyes, 2) and its mean over the eyes against the truth."""
    return {
        "h_R": _r(_corr(hv[m, 0, 0], ang_h[m])),
        "h_L": _r(_corr(hv[m, 1, 0], ang_h[m])),
        "h_mean": _r(_corr(hv[m, :, 0].mean(axis=1), ang_h[m])),
        "v_R": _r(_corr(hv[m, 0, 1], ang_v[m])),
        "v_L": _r(_corr(hv[m, 1, 1], ang_v[m])),
        "v_mean": _r(_corr(hv[m, :, 1].mean(axis=1), ang_v[m])),
    }


def _signed(weights: dict[str, np.ndarray]) -> np.ndarray:
    """``(T, 2, 2)`` signed gaze weights [eye (R, L), (h + towards the subject's left, v + up)]."""
    out = np.empty((len(weights["eyeLookInRight"]), 2, 2))
    out[:, 0, 0] = weights["eyeLookInRight"] - weights["eyeLookOutRight"]
    out[:, 1, 0] = weights["eyeLookOutLeft"] - weights["eyeLookInLeft"]
    out[:, 0, 1] = weights["eyeLookUpRight"] - weights["eyeLookDownRight"]
    out[:, 1, 1] = weights["eyeLookUpLeft"] - weights["eyeLookDownLeft"]
    return out


def measure_gaze(points: np.ndarray, specs: Sequence[Spec]) -> dict:
    """Correlation of iris offsets and gaze weights with the true eye rotation."""
    from fpc.core.solve import gaze
    from fpc.core.take import head_pose as hp

    h = np.array([s.gaze[0] for s in specs])
    v = np.array([s.gaze[1] for s in specs])
    heads = np.array([s.euler for s in specs], dtype=np.float64)
    found = np.isfinite(points).all(axis=(1, 2))
    frontal = np.all(heads == 0, axis=1)
    result: dict = {"renders": len(specs), "detected": int(found.sum())}
    result["detection_rate"] = _r(found.mean())
    rest = np.flatnonzero(frontal & (h == 0) & (v == 0) & found)
    if len(rest) == 0 or found.sum() < 4:
        result["skipped"] = "the frontal rest render has no face"
        return result
    rest_frame = int(rest[0])
    pose = hp.estimate_head_pose(points, absolute=True)
    front = hp.frontalise(points, pose)
    ang_h, ang_v = true_angles(h, v)
    offsets = {
        "offsets, frontalised + ref corners": gaze.iris_offsets(front, pose.reference),
        "offsets, raw image + frame corners": gaze.iris_offsets(points),
    }
    rows: dict[str, dict] = {}
    for name, off in offsets.items():
        rows[name] = _gaze_row(off - off[rest_frame], ang_h, ang_v, found)
    rec = offsets["offsets, frontalised + ref corners"]
    per_eye = _signed(
        gaze.gaze_weights(rec, rest_frame, conjugate_vertical=False, conjugate_horizontal=False)
    )
    conj = _signed(gaze.gaze_weights(rec, rest_frame))
    for label, m in (("all heads", found), ("frontal head", found & frontal)):
        row = _gaze_row(per_eye, ang_h, ang_v, m)
        row["v_mean"] = _r(_corr(conj[m, 0, 1], ang_v[m]))  # the default: both eyes as one
        rows[f"gaze_weights, {label}"] = row
    if (~frontal).any():
        rows["  offsets (frontalised), turned heads"] = _gaze_row(
            rec - rec[rest_frame], ang_h, ang_v, found & ~frontal
        )
    result["correlation_with_true_rotation"] = rows
    per_head = {}
    for head in np.unique(heads, axis=0):
        m = np.all(heads == head, axis=1) & found
        per_head[str(tuple(round(float(x), 1) for x in head))] = {
            "r_h_mean": _r(_corr(conj[m, :, 0].mean(axis=1), ang_h[m])),
            "r_v": _r(_corr(conj[m, 0, 1], ang_v[m])),
            "mae_h": _r(np.mean(np.abs(conj[m, :, 0] - h[m, None]))),
            "mae_v": _r(np.mean(np.abs(conj[m, 0, 1] - v[m]))),
            "bias_v": _r(np.mean(conj[m, 0, 1] - v[m])),
        }
    result["gaze_weights_per_head_pose"] = per_head
    truth = np.stack([h, v], axis=-1)[:, None, :]
    err = np.abs(np.where(found[:, None, None], conj, np.nan) - truth)
    result["weight_mae"] = {
        "h_R": _r(np.nanmean(err[:, 0, 0])),
        "h_L": _r(np.nanmean(err[:, 1, 0])),
        "v": _r(np.nanmean(err[:, 0, 1])),
    }
    return result


# ---------------------------------------------------------------------------------------
# printing


def _fmt(x: float | None, spec: str = "6.3f") -> str:
    width = int(spec.split(".")[0])
    return f"{x:{spec}}" if x is not None else f"{'-':>{width}}"


def print_pose_table(results: dict[str, dict]) -> None:
    print("\nhead pose error, degrees (mean / max abs over detected renders)")
    head = f"{'rig':<7} {'variant':<33}"
    for axis in (*AXES, "geodesic"):
        head += f" {axis:>13}"
    print(head + f" {'slope yaw':>9} {'pitch bias':>10}")
    for rig, res in results.items():
        for name, e in res.get("pose", {}).items():
            line = f"{rig:<7} {name:<33}"
            for axis in AXES:
                line += f" {_fmt(e[axis]['mean_abs'], '5.2f')} / {_fmt(e[axis]['max_abs'], '5.1f')}"
            g = e["geodesic"]
            line += f" {_fmt(g['mean'], '5.2f')} / {_fmt(g['max'], '5.1f')}"
            line += f" {_fmt(e['yaw']['slope_est_vs_true'], '9.3f')}"
            print(line + f" {_fmt(e['pitch']['bias'], '10.2f')}")


def print_geometry_table(results: dict[str, dict]) -> None:
    rigs = [r for r in results if "geometry" in results[r]]
    if not rigs:
        return
    print(
        "\nexpression geometry change vs the frontal render of the same expression "
        "(iBUG 68 2-D distance / eye distance, mean abs; ratio = frontalised / raw; "
        "signal = range over the frontal expressions)"
    )
    head = f"{'feature':<14}"
    for rig in rigs:
        head += f" | {rig + ' raw':>11} {'frontal.':>8} {'ratio':>6} {'signal':>7}"
    print(head)
    for name in (*FEATURES, "all"):
        line = f"{name:<14}"
        for rig in rigs:
            g = results[rig]["geometry"][name]
            line += (
                f" | {_fmt(g['raw_mean'], '11.4f')} {_fmt(g['frontalised_mean'], '8.4f')}"
                f" {_fmt(g['ratio'], '6.2f')} {_fmt(g['expression_signal'], '7.3f')}"
            )
        print(line)
    worst = ", ".join(
        f"{rig} raw {results[rig]['geometry']['all']['raw_max']:.3f} -> "
        f"frontalised {results[rig]['geometry']['all']['frontalised_max']:.3f}"
        for rig in rigs
    )
    print(f"worst pair and feature: {worst}")


def print_gaze_table(res: dict) -> None:
    print(
        "\ngaze, sample head: Pearson r with the true eye rotation "
        "(h + towards the subject's left, v + up; R/L = the subject's eyes)"
    )
    cols = ("h_R", "h_L", "h_mean", "v_R", "v_L", "v_mean")
    print(f"{'variant':<38}" + "".join(f" {c:>7}" for c in cols))
    for name, row in res.get("correlation_with_true_rotation", {}).items():
        print(f"{name:<38}" + "".join(f" {_fmt(row[c], '7.3f')}" for c in cols))
    if "weight_mae" in res:
        mae = res["weight_mae"]
        print(
            "gaze_weights (default gains, both eyes as one) MAE vs the true signed key "
            f"weight: h R {mae['h_R']:.3f}, h L {mae['h_L']:.3f}, v {mae['v']:.3f}"
        )
    print(
        "gaze_weights h_R / h_L, v_R / v_L: each eye alone; v_mean: the default (both eyes as one)"
    )
    per_head = res.get("gaze_weights_per_head_pose", {})
    if per_head:
        print(
            f"{'gaze_weights per head pose':<28} {'r h':>6} {'r v':>6} {'MAE h':>6} "
            f"{'MAE v':>6} {'bias v':>7}"
        )
        for head, row in per_head.items():
            print(
                f"{head:<28} {_fmt(row['r_h_mean'])} {_fmt(row['r_v'])} {_fmt(row['mae_h'])} "
                f"{_fmt(row['mae_v'])} {_fmt(row['bias_v'], '7.3f')}"
            )


# ---------------------------------------------------------------------------------------
# main


def _build(rig: str, data: str | None):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    if rig == "sample":
        from fpc.fpc_addon.bpy_io.sample_rig import build_sample_rig

        return build_sample_rig(identities=1, seed=0)[0], ""
    import ict_rig

    npz = ict_rig.find_npz(data)
    if npz is None:
        return None, "ICT-FaceKit data not found (set FPC_BENCH_DATA or --data)"
    return ict_rig.build_ict_identities(npz, count=1)[0], ""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="write head_pose.json here")
    parser.add_argument("--data", default=None, help="shared data folder (FPC_BENCH_DATA)")
    parser.add_argument("--size", type=int, default=256, help="image side in px")
    parser.add_argument("--quick", action="store_true", help="fewer expressions and poses")
    parser.add_argument("--skip-ict", action="store_true")
    args = parser.parse_args(argv)

    import bpy

    from fpc.core.take.face_mesh import FaceMeshDetector, FaceMeshUnavailable

    t_start = time.perf_counter()
    print(f"machine: {machine_line()}")
    try:
        detector = FaceMeshDetector(video_mode=False, max_faces=1)
    except FaceMeshUnavailable as exc:
        print(f"head pose bench: skipped ({exc})")
        return 0
    p_specs, g_specs = pose_specs(args.quick), gaze_specs(args.quick)
    n_expr = len(QUICK_EXPRESSIONS if args.quick else EXPRESSIONS)
    print(
        f"head pose bench: Workbench {args.size} px, MediaPipe Face Mesh (static images); "
        f"{n_expr} expressions x {len(p_specs) // n_expr} head poses per rig, "
        f"{len(g_specs)} gaze renders{' (quick)' if args.quick else ''}"
    )
    report: dict = {
        "machine": machine_line(),
        "size": args.size,
        "quick": args.quick,
        "pose": {},
        "timing": {},
    }
    rigs = ["sample"] + ([] if args.skip_ict else ["ict"])
    with detector, tempfile.TemporaryDirectory(prefix="fpc-bench-head-pose-") as tmp:
        for rig in rigs:
            t0 = time.perf_counter()
            obj, why = _build(rig, args.data)
            if obj is None:
                print(f"{rig}: skipped: {why}")
                report["pose"][rig] = {"skipped": why}
                continue
            build_s = time.perf_counter() - t0
            sets = [("pose", p_specs)] + ([("gaze", g_specs)] if rig == "sample" else [])
            for section, specs in sets:
                rendered = render_and_detect(obj, specs, args.size, Path(tmp) / rig, detector)
                if section == "pose":
                    report["pose"][rig] = measure_pose(rendered.points, specs)
                else:
                    report["gaze"] = measure_gaze(rendered.points, specs)
                report["timing"][f"{rig} {section}"] = {
                    "renders": len(specs),
                    "build_s": round(build_s, 2) if section == "pose" else 0.0,
                    "render_s": round(rendered.render_s, 2),
                    "detect_s": round(rendered.detect_s, 2),
                }
                res = report["pose"][rig] if section == "pose" else report["gaze"]
                print(
                    f"{rig} {section}: {len(specs)} renders, faces found "
                    f"{res['detected']}/{len(specs)} ({100 * res['detection_rate']:.1f}%); "
                    f"build {build_s if section == 'pose' else 0:.1f} s, render "
                    f"{rendered.render_s:.1f} s, detect {rendered.detect_s:.1f} s",
                    flush=True,
                )
        bpy.ops.wm.read_factory_settings(use_empty=True)
    print_pose_table(report["pose"])
    print_geometry_table(report["pose"])
    if "gaze" in report:
        print_gaze_table(report["gaze"])
    report["total_s"] = round(time.perf_counter() - t_start, 1)
    print(f"\ntotal {report['total_s']:.1f} s")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "head_pose.json").write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
