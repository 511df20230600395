"""Find the face in a frame and place its 68 iBUG landmarks (Sec. 4.2).

Default: MediaPipe's face mesh (:mod:`core.take.face_mesh`, Apache-2.0 weights inside the
``mediapipe`` wheel): 478 points with irises, mapped to the 68 iBUG points. The user may
instead give model files, recognised by their content:

* ``*.onnx`` -- YuNet face detector (``cv2.FaceDetectorYN``): box + 5 points;
* ``*.yaml`` / ``*.yml`` -- FacemarkLBF 68-point model (``cv2.face.createFacemarkLBF``);
* ``*.dat`` -- dlib's 68-point shape predictor (needs the ``dlib`` package).

Where neither exists (a Python without MediaPipe), OpenCV's Haar cascades find the box and
the 68 points are *estimated*: a mean face shape is placed in the face box and aligned to
the eyes and mouth. That is accurate to a few pixels on a frontal face -- enough for region
masks grown by a margin, not for tracking lips -- and the take says so.
:attr:`FaceFinder.landmark_source` says which ("mesh", "lbf", "dlib" or "estimated").

Long because the OpenCV fallback (Haar box, eye and smile cascades, the landmark
template) lives beside the detector choice it is part of; the face mesh itself is
:mod:`.face_mesh`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..common.optional import cv2
from ..common.regions import LANDMARK_COUNT
from . import face_mesh
from .face_choice import FaceChooser

# Longest side of the image the box detectors see; faces in our takes are >= 60 px.
DETECT_SIZE = 400
# Widest face patch (px) the eye and smile cascades see.
FEATURE_SIZE = 140


class FaceModelError(ValueError):
    """A face model file that is missing or not of a kind FPC can use."""


@dataclass
class FaceObservation:
    """One face: ``box`` (4,) x0, y0, x1, y1 and ``landmarks`` (68, 2) x, y, both in
    source-frame pixels (continuous coordinates, pixel centres at i + 0.5)."""

    box: np.ndarray
    landmarks: np.ndarray
    score: float
    landmark_source: str
    mesh: np.ndarray | None = None  # (478, 3) face-mesh points px, where the mesh found it


def _template() -> np.ndarray:
    """Mean 68-point shape (iBUG order) in the unit square of a Haar frontal-face box."""
    pts = np.zeros((LANDMARK_COUNT, 2), np.float64)
    theta = np.linspace(0.0, np.pi, 17)
    # Jaw: an ellipse from ear to ear through the chin, squared a little at the cheeks.
    pts[0:17, 0] = 0.5 - 0.44 * np.cos(theta)
    pts[0:17, 1] = 0.40 + 0.62 * np.sin(theta) ** 0.8
    brow = np.array([[0.14, 0.285], [0.20, 0.24], [0.27, 0.225], [0.34, 0.23], [0.42, 0.25]])
    pts[17:22] = brow
    pts[22:27] = np.column_stack([1.0 - brow[::-1, 0], brow[::-1, 1]])
    pts[27:31] = [[0.5, 0.38], [0.5, 0.45], [0.5, 0.52], [0.5, 0.60]]
    pts[31:36] = [[0.41, 0.645], [0.45, 0.66], [0.5, 0.67], [0.55, 0.66], [0.59, 0.645]]
    eye = np.array(
        [
            [0.235, 0.39],
            [0.28, 0.368],
            [0.335, 0.368],
            [0.385, 0.395],
            [0.335, 0.412],
            [0.28, 0.412],
        ]
    )
    pts[36:42] = eye
    # Left eye: mirror, keeping iBUG order (inner corner first, then upper lid).
    pts[42:48] = np.column_stack([1.0 - eye[[3, 2, 1, 0, 5, 4], 0], eye[[3, 2, 1, 0, 5, 4], 1]])
    # Lips a little fuller than a closed mouth: the mean over talking and expressions.
    pts[48:60] = [
        [0.35, 0.795],
        [0.40, 0.765],
        [0.45, 0.748],
        [0.5, 0.753],
        [0.55, 0.748],
        [0.60, 0.765],
        [0.65, 0.795],
        [0.60, 0.84],
        [0.55, 0.858],
        [0.5, 0.863],
        [0.45, 0.858],
        [0.40, 0.84],
    ]
    pts[60:68] = [
        [0.375, 0.79],
        [0.45, 0.78],
        [0.5, 0.78],
        [0.55, 0.78],
        [0.625, 0.79],
        [0.55, 0.80],
        [0.5, 0.805],
        [0.45, 0.80],
    ]
    return pts


TEMPLATE = _template()
_T_RIGHT_EYE = TEMPLATE[36:42].mean(0)
_T_LEFT_EYE = TEMPLATE[42:48].mean(0)
_T_MOUTH = TEMPLATE[48:60].mean(0)


def _similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares similarity (2, 3) mapping ``src`` (n, 2) onto ``dst`` (n, 2)."""
    matrix, _ = cv2.estimateAffinePartial2D(
        src.astype(np.float32), dst.astype(np.float32), method=cv2.LMEDS
    )
    if matrix is None:  # degenerate input: fall back to a plain fit of centroid and scale
        scale = np.linalg.norm(dst - dst.mean(0)) / max(np.linalg.norm(src - src.mean(0)), 1e-9)
        matrix = np.array([[scale, 0, 0], [0, scale, 0]], np.float64)
        matrix[:, 2] = dst.mean(0) - scale * src.mean(0)
    return matrix


