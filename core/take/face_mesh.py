"""Dense face landmarks from one camera: MediaPipe Face Mesh (478 points with irises).

:class:`FaceMeshDetector` wraps ``mediapipe.python.solutions.face_mesh.FaceMesh`` with
``refine_landmarks=True``: 468 surface vertices plus 10 iris points (468-472 the subject's
right iris, 473-477 the left). MediaPipe is imported on first use, so importing this module
needs only numpy and OpenCV; where MediaPipe is missing the detector raises
:class:`FaceMeshUnavailable` with the fix.

Coordinates are source-frame pixels, continuous (pixel centres at i + 0.5): x right, y down,
z = MediaPipe's normalised z times the image width (same scale as x; smaller z is nearer the
camera, relative to the face's centre).

Sides are the subject's: "right" is the subject's right, which is image left in a frontal,
unmirrored view (vertex 33 = outer corner of the subject's right eye, 263 = of the left).

:data:`IBUG68_FROM_MESH` maps the mesh to the iBUG 300-W / Multi-PIE 68-point order used
by the rest of FPC; :func:`to_ibug68` applies it.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from ..common.optional import cv2
from ..common.quiet import quiet_descriptor
from .face_choice import FaceChooser

NUM_MESH = 468  # surface vertices
NUM_POINTS = 478  # with the two irises (refine_landmarks=True)

INSTALL_HINT = (
    "run `make venv`, or install it into this Python with "
    "`pip install mediapipe==0.10.14 --no-deps` plus its needs "
    "`pip install absl-py attrs flatbuffers 'protobuf<5' matplotlib`"
)


class FaceMeshUnavailable(RuntimeError):
    """MediaPipe (the face mesh model) cannot be imported in this Python."""


def available() -> bool:
    """Whether MediaPipe's face mesh can be loaded in this Python (imports it)."""
    try:
        _load_face_mesh()
    except FaceMeshUnavailable:
        return False
    return True


def _load_face_mesh() -> ModuleType:
    """Import ``mediapipe.python.solutions.face_mesh`` or raise :class:`FaceMeshUnavailable`."""
    try:
        from mediapipe.python.solutions import face_mesh
    except Exception as exc:  # ImportError, or a broken install (e.g. protobuf >= 5)
        raise FaceMeshUnavailable(
            f"MediaPipe face mesh is not available ({type(exc).__name__}: {exc}); {INSTALL_HINT}"
        ) from exc
    # protobuf 4 warns on every graph start through mediapipe's old API; it is harmless.
    warnings.filterwarnings("ignore", message=r"SymbolDatabase\.GetPrototype", category=UserWarning)
    return face_mesh


# --------------------------------------------------------------------------------------
# Mesh -> iBUG 68. Each entry is one mesh vertex, or a pair whose midpoint is used.
# First written from MediaPipe's topology, then each point (with its mirror partner, so
# the table stays left/right symmetric) moved to the mesh vertex, or the midpoint of two
# neighbouring contour vertices, that best matches dlib's 68-point predictor on 640
# frames of 16 clips (11 actors). Choosing on all actors but one changes at most two
# points, and the left-out actor's error is within 0.001 of the in-sample one.
# Errors per group are in NOTES.md.
# --------------------------------------------------------------------------------------
_Entry = int | tuple[int, int]

IBUG68_FROM_MESH: tuple[_Entry, ...] = (
    # 0-16 jaw line, on MediaPipe's face oval: from the subject's right ear side (image
    # left) down to the chin (8) and up to the left ear side. dlib spaces its 17 points
    # evenly along the contour, so some fall between two oval vertices.
    127, 234, (93, 132), (132, 58), (58, 172), 136, (150, 149), (176, 148), 152,
    (377, 400), (379, 378), 365, (397, 288), (288, 361), (361, 323), 454, 356,
    # 17-21 subject's right brow (image left), outer to inner; dlib's brow points lie
    # between the mesh's upper and lower brow edges and a little toward the nose.
    (70, 46), 63, (105, 66), (66, 107), (107, 55),
    # 22-26 subject's left brow, inner to outer (mirror of 21-17).
    (336, 285), (296, 336), (334, 296), 293, (300, 276),
    # 27-30 nose bridge, between the eyes down to the tip.
    168, 197, 195, 4,
    # 31-35 nose bottom, image left to right: alar base, nostril, subnasale (33), ...
    75, 97, 2, 326, 305,
    # 36-41 right eye (image left), clockwise in the image: outer corner, upper lid x2,
    # inner corner, lower lid x2. dlib's corners sit slightly inside the mesh's 33 / 133.
    (33, 7), (160, 159), 158, 155, 153, 144,
    # 42-47 left eye: inner corner, upper lid x2, outer corner, lower lid x2.
    382, 385, (387, 386), (263, 249), 373, 380,
    # 48-59 outer lips: right corner (image left), along the upper lip to the left
    # corner (54), back along the lower lip.
    61, (40, 39), 37, 0, 267, (270, 269), 291, (321, 405), 314, 17, 84, (91, 181),
    # 60-67 inner lips: right inner corner, upper lip, left inner corner (64), lower lip.
    (78, 95), 82, 13, 312, (308, 324), 317, 14, 87,
)  # fmt: skip

