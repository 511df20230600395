"""An independent judge of a solve on a real recording: what dlib's 68-point model (not
used anywhere in FPC's product path) measures on the actor's face, frame by frame.

Bench only: dlib (``dlib-bin``) and its model (``face-recognition-models``) are installed
by ``make bench``, never by ``make venv``, and never a default of the product (the
model's training set, iBUG 300-W, is non-commercial).

Signals, each normalised by the outer eye-corner distance (36-45) so that size and
distance to the camera cancel: ``lip_gap`` (inner lips apart), ``eye_closure`` (minus
the eye aspect ratio, both eyes), ``brow`` (brows above the eye line), ``mouth_width``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

SIGNALS = ("lip_gap", "eye_closure", "brow", "mouth_width")
# solve keys (ARKit base names, both sides averaged) compared with each signal:
# (positive keys, negative keys)
KEYS_FOR_SIGNAL = {
    "lip_gap": (("jawOpen",), ()),
    "eye_closure": (("eyeBlink",), ()),
    "brow": (("browInnerUp", "browOuterUp"), ("browDown",)),
    "mouth_width": (("mouthSmile",), ()),
}
REPORT_NAMES = {"lip_gap": "jaw", "eye_closure": "blink", "brow": "brow", "mouth_width": "smile"}


class JudgeUnavailable(RuntimeError):
    """dlib or its 68-point model is not installed (run ``make bench``)."""


def _load():
    import importlib.util

    # face_recognition_models' own __init__ needs pkg_resources: find its files instead.
    spec = importlib.util.find_spec("face_recognition_models")
    try:
        import dlib
    except ImportError as exc:
        spec, missing = None, exc
    else:
        missing = "face-recognition-models is not installed"
    if spec is None or not spec.submodule_search_locations:
        raise JudgeUnavailable(
            f"the judge needs dlib-bin and face-recognition-models ({missing}); run `make bench`"
        )
    model = Path(list(spec.submodule_search_locations)[0]) / "models"
    return dlib, model / "shape_predictor_68_face_landmarks.dat"


class Judge:
    """dlib's HOG face detector + 68-point shape predictor on BGR frames."""

    def __init__(self) -> None:
        dlib, predictor = _load()
        self._detector = dlib.get_frontal_face_detector()
        self._shape = dlib.shape_predictor(str(predictor))

    def landmarks(self, frame_bgr: np.ndarray) -> np.ndarray:
        """``(68, 2)`` px of the largest face (upsampled once for small frames), NaN if none."""
        gray = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
        rects = self._detector(gray, 1 if max(gray.shape) < 600 else 0)
        if not len(rects):
            return np.full((68, 2), np.nan, np.float32)
        rect = max(rects, key=lambda r: r.width() * r.height())
        shape = self._shape(gray, rect)
        return np.array([(p.x, p.y) for p in shape.parts()], np.float32) + 0.5

    def video_landmarks(self, path: str | Path) -> np.ndarray:
        """``(T, 68, 2)`` for every frame of a video."""
        cap = cv2.VideoCapture(str(path))
        out = []
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            out.append(self.landmarks(frame))
        cap.release()
        return np.stack(out) if out else np.zeros((0, 68, 2), np.float32)

    def cached_video_landmarks(self, path: str | Path, cache: str | Path) -> np.ndarray:
        """:meth:`video_landmarks`, kept in the .npy file ``cache`` between bench runs."""
        cache = Path(cache)
        if cache.is_file():
            return np.load(cache)
        landmarks = self.video_landmarks(path)
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.save(cache, landmarks)
        return landmarks


def signals(landmarks: np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame geometric signals ``name -> (T,)`` from ``landmarks (T, 68, 2)``."""
    p = np.asarray(landmarks, np.float64)
    eyes = p[:, 45] - p[:, 36]
    iod = np.linalg.norm(eyes, axis=1)
    unit = eyes / iod[:, None]
    up = np.stack([unit[:, 1], -unit[:, 0]], 1)  # perpendicular, towards the forehead

    def dist(a: int, b: int) -> np.ndarray:
        return np.linalg.norm(p[:, a] - p[:, b], axis=1)

    lip_gap = (dist(61, 67) + dist(62, 66) + dist(63, 65)) / 3 / iod
    ear_r = (dist(37, 41) + dist(38, 40)) / (2 * dist(36, 39))
    ear_l = (dist(43, 47) + dist(44, 46)) / (2 * dist(42, 45))
    centre = (p[:, 36] + p[:, 45]) / 2
    brow = np.einsum("tkc,tc->tk", p[:, 17:27] - centre[:, None], up).mean(1) / iod
    return {
        "lip_gap": lip_gap,
        "eye_closure": -(ear_r + ear_l) / 2,
        "brow": brow,
        "mouth_width": dist(48, 54) / iod,
    }


def key_signal(weights: np.ndarray, key_names: list[str], signal: str) -> np.ndarray | None:
    """The solve's counterpart of ``signal``: mean of its positive keys minus mean of its
    negative keys (by ARKit base name, any side suffix), or None if the rig has none."""
    from fpc.core.solve.gaze import split_side

    base = [split_side(n)[0] for n in key_names]
    pos, neg = KEYS_FOR_SIGNAL[signal]

    def mean_of(names: tuple[str, ...]) -> np.ndarray | None:
        cols = [j for j, b in enumerate(base) if b in {split_side(n)[0] for n in names}]
        return weights[:, cols].mean(1) if cols else None

    p, n = mean_of(pos), mean_of(neg)
    if p is None:
        return None
    return p - n if n is not None else p


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson r over frames where both are finite; NaN when either is flat."""
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) < 1e-9 or np.std(b[ok]) < 1e-9:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def score(weights: np.ndarray, key_names: list[str], judge_landmarks: np.ndarray) -> dict:
    """``report name -> r`` between the solved weights ``(T, m)`` and the judge's signals."""
    sig = signals(judge_landmarks)
    out = {}
    for name in SIGNALS:
        k = key_signal(np.asarray(weights, np.float64), key_names, name)
        n = min(len(sig[name]), 0 if k is None else len(k))
        out[REPORT_NAMES[name]] = (
            correlation(sig[name][:n], k[:n]) if k is not None else float("nan")
        )
    return out