def _apply(matrix: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ matrix[:, :2].T + matrix[:, 2]


def estimate_landmarks(
    box: Sequence[float],
    eyes: tuple[np.ndarray, np.ndarray] | None = None,
    mouth: np.ndarray | None = None,
) -> np.ndarray:
    """Place the mean shape in a Haar-style face ``box`` (x0, y0, x1, y1 px).

    ``eyes`` = (subject's right eye centre, left eye centre) in px (image left first)
    rotates, scales and moves the shape; ``mouth`` (2,) px stretches the lower face so
    the lips centre lands on it. Returns (68, 2) float32 px.
    """
    x0, y0, x1, y1 = (float(v) for v in box)
    w, h = x1 - x0, y1 - y0
    pts = TEMPLATE * [w, h] + [x0, y0]
    if eyes is not None:
        src = np.stack([_T_RIGHT_EYE * [w, h] + [x0, y0], _T_LEFT_EYE * [w, h] + [x0, y0]])
        dst = np.asarray(eyes, np.float64)
        # Two points fix a similarity exactly: rotate + scale about the eye midpoint.
        vs, vd = src[1] - src[0], dst[1] - dst[0]
        scale = np.linalg.norm(vd) / max(np.linalg.norm(vs), 1e-9)
        angle = np.arctan2(vd[1], vd[0]) - np.arctan2(vs[1], vs[0])
        c, s = scale * np.cos(angle), scale * np.sin(angle)
        rot = np.array([[c, -s], [s, c]])
        pts = (pts - src.mean(0)) @ rot.T + dst.mean(0)
    if mouth is not None:
        eye_mid = (pts[36:42].mean(0) + pts[42:48].mean(0)) / 2
        axis = pts[27:31].mean(0) - eye_mid  # down the face, rotation-aware
        axis /= max(np.linalg.norm(axis), 1e-9)
        cur = float((pts[48:60].mean(0) - eye_mid) @ axis)
        want = float((np.asarray(mouth, np.float64) - eye_mid) @ axis)
        k = float(np.clip(want / max(cur, 1e-9), 0.85, 1.15))
        depth = (pts - eye_mid) @ axis
        below = depth > 0
        below[17:48] = False  # brows and eyes stay where the eyes put them
        pts[below] += np.outer(depth[below] * (k - 1.0), axis)
    return pts.astype(np.float32)


def _haar(name: str) -> cv2.CascadeClassifier:
    path = Path(cv2.data.haarcascades) / name
    cascade = cv2.CascadeClassifier(str(path))
    if cascade.empty():
        raise FaceModelError(f"{path}: OpenCV's Haar cascade is missing; reinstall opencv")
    return cascade


def model_kind(path: str | Path) -> str:
    """``"yunet"``, ``"lbf"`` or ``"dlib"`` for a model file, by name and content."""
    path = Path(path)
    if not path.is_file():
        raise FaceModelError(f"{path}: face model file not found")
    suffix = path.suffix.lower()
    head = path.read_bytes()[:64]
    if suffix == ".onnx":
        return "yunet"
    if suffix in (".yaml", ".yml", ".xml") or head.startswith(b"%YAML"):
        return "lbf"
    if suffix == ".dat":
        return "dlib"
    raise FaceModelError(
        f"{path}: unknown kind of face model; give a YuNet detector (.onnx), a FacemarkLBF "
        "68-point model (lbfmodel.yaml) or dlib's shape_predictor_68_face_landmarks.dat"
    )


def _box_from_xywh(x: float, y: float, w: float, h: float, scale: float) -> np.ndarray:
    return np.array([x, y, x + w, y + h], np.float32) / scale


class FaceFinder:
    """Face box + 68 landmarks for RGB frames. Build with :func:`load_face_finder`."""

    def __init__(
        self,
        models: Sequence[str | Path] = (),
        detect_size: int = DETECT_SIZE,
        mesh: bool | None = None,
        video_mode: bool = True,
        face: str | int = "largest",
    ):
        self.detect_size = int(detect_size)
        self.chooser = FaceChooser(face, follow=video_mode)  # the mesh has its own
        self._yunet = None
        self._lbf = None
        self._dlib = None
        self._mesh = None
        self.fallback_reason = ""
        if mesh is None:  # the default: the face mesh unless model files are given
            mesh = not models
            if mesh and not face_mesh.available():
                mesh = False
                self.fallback_reason = (
                    "MediaPipe face mesh is not installed in this Python, so the landmarks "
                    f"are a template placed from the face box; {face_mesh.INSTALL_HINT}"
                )
        if mesh:
            self._mesh = face_mesh.FaceMeshDetector(video_mode=video_mode, max_faces=4, face=face)
            self.chooser = self._mesh.chooser
            self._face = self._eye = self._smile = None
            return
        for model in models:
            kind = model_kind(model)
            if kind == "yunet":
                self._yunet = self._load_yunet(Path(model))
            elif kind == "lbf":
                self._lbf = self._load_lbf(Path(model))
            else:
                self._dlib = self._load_dlib(Path(model))
        self._face = _haar("haarcascade_frontalface_default.xml") if self._yunet is None else None
        self._eye = _haar("haarcascade_eye.xml")
        self._smile = _haar("haarcascade_smile.xml")

    @property
    def detector_name(self) -> str:
        """``"mediapipe"``, ``"yunet"`` or ``"haar"``."""
        if self._mesh is not None:
            return "mediapipe"
        return "yunet" if self._yunet is not None else "haar"

    @property
    def landmark_source(self) -> str:
        """``"mesh"``, ``"lbf"``, ``"dlib"`` or ``"estimated"``."""
        if self._mesh is not None:
            return "mesh"
        return "lbf" if self._lbf is not None else "dlib" if self._dlib is not None else "estimated"

    def close(self) -> None:
        """Release the face mesh's graph (a no-op for the OpenCV detectors)."""
        if self._mesh is not None:
            self._mesh.close()

    @staticmethod
    def _load_yunet(path: Path):
        try:
            return cv2.FaceDetectorYN.create(str(path), "", (320, 320), 0.6, 0.3, 5)
        except cv2.error as exc:
            raise FaceModelError(
                f"{path}: not a YuNet face detector ONNX model ({str(exc).strip().splitlines()[-1]}); "
                "use face_detection_yunet_2023mar.onnx from the OpenCV model zoo"
            ) from exc

    @staticmethod
    def _load_lbf(path: Path):
        facemark = cv2.face.createFacemarkLBF()
        try:
            facemark.loadModel(str(path))
            # loadModel accepts any YAML silently; a real model must fit a dummy face.
            ok, shapes = facemark.fit(np.zeros((96, 96, 3), np.uint8), np.array([[16, 16, 64, 64]]))
        except cv2.error as exc:
            raise FaceModelError(
                f"{path}: not a FacemarkLBF landmark model; use OpenCV's 68-point lbfmodel.yaml"
            ) from exc
        if not ok or np.asarray(shapes[0]).reshape(-1, 2).shape[0] != LANDMARK_COUNT:
            raise FaceModelError(f"{path}: this FacemarkLBF model does not give 68 points")
        return facemark

    @staticmethod
    def _load_dlib(path: Path):
        try:
            import dlib  # optional dependency
        except ImportError as exc:
            raise FaceModelError(
                f"{path}: a dlib model needs the dlib package (pip install dlib) in the "
                "worker Python"
            ) from exc
        try:
            predictor = dlib.shape_predictor(str(path))
        except RuntimeError as exc:
            raise FaceModelError(f"{path}: not a dlib shape predictor ({exc})") from exc
        return predictor

    def _haar_near(self, gray: np.ndarray, prior: np.ndarray):
        """Haar search limited to around a previous box (x0,y0,x1,y1 in ``gray`` px) and
        to sizes near it: several times faster than a full-frame search."""
        side = float(prior[2] - prior[0])
        cx, cy = (prior[0] + prior[2]) / 2, (prior[1] + prior[3]) / 2
        x0, y0 = max(int(cx - side), 0), max(int(cy - side), 0)
        x1, y1 = min(int(cx + side), gray.shape[1]), min(int(cy + side), gray.shape[0])
        lo, hi = max(int(0.75 * side), 24), int(1.35 * side) + 1
        if x1 - x0 < lo or y1 - y0 < lo:
            return (), ()
        found, _, weights = self._face.detectMultiScale3(
            gray[y0:y1, x0:x1], 1.08, 5, minSize=(lo, lo), maxSize=(hi, hi), outputRejectLevels=True
        )
        if not len(found):
            return (), ()
        return np.asarray(found) + [x0, y0, 0, 0], weights

    def _boxes(
        self, rgb: np.ndarray, prior: np.ndarray | None = None
    ) -> tuple[list[np.ndarray], list[np.ndarray | None], list[float]]:
        """Candidate boxes (x0,y0,x1,y1 px), YuNet 5-point sets (or None) and scores;
        with ``prior`` (a box in px) the Haar search looks near it first."""
        h, w = rgb.shape[:2]
        scale = min(1.0, self.detect_size / max(h, w))
        small = (
            cv2.resize(rgb, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
            if scale < 1
            else rgb
        )
        if self._yunet is not None:
            self._yunet.setInputSize((small.shape[1], small.shape[0]))
            _, faces = self._yunet.detect(cv2.cvtColor(small, cv2.COLOR_RGB2BGR))
            if faces is None:
                return [], [], []
            boxes = [_box_from_xywh(*f[:4], scale) for f in faces]
            five = [np.asarray(f[4:14], np.float32).reshape(5, 2) / scale for f in faces]
            return boxes, five, [float(f[14]) for f in faces]
        gray = cv2.equalizeHist(cv2.cvtColor(small, cv2.COLOR_RGB2GRAY))
        found, weights = self._haar_near(gray, prior * scale) if prior is not None else ((), ())
        if not len(found):
            min_side = max(24, int(0.12 * min(gray.shape)))
            found, _, weights = self._face.detectMultiScale3(
                gray, 1.1, 5, minSize=(min_side, min_side), outputRejectLevels=True
            )
        boxes = [_box_from_xywh(*f, scale) for f in found]
        return (
            boxes,
            [None] * len(boxes),
            [float(s) for s in np.ravel(weights)] or [0.0] * len(boxes),
        )

    def _eyes_mouth(self, gray: np.ndarray, box: np.ndarray):
        """Eye centres and mouth centre (px) inside a face box, or None for each.

        The cascades run on the face patch scaled to at most ``FEATURE_SIZE`` px wide
        (they need no more, and it keeps the cost independent of the video size)."""
        x0, y0, x1, y1 = (int(round(v)) for v in box)
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, gray.shape[1]), min(y1 + (y1 - y0) // 16, gray.shape[0])
        if x1 - x0 < 24 or y1 - y0 < 24:
            return None, None
        k = min(1.0, FEATURE_SIZE / (x1 - x0))
        patch = gray[y0:y1, x0:x1]
        if k < 1:
            patch = cv2.resize(patch, None, fx=k, fy=k, interpolation=cv2.INTER_AREA)
        side = (box[2] - box[0]) * k
        eyes, mouth = self._features_local(
            patch, side, side * (box[3] - box[1]) / (box[2] - box[0])
        )
        offset = np.array([x0, y0], np.float64)
        if eyes is not None:
            eyes = (eyes[0] / k + offset, eyes[1] / k + offset)
        if mouth is not None:
            mouth = mouth / k + offset
        return eyes, mouth

    def _features_local(self, gray: np.ndarray, w: float, h: float):
        """Eye pair and mouth centre in a face patch whose box is (0, 0, w, h)."""
        x0 = y0 = 0
        x1 = gray.shape[1]
        w, h = int(round(w)), int(round(h))
        if w < 24 or h < 24:
            return None, None
        roi = gray[y0 : y0 + int(0.58 * h), x0:x1]
        eyes = self._eye.detectMultiScale(
            roi, 1.1, 4, minSize=(max(w // 9, 8),) * 2, maxSize=(w // 3,) * 2
        )
        right = [
            e for e in eyes if e[0] + e[2] / 2 < w / 2 and 0.22 * h < e[1] + e[3] / 2 < 0.52 * h
        ]
        left = [
            e for e in eyes if e[0] + e[2] / 2 >= w / 2 and 0.22 * h < e[1] + e[3] / 2 < 0.52 * h
        ]
        pair = None
        if right and left:
            er = max(right, key=lambda e: e[2])
            el = max(left, key=lambda e: e[2])
            cr = np.array([x0 + er[0] + er[2] / 2, y0 + er[1] + er[3] / 2])
            cl = np.array([x0 + el[0] + el[2] / 2, y0 + el[1] + el[3] / 2])
            dist = np.linalg.norm(cl - cr)
            tilt = abs(cl[1] - cr[1]) / max(dist, 1e-9)
            expected = (_T_LEFT_EYE[0] - _T_RIGHT_EYE[0]) * w
            if 0.75 < dist / expected < 1.3 and tilt < 0.35:
                pair = (cr, cl)
        mouth = None
        top = y0 + int(0.6 * h)
        roi = gray[top : y0 + int(1.05 * h), x0:x1]
        if roi.size:
            smiles = self._smile.detectMultiScale(
                roi, 1.1, 12, minSize=(w // 4, w // 10), maxSize=(int(w * 0.7), h // 2)
            )
            want = np.array([x0 + _T_MOUTH[0] * w, y0 + _T_MOUTH[1] * h])
            best = None
            for sx, sy, sw, sh in smiles:
                c = np.array([x0 + sx + sw / 2, top + sy + sh / 2])
                d = np.linalg.norm(c - want)
                if d < 0.12 * h and (best is None or d < best[0]):
                    best = (d, c)
            mouth = best[1] if best is not None else None
        return pair, mouth

    def find(self, rgb: np.ndarray, prior: np.ndarray | None = None) -> FaceObservation | None:
        """The face in an RGB ``(H, W, 3)`` uint8 frame, or None.

        With several faces, :attr:`chooser` picks the actor (the ``face`` choice, then
        the face it follows); ``prior`` (a previous box) is where Haar looks first.
        """
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"expected an RGB image (H, W, 3), got shape {rgb.shape}")
        if self._mesh is not None:
            found = self._mesh.detect_rgb(rgb)
            if found is None:
                return None
            return FaceObservation(found.box, found.ibug68(), 1.0, "mesh", found.points)
        boxes, fives, scores = self._boxes(rgb, prior)
        pick = self.chooser.pick(boxes)
        if pick is None:
            return None
        box, five, score = boxes[pick], fives[pick], scores[pick]
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if self._lbf is not None:
            x0, y0, x1, y1 = box
            ok, shapes = self._lbf.fit(gray, np.array([[x0, y0, x1 - x0, y1 - y0]], np.int32))
            if ok:
                return FaceObservation(
                    box, np.asarray(shapes[0], np.float32).reshape(68, 2) + 0.5, score, "lbf"
                )
        if self._dlib is not None:
            import dlib

            rect = dlib.rectangle(*(int(round(v)) for v in box))
            shape = self._dlib(gray, rect)
            pts = np.array([[p.x, p.y] for p in shape.parts()], np.float32) + 0.5
            if pts.shape == (LANDMARK_COUNT, 2):
                return FaceObservation(box, pts, score, "dlib")
        if five is not None:
            # YuNet: right eye, left eye, nose tip, right and left mouth corner (image order).
            src = np.stack([_T_RIGHT_EYE, _T_LEFT_EYE, TEMPLATE[30], TEMPLATE[48], TEMPLATE[54]])
            matrix = _similarity(src, five)
            return FaceObservation(
                box, _apply(matrix, TEMPLATE).astype(np.float32), score, "estimated"
            )
        eyes, mouth = self._eyes_mouth(equalize(gray), box)
        return FaceObservation(box, estimate_landmarks(box, eyes, mouth), score, "estimated")


def equalize(gray: np.ndarray) -> np.ndarray:
    """Histogram-equalised copy of a gray uint8 image (helps the Haar cascades)."""
    return cv2.equalizeHist(gray)


def load_face_finder(
    models: Sequence[str | Path] = (),
    detect_size: int = DETECT_SIZE,
    mesh: bool | None = None,
    video_mode: bool = True,
    face: str | int = "largest",
) -> FaceFinder:
    """A :class:`FaceFinder`: by default MediaPipe's face mesh (real landmarks on lips,
    lids, brows and irises), model files when given (YuNet / LBF / dlib), and Haar with
    template landmarks only as a fallback where the mesh is missing (``fallback_reason``
    says so). ``mesh``: True/False forces it; ``video_mode``: frames come in order;
    ``face``: which face is the actor (:mod:`core.take.face_choice`).

    Raises :class:`FaceModelError` naming the file when a model is missing or of the
    wrong kind.
    """
    return FaceFinder(models, detect_size, mesh, video_mode, face)