IBUG68_GROUPS: dict[str, tuple[int, int]] = {
    "jaw": (0, 17),
    "brows": (17, 27),
    "nose": (27, 36),
    "eyes": (36, 48),
    "lips": (48, 68),
}
"""Half-open ranges of the 68 iBUG indices per facial part."""


def _pairs(table: Sequence[_Entry]) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([e if isinstance(e, int) else e[0] for e in table], np.intp)
    b = np.array([e if isinstance(e, int) else e[1] for e in table], np.intp)
    return a, b


_IBUG_A, _IBUG_B = _pairs(IBUG68_FROM_MESH)


def to_ibug68(points: np.ndarray) -> np.ndarray:
    """Map mesh points (..., 478 or 468, 2 or 3) to iBUG 68 points (..., 68, 2) float32."""
    pts = np.asarray(points)
    if pts.ndim < 2 or pts.shape[-2] < NUM_MESH or pts.shape[-1] < 2:
        raise ValueError(f"expected mesh points of shape (..., 478, 3), got {pts.shape}")
    xy = pts[..., :2].astype(np.float32, copy=False)
    return 0.5 * (xy[..., _IBUG_A, :] + xy[..., _IBUG_B, :])


# --------------------------------------------------------------------------------------
# Dense contours (mesh indices, ordered along the curve). "RIGHT" = the subject's right.
# --------------------------------------------------------------------------------------
# Lips: closed loops from the right corner (image left) over the upper lip and back
# along the lower lip.
LIPS_OUTER: tuple[int, ...] = (
    61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291,
    375, 321, 405, 314, 17, 84, 181, 91, 146,
)  # fmt: skip
LIPS_INNER: tuple[int, ...] = (
    78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308,
    324, 318, 402, 317, 14, 87, 178, 88, 95,
)  # fmt: skip
# Eyelids: outer corner to inner corner, both corners included.
RIGHT_EYE_UPPER: tuple[int, ...] = (33, 246, 161, 160, 159, 158, 157, 173, 133)
RIGHT_EYE_LOWER: tuple[int, ...] = (33, 7, 163, 144, 145, 153, 154, 155, 133)
LEFT_EYE_UPPER: tuple[int, ...] = (263, 466, 388, 387, 386, 385, 384, 398, 362)
LEFT_EYE_LOWER: tuple[int, ...] = (263, 249, 390, 373, 374, 380, 381, 382, 362)
# Brows: closed loops, outer end along the upper edge to the inner end, back along the
# lower edge.
RIGHT_BROW: tuple[int, ...] = (70, 63, 105, 66, 107, 55, 65, 52, 53, 46)
LEFT_BROW: tuple[int, ...] = (300, 293, 334, 296, 336, 285, 295, 282, 283, 276)
# Irises: centre first, then four points on the rim.
RIGHT_IRIS: tuple[int, ...] = (468, 469, 470, 471, 472)
LEFT_IRIS: tuple[int, ...] = (473, 474, 475, 476, 477)
# Face oval: closed loop from the top of the forehead, clockwise in the image (first down
# the subject's left side, image right).
FACE_OVAL: tuple[int, ...] = (
    10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400,
    377, 152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109,
)  # fmt: skip

# Eye corners: (subject right, subject left) x (outer, inner).
EYE_CORNERS: tuple[tuple[int, int], tuple[int, int]] = ((33, 133), (263, 362))


def iris_centres(points: np.ndarray) -> np.ndarray:
    """Iris centres (..., 2, 2) float32 px: [subject right (image left), subject left], x y.

    ``points`` (..., 478, 2 or 3), from a detector with the irises (refine_landmarks)."""
    pts = np.asarray(points)
    if pts.shape[-2] < NUM_POINTS:
        raise ValueError(f"iris centres need 478 points, got {pts.shape}")
    return pts[..., [RIGHT_IRIS[0], LEFT_IRIS[0]], :2].astype(np.float32)


def eye_corners(points: np.ndarray) -> np.ndarray:
    """Eye corners (..., 2, 2, 2) float32 px indexed [eye, corner, xy].

    eye 0 = subject right (image left), 1 = subject left; corner 0 = outer, 1 = inner."""
    pts = np.asarray(points)
    if pts.shape[-2] < NUM_MESH:
        raise ValueError(f"expected mesh points of shape (..., 478, 3), got {pts.shape}")
    return pts[..., np.array(EYE_CORNERS), :2].astype(np.float32)


# --------------------------------------------------------------------------------------
# Detector
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FaceMeshResult:
    """One face. ``points`` (478, 3) float32 px (x right, y down, z in x's scale);
    ``box`` (4,) float32 x0, y0, x1, y1 px, the landmarks' bounding box; ``score`` is
    None (MediaPipe's face-mesh solution does not output one)."""

    points: np.ndarray
    box: np.ndarray
    score: float | None = None

    @property
    def area(self) -> float:
        """Area of ``box`` in px^2."""
        return float(max(self.box[2] - self.box[0], 0.0) * max(self.box[3] - self.box[1], 0.0))

    def ibug68(self) -> np.ndarray:
        """The 68 iBUG points (68, 2) float32 px."""
        return to_ibug68(self.points)


def _to_rgb(frame_bgr: np.ndarray) -> np.ndarray:
    img = np.asarray(frame_bgr)
    if img.dtype != np.uint8:
        raise ValueError(f"frame must be uint8 BGR, got dtype {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    raise ValueError(f"frame must be (H, W, 3) BGR, got shape {img.shape}")


class FaceMeshDetector:
    """MediaPipe Face Mesh with irises; returns one face per frame: the actor.

    ``video_mode`` tracks landmarks from frame to frame (feed frames in order); off, each
    frame is detected afresh. ``max_faces`` faces are looked for; ``face`` says which is
    the actor (:mod:`core.take.face_choice`: ``largest``, ``left``, ``right`` or the N-th
    from the left), and in video mode the detector then follows that actor, so a second
    face, larger or crossing, does not take over. :attr:`chooser` counts the faces seen.

    Use as a context manager, or call :meth:`close`. Raises :class:`FaceMeshUnavailable`
    where MediaPipe is missing.
    """

    def __init__(
        self,
        video_mode: bool = True,
        max_faces: int = 4,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        face: str | int = "largest",
    ) -> None:
        if max_faces < 1:
            raise ValueError(f"max_faces must be >= 1, got {max_faces}")
        face_mesh = _load_face_mesh()
        self.video_mode = bool(video_mode)
        self.max_faces = int(max_faces)
        self.chooser = FaceChooser(face, follow=self.video_mode)
        self._quiet_frames = 3  # MediaPipe logs its graph set-up over the first frames
        with quiet_descriptor(2):
            self._mesh = face_mesh.FaceMesh(
                static_image_mode=not self.video_mode,
                max_num_faces=self.max_faces,
                refine_landmarks=True,
                min_detection_confidence=float(min_detection_confidence),
                min_tracking_confidence=float(min_tracking_confidence),
            )

    def detect_all(self, frame_bgr: np.ndarray) -> list[FaceMeshResult]:
        """All faces in ``frame_bgr`` (H, W, 3) uint8 BGR, largest box first."""
        return self.detect_all_rgb(_to_rgb(frame_bgr))

    def detect_all_rgb(self, rgb: np.ndarray) -> list[FaceMeshResult]:
        """All faces in an RGB ``(H, W, 3)`` uint8 frame, largest box first."""
        if self._mesh is None:
            raise RuntimeError("FaceMeshDetector is closed")
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        h, w = rgb.shape[:2]
        if self._quiet_frames:
            self._quiet_frames -= 1
            with quiet_descriptor(2):
                out = self._mesh.process(rgb)
        else:
            out = self._mesh.process(rgb)
        faces = []
        for face in out.multi_face_landmarks or ():
            lm = face.landmark
            pts = np.array([(p.x, p.y, p.z) for p in lm], np.float32)
            pts *= np.array([w, h, w], np.float32)
            box = np.concatenate([pts[:, :2].min(0), pts[:, :2].max(0)]).astype(np.float32)
            faces.append(FaceMeshResult(points=pts, box=box))
        faces.sort(key=lambda f: f.area, reverse=True)
        return faces

    def detect(self, frame_bgr: np.ndarray) -> FaceMeshResult | None:
        """The actor's face in ``frame_bgr`` (H, W, 3) uint8 BGR, or None where none is found.

        The largest face by landmark-box area (in video mode: the one returned last while it
        is still comparable in size, see the class doc)."""
        return self._pick(self.detect_all(frame_bgr))

    def detect_rgb(self, rgb: np.ndarray) -> FaceMeshResult | None:
        """:meth:`detect` on an RGB ``(H, W, 3)`` uint8 frame (as video readers give it)."""
        return self._pick(self.detect_all_rgb(rgb))

    def _pick(self, faces: list[FaceMeshResult]) -> FaceMeshResult | None:
        index = self.chooser.pick([f.box for f in faces])
        return None if index is None else faces[index]

    def detect_many(self, frames: Iterable[np.ndarray]) -> list[FaceMeshResult | None]:
        """:meth:`detect` on each frame in order (in video mode: consecutive frames)."""
        return [self.detect(f) for f in frames]

    def reset(self) -> None:
        """Forget the tracked face (call between unrelated clips in video mode)."""
        if self._mesh is not None:
            self._mesh.reset()
        self.chooser = FaceChooser(self.chooser.choice, follow=self.video_mode)

    def close(self) -> None:
        """Release MediaPipe's graph; the detector cannot be used afterwards."""
        if self._mesh is not None:
            self._mesh.close()
            self._mesh = None

    def __enter__(self) -> FaceMeshDetector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
