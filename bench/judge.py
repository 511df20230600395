"""An independent judge of a solve on a real recording: what dlib's 68-point model (not
used anywhere in FPC's product path, and never MediaPipe) measures on the actor's face,
frame by frame.

Bench only: dlib (``dlib-bin``) and its model (``face-recognition-models``) are installed
by ``make bench``, never by ``make venv``, and never a default of the product (the
model's training set, iBUG 300-W, is non-commercial).

What the judge measures on a video (:meth:`Judge.measure_video`, cached by
:meth:`Judge.cached_video`): dlib's 68 points and, inside dlib's eye contours, the iris
centres found by :func:`locate_iris` (the darkest iris-sized disc).

Per-frame signals (:func:`signals`), from those pixels:

- head pose: ``cv2.solvePnP`` of the rigid points (nose and eye corners,
  :data:`PNP_INDICES`) on a generic 3-D face (:data:`MEAN_FACE_MM`), as Euler angles
  ``head_yaw``, ``head_pitch``, ``head_roll`` in ``core.take.head_pose``'s conventions
  (degrees, relative to the clip's median head);
- every face signal is measured in the **frontalised** face: each 2-D point is taken
  back along its camera ray to the depth that the generic face gives it, in the face's
  own frame (:func:`frontalise`). So head pitch no longer moves the brows against the
  eye line (the brows stand in front of the eye corners), and yaw no longer foreshortens
  the mouth. Distances are in inter-ocular distances (outer eye corners 36-45);
- ``lip_gap``: inner lips apart (jawOpen);
- ``eye_closure``: minus the eye aspect ratio, both eyes (eyeBlink);
- ``brow``: brows above the outer eye corners, both sides (browInnerUp + browOuterUp
  - browDown);
- ``mouth_width``: mouth corners apart (mouthSmile);
- ``mouth_narrow``: how far the mouth is narrower than the clip's median width, zero
  when wider (mouthPucker + mouthFunnel);
- ``lip_press``: minus the visible height of both lips' red, on frames with the lips
  closed (mouthPress + mouthRollUpper + mouthRollLower: pressed and rolled lips show
  less red);
- ``gaze_h``: horizontal iris position in the eye, in eye widths, positive towards the
  subject's left, the mean of the open eyes (the solve's eyeLookIn/Out, signed per eye
  as in ``core.solve.gaze``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

# Bump when what is cached changes, so that old caches are measured again.
LANDMARKS_VERSION = 1  # dlib's 68 points (detector, upsampling)
IRIS_VERSION = 1  # locate_iris

SIGNALS = (
    "lip_gap",
    "eye_closure",
    "brow",
    "mouth_width",
    "mouth_narrow",
    "lip_press",
    "gaze_h",
    "head_yaw",
    "head_pitch",
    "head_roll",
)
POSE_SIGNALS = ("head_yaw", "head_pitch", "head_roll")  # compared with head_euler columns
# The solve's keys compared with each weight signal: (positive keys, negative keys). A
# name with a side (_L/_R, Left/Right) matches that side only, one without matches both;
# the counterpart is the mean of the positive keys minus the mean of the negative ones.
KEYS_FOR_SIGNAL = {
    "lip_gap": (("jawOpen",), ()),
    "eye_closure": (("eyeBlink",), ()),
    "brow": (("browInnerUp", "browOuterUp"), ("browDown",)),
    "mouth_width": (("mouthSmile",), ()),
    "mouth_narrow": (("mouthPucker", "mouthFunnel"), ()),
    "lip_press": (("mouthPress", "mouthRollUpper", "mouthRollLower"), ()),
    # + towards the subject's left: the right eye looks in, the left eye looks out.
    "gaze_h": (("eyeLookIn_R", "eyeLookOut_L"), ("eyeLookOut_R", "eyeLookIn_L")),
}
REPORT_NAMES = {
    "lip_gap": "jaw",
    "eye_closure": "blink",
    "brow": "brow",
    "mouth_width": "smile",
    "mouth_narrow": "pucker",
    "lip_press": "press",
    "gaze_h": "gaze",
    "head_yaw": "yaw",
    "head_pitch": "pitch",
    "head_roll": "roll",
}

# A generic face: the 68 iBUG points in millimetres, in camera axes for a face looking
# into the camera (x to image right = the subject's left, y down, z away from the
# camera), origin between the outer eye corners. Measured by us on the generic neutral
# of the ICT Face Model (ICT-FaceKit, MIT, the shared data's ict_face_rig.npz), made
# left-right symmetric and rounded to the millimetre. Only the pose points and each
# point's depth matter.
MEAN_FACE_MM = np.array(
    [
        (-74, -2, 49), (-73, 19, 47), (-69, 39, 41), (-66, 58, 34),  # 0-3 jaw line
        (-57, 79, 25), (-43, 96, 13), (-31, 103, -2), (-15, 107, -17),  # 4-7
        (0, 110, -18), (15, 107, -17), (31, 103, -2), (43, 96, 13),  # 8-11
        (57, 79, 25), (66, 58, 34), (69, 39, 41), (73, 19, 47),  # 12-15
        (74, -2, 49), (-58, -18, 7), (-49, -25, -4), (-38, -28, -12),  # 16, 17-19 brows
        (-24, -28, -19), (-12, -25, -21), (12, -25, -21), (24, -28, -19),  # 20-23
        (38, -28, -12), (49, -25, -4), (58, -18, 7), (0, -3, -21),  # 24-26, 27 nose
        (0, 8, -29), (0, 18, -37), (0, 30, -45), (-13, 46, -23),  # 28-31
        (-6, 46, -28), (0, 46, -30), (6, 46, -28), (13, 46, -23),  # 32-35
        (-45, 0, 0), (-39, -4, -8), (-28, -5, -9), (-18, 2, -6),  # 36-39 right eye
        (-27, 3, -8), (-39, 4, -6), (18, 2, -6), (28, -5, -9),  # 40-41, 42-43 left eye
        (39, -4, -8), (45, 0, 0), (39, 4, -6), (27, 3, -8),  # 44-47
        (-25, 70, -16), (-17, 62, -26), (-7, 59, -31), (0, 59, -32),  # 48-51 outer lips
        (7, 59, -31), (17, 62, -26), (25, 70, -16), (18, 75, -23),  # 52-55
        (10, 77, -28), (0, 78, -29), (-10, 77, -28), (-18, 75, -23),  # 56-59
        (-22, 69, -15), (-10, 67, -25), (0, 68, -27), (10, 67, -25),  # 60-63 inner lips
        (22, 69, -15), (11, 68, -24), (0, 68, -26), (-11, 68, -24),  # 64-67
    ],
    np.float64,
)  # fmt: skip
# Rigid points for the pose: nose bridge and base (27-35), the four eye corners and the
# top of the face contour beside the eyes (0, 1, 15, 16: temples, in front of the ears,
# above the jaw's hinge). The contour points stand about 5 cm behind the eye corners and
# give pitch its lever: without them the judge's pitch agreed with FPC's at mean r 0.46
# on the 16 clips (0.31 / 0.60 on the two halves), with them 0.68 (0.60 / 0.76).
# Left out: brows (what we measure), lids, lips and the rest of the jaw line (they move
# with expressions; a pose fitted on the chin nods when the mouth opens).
PNP_INDICES = (0, 1, 15, 16, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 39, 42, 45)
# The iris plane stands this far in front of its eye corners (camera z, mm); measured on
# the same ICT generic head (front of the iris 6 mm before the mean of the corners).
IRIS_DEPTH_MM = -6.0
# (outer corner, inner corner) of each eye in dlib's numbering: 0 = the subject's right
# eye (image left in a frontal view), 1 = the left; its contour is 36-41 / 42-47.
EYE_CORNERS = ((36, 39), (45, 42))
EYE_CONTOURS = (tuple(range(36, 42)), tuple(range(42, 48)))
# The iris radius, in eye widths (corner to corner): a human iris is about 11.5 mm across
# and the eye opening about 28 mm wide.
IRIS_RADIUS = 0.2
# The lips count as closed (for lip_press) while the lip gap is at most this many
# inter-ocular distances. Measuring the lips' red on closed-lip frames only raised the
# two detectors' agreement on it from r 0.55 to 0.72 (16 clips).
LIPS_CLOSED = 0.05
# An eye is taken as closed (no gaze reading) when its aspect ratio is below this fraction
# of its median over the clip.
CLOSED_FRACTION = 0.7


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


@dataclass
class Measurements:
    """What the judge measured on one video.

    Attributes:
        landmarks: ``(T, 68, 2)`` dlib's points, pixels; NaN where no face.
        iris: ``(T, 2, 2)`` iris centres, pixels, eye 0 the subject's right; NaN where
            none was found.
        size: ``(width, height)`` of the frames, pixels.
    """

    landmarks: np.ndarray
    iris: np.ndarray
    size: tuple[int, int]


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

    def measure_video(self, path: str | Path, landmarks: np.ndarray | None = None) -> Measurements:
        """:class:`Measurements` of every frame of a video (``landmarks``: reuse these)."""
        cap = cv2.VideoCapture(str(path))
        points, irises, size = [], [], (0, 0)
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            size = (frame.shape[1], frame.shape[0])
            t = len(irises)
            lm = self.landmarks(frame) if landmarks is None else landmarks[t]
            points.append(lm)
            irises.append(frame_irises(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), lm))
        cap.release()
        if landmarks is not None and len(landmarks) != len(points):
            raise ValueError(f"{path}: {len(points)} frames, {len(landmarks)} cached landmarks")
        empty = len(points) == 0
        return Measurements(
            np.zeros((0, 68, 2), np.float32) if empty else np.stack(points).astype(np.float32),
            np.zeros((0, 2, 2), np.float32) if empty else np.stack(irises).astype(np.float32),
            size,
        )

    def cached_video(self, path: str | Path, cache: str | Path) -> Measurements:
        """:meth:`measure_video`, kept in the .npz file ``cache`` between bench runs. A cache
        of an older :data:`LANDMARKS_VERSION` is measured again, one of an older
        :data:`IRIS_VERSION` keeps its landmarks and locates the irises again."""
        cache = Path(cache)
        landmarks = None
        if cache.is_file():
            with np.load(cache) as data:
                versions = (int(data["landmarks_version"]), int(data["iris_version"]))
                if versions[0] == LANDMARKS_VERSION:
                    landmarks = data["landmarks"]
                    if versions[1] == IRIS_VERSION:
                        size = tuple(int(v) for v in data["size"])
                        return Measurements(landmarks, data["iris"], size)
        found = self.measure_video(path, landmarks)
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez(
            cache,
            landmarks=found.landmarks,
            iris=found.iris,
            size=np.array(found.size),
            landmarks_version=LANDMARKS_VERSION,
            iris_version=IRIS_VERSION,
        )
        return found

    def video_landmarks(self, path: str | Path) -> np.ndarray:
        """``(T, 68, 2)`` for every frame of a video."""
        return self.measure_video(path).landmarks

    def cached_video_landmarks(self, path: str | Path, cache: str | Path) -> np.ndarray:
        """The landmarks of :meth:`cached_video` (``cache`` is given the suffix .npz)."""
        return self.cached_video(path, Path(cache).with_suffix(".npz")).landmarks


# ---------------------------------------------------------------------------------------
# the iris


def _disc(radius: float) -> np.ndarray:
    r = max(1, int(np.ceil(radius)))
    y, x = np.mgrid[-r : r + 1, -r : r + 1]
    return ((x * x + y * y) <= radius * radius + 1e-9).astype(np.float32)


def locate_iris(gray: np.ndarray, contour: np.ndarray, work_width: int = 48) -> np.ndarray:
    """``(2,)`` pixels: the iris centre inside one eye's contour, NaN if not found.

    ``gray`` is the frame (uint8), ``contour`` the eye's 6 dlib points (outer corner, two
    upper lid points, inner corner, two lower lid points). The eye is cut out and scaled
    so that it is ``work_width`` px wide, and its pixels inside the contour are scored by
    darkness (how much darker than the eye's median: the sclera and skin are lighter
    than the iris). The iris is the disc of :data:`IRIS_RADIUS` eye widths with the
    most darkness inside the contour; its centre is then the darkness-weighted centroid
    of the contour's pixels in that disc.
    """
    c = np.asarray(contour, np.float64)
    if not np.isfinite(c).all():
        return np.full(2, np.nan)
    width = float(np.linalg.norm(c[3] - c[0]))
    if width < 3:
        return np.full(2, np.nan)
    scale = work_width / width
    pad = 0.25 * width
    x0, y0 = np.floor(c.min(0) - pad).astype(int)
    x1, y1 = np.ceil(c.max(0) + pad).astype(int)
    h, w = gray.shape[:2]
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return np.full(2, np.nan)
    crop = gray[y0:y1, x0:x1].astype(np.float32)
    big = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
    poly = ((c - [x0, y0]) * scale).round().astype(np.int32)
    mask = np.zeros(big.shape, np.uint8)
    cv2.fillPoly(mask, [poly], 1)
    inside = mask.astype(bool)
    if inside.sum() < 10:
        return np.full(2, np.nan)
    dark = np.clip(np.median(big[inside]) - big, 0, None) * inside
    if not dark.any():
        return np.full(2, np.nan)
    disc = _disc(IRIS_RADIUS * work_width)
    total = cv2.filter2D(dark, -1, disc, borderType=cv2.BORDER_CONSTANT)
    total[~inside] = -1
    cy, cx = np.unravel_index(int(np.argmax(total)), total.shape)
    r = IRIS_RADIUS * work_width
    yy, xx = np.mgrid[0 : big.shape[0], 0 : big.shape[1]]
    near = ((xx - cx) ** 2 + (yy - cy) ** 2 <= r * r) & inside
    wsum = dark[near].sum()
    if wsum <= 0:
        return np.full(2, np.nan)
    centre = np.array([(dark[near] * xx[near]).sum(), (dark[near] * yy[near]).sum()]) / wsum
    # back to frame pixels (a resized pixel i covers [i, i+1) / scale of the crop)
    return (centre + 0.5) / scale + [x0, y0]


def frame_irises(gray: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """``(2, 2)`` iris centres (eye 0 the subject's right) of one frame, NaN if none."""
    lm = np.asarray(landmarks, np.float64)
    return np.stack([locate_iris(gray, lm[list(idx)]) for idx in EYE_CONTOURS])


def draw_eyes(frame_bgr: np.ndarray, landmarks: np.ndarray, iris: np.ndarray, width: int = 640):
    """An image to check the locator by eye: both eyes, scaled to ``width`` px, with dlib's
    eye contours (green), eye corners (blue) and the located irises (red: the centre and
    the disc searched)."""
    lm = np.asarray(landmarks, np.float64)
    if not np.isfinite(lm).all():
        return np.zeros((width // 4, width, 3), np.uint8)
    eyes = lm[36:48]
    pad = 0.35 * np.linalg.norm(lm[45] - lm[36])
    lo = np.maximum(np.floor(eyes.min(0) - pad).astype(int), 0)
    hi = np.ceil(eyes.max(0) + pad).astype(int)
    crop = frame_bgr[lo[1] : hi[1], lo[0] : hi[0]]
    zoom = width / crop.shape[1]
    img = cv2.resize(crop, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_CUBIC)

    def px(p):
        return tuple(int(round(v)) for v in (np.asarray(p) - lo) * zoom)

    for e, idx in enumerate(EYE_CONTOURS):
        pts = np.array([px(lm[i]) for i in idx], np.int32)
        cv2.polylines(img, [pts], True, (0, 255, 0), 1, cv2.LINE_AA)
        for i in EYE_CORNERS[e]:
            cv2.circle(img, px(lm[i]), 3, (255, 0, 0), -1, cv2.LINE_AA)
        if np.isfinite(iris[e]).all():
            eye_width = np.linalg.norm(lm[EYE_CORNERS[e][0]] - lm[EYE_CORNERS[e][1]])
            cx, cy = px(iris[e])
            radius = int(round(IRIS_RADIUS * eye_width * zoom))
            cv2.circle(img, (cx, cy), radius, (0, 0, 255), 1, cv2.LINE_AA)
            cv2.line(img, (cx - 6, cy), (cx + 6, cy), (0, 0, 255), 1, cv2.LINE_AA)
            cv2.line(img, (cx, cy - 6), (cx, cy + 6), (0, 0, 255), 1, cv2.LINE_AA)
    return img


# ---------------------------------------------------------------------------------------
# head pose and frontalisation


def camera_matrix(size: tuple[int, int]) -> np.ndarray:
    """A generic camera for frames ``(width, height)``: focal length = the larger side
    (about 53 degrees across it), principal point at the centre."""
    w, h = size
    f = float(max(w, h))
    return np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])


def solve_head_pose(landmarks: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``(rotation (T, 3, 3), translation (T, 3))``: per frame, the generic face
    :data:`MEAN_FACE_MM` (model) to camera, ``x_camera = R @ x_model + t`` (mm), by
    ``cv2.solvePnP`` (SQPnP, then Levenberg-Marquardt) on :data:`PNP_INDICES`. NaN where
    a pose point is missing."""
    lm = np.asarray(landmarks, np.float64)
    k = camera_matrix(size)
    model = MEAN_FACE_MM[list(PNP_INDICES)]
    rot = np.full((len(lm), 3, 3), np.nan)
    trans = np.full((len(lm), 3), np.nan)
    for t, frame in enumerate(lm):
        image = frame[list(PNP_INDICES)]
        if not np.isfinite(image).all():
            continue
        ok, rvec, tvec = cv2.solvePnP(model, image, k, None, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            continue
        rvec, tvec = cv2.solvePnPRefineLM(model, image, k, None, rvec, tvec)
        rot[t] = cv2.Rodrigues(rvec)[0]
        trans[t] = tvec.ravel()
    return rot, trans


def rotation_to_euler(rotation: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` -> ``(..., 3)`` degrees (yaw, pitch, roll), the conventions of
    ``core.take.head_pose`` (written again here so that the judge checks them):
    ``R = R_yaw @ R_pitch @ R_roll`` in camera axes (x right, y down, z away); yaw +
    the subject turns to their own left, pitch + nods down, roll + tilts towards the
    right shoulder (counter-clockwise on screen)."""
    r = np.asarray(rotation, np.float64)
    pitch = np.arcsin(np.clip(-r[..., 1, 2], -1.0, 1.0))
    yaw = -np.arctan2(r[..., 0, 2], r[..., 2, 2])
    roll = -np.arctan2(r[..., 1, 0], r[..., 1, 1])
    return np.degrees(np.stack([yaw, pitch, roll], -1))


def relative_euler(rotation: np.ndarray) -> np.ndarray:
    """``(T, 3)`` degrees of each frame's rotation relative to the clip's median head
    (``R_t @ R_median^T``, as ``core.take.head_pose`` poses are relative to the take's
    median face); NaN frames stay NaN."""
    rot = np.asarray(rotation, np.float64)
    ok = np.isfinite(rot).all(axis=(1, 2))
    out = np.full((len(rot), 3), np.nan)
    if not ok.any():
        return out
    u, _, vt = np.linalg.svd(np.median(rot[ok], axis=0))
    med = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt)) or 1.0]) @ vt
    out[ok] = rotation_to_euler(rot[ok] @ med.T)
    return out


def frontalise(
    points: np.ndarray,
    depth: np.ndarray,
    rotation: np.ndarray,
    translation: np.ndarray,
    camera: np.ndarray,
) -> np.ndarray:
    """``(T, N, 2)`` points in the face's own frame (mm, x right, y down).

    Each pixel ``points[t, i]`` is taken along its camera ray to where that ray meets
    the plane ``z_model = depth[i]`` of the face frame ``(rotation[t], translation[t])``
    (:func:`solve_head_pose`): the point is assumed to keep the generic face's depth and
    only move across the face, which is what brows, lids and lips mostly do.
    """
    p = np.asarray(points, np.float64)
    rays = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], -1) @ np.linalg.inv(camera).T
    rt = np.swapaxes(np.asarray(rotation, np.float64), -1, -2)  # (T, 3, 3) camera->model
    local_rays = np.einsum("tij,tnj->tni", rt, rays)
    local_t = np.einsum("tij,tj->ti", rt, np.asarray(translation, np.float64))
    with np.errstate(invalid="ignore", divide="ignore"):
        lam = (np.asarray(depth, np.float64)[None] + local_t[:, None, 2]) / local_rays[..., 2]
    return lam[..., None] * local_rays[..., :2] - local_t[:, None, :2]


# ---------------------------------------------------------------------------------------
# signals


def _dist(p: np.ndarray, a: int, b: int) -> np.ndarray:
    return np.linalg.norm(p[:, a] - p[:, b], axis=1)


def eye_aspect(points: np.ndarray) -> np.ndarray:
    """``(T, 2)`` eye aspect ratio (lid gap over eye width) of eye 0 (the subject's right,
    36-41) and eye 1 (42-47) of ``(T, 68, 2)`` points."""
    p = np.asarray(points, np.float64)
    right = (_dist(p, 37, 41) + _dist(p, 38, 40)) / (2 * _dist(p, 36, 39))
    left = (_dist(p, 43, 47) + _dist(p, 44, 46)) / (2 * _dist(p, 42, 45))
    return np.stack([right, left], 1)


def face_signals(points: np.ndarray) -> dict[str, np.ndarray]:
    """The face signals ``name -> (T,)`` of ``(T, 68, 2)`` frontal points (x right, y
    down, any unit): everything of :data:`SIGNALS` but gaze and pose."""
    p = np.asarray(points, np.float64)
    iod = _dist(p, 36, 45)
    y = p[..., 1]
    # brows (all ten points) above the outer eye corners (y is down). Not the inner
    # corners: on these clips they moved with the lids in one detector or the other
    # (brow agreement of the two detectors 0.48 with them, 0.67 without).
    brow = (y[:, [36, 45]].mean(1) - y[:, 17:27].mean(1)) / iod
    width = _dist(p, 48, 54) / iod
    with np.errstate(invalid="ignore"):
        narrow = (
            np.clip(np.nanmedian(width) - width, 0.0, None) if np.isfinite(width).any() else width
        )
    gap = (_dist(p, 61, 67) + _dist(p, 62, 66) + _dist(p, 63, 65)) / 3 / iod
    # the red of each lip: outer to inner lip line at the three middle columns; only
    # while the lips touch (pressing and rolling are closed-mouth actions, and an open
    # jaw stretches the lips thin)
    upper = (_dist(p, 50, 61) + _dist(p, 51, 62) + _dist(p, 52, 63)) / 3
    lower = (_dist(p, 58, 67) + _dist(p, 57, 66) + _dist(p, 56, 65)) / 3
    with np.errstate(invalid="ignore"):
        press = np.where(gap <= LIPS_CLOSED, -(upper + lower) / iod, np.nan)
    return {
        "lip_gap": gap,
        "eye_closure": -eye_aspect(p).mean(1),
        "brow": brow,
        "mouth_width": width,
        "mouth_narrow": narrow,
        "lip_press": press,
    }


def gaze_signal(points: np.ndarray, iris: np.ndarray) -> np.ndarray:
    """``(T,)`` horizontal gaze: the iris's position along its eye's corner-to-corner axis
    from the eye's middle, in eye widths, positive towards the subject's left (image
    right), the mean of the eyes that are open (eye aspect ratio at least
    :data:`CLOSED_FRACTION` of its median) and have an iris; NaN when none has.

    ``points`` ``(T, 68, 2)`` and ``iris`` ``(T, 2, 2)`` in the same frame (frontalised
    points and irises, or both in pixels)."""
    p = np.asarray(points, np.float64)
    ir = np.asarray(iris, np.float64)
    aspect = eye_aspect(p)
    h = np.full((len(p), 2), np.nan)
    for eye, (a, b) in enumerate(EYE_CORNERS):
        right_end, left_end = (a, b) if eye == 0 else (b, a)  # subject's right end first
        span = p[:, left_end] - p[:, right_end]
        width = np.linalg.norm(span, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = span / width[:, None]
            d = ir[:, eye] - (p[:, a] + p[:, b]) / 2
            h[:, eye] = np.einsum("tc,tc->t", d, u) / width
            shut = ~(aspect[:, eye] >= CLOSED_FRACTION * np.nanmedian(aspect[:, eye]))
        h[shut, eye] = np.nan
    out = np.full(len(p), np.nan)
    seen = np.isfinite(h).any(1)
    out[seen] = np.nanmean(h[seen], axis=1)
    return out


def signals(
    landmarks: np.ndarray, size: tuple[int, int], iris: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """Per-frame signals ``name -> (T,)`` (module docstring) from 68 points ``(T, 68, 2)``
    pixels of frames ``size`` (width, height), and the irises ``(T, 2, 2)`` pixels
    (without, no ``gaze_h``)."""
    lm = np.asarray(landmarks, np.float64)
    rot, trans = solve_head_pose(lm, size)
    k = camera_matrix(size)
    front = frontalise(lm, MEAN_FACE_MM[:, 2], rot, trans, k)
    out = face_signals(front)
    euler = relative_euler(rot)
    for j, name in enumerate(POSE_SIGNALS):
        out[name] = euler[:, j]
    if iris is not None:
        ir = np.asarray(iris, np.float64)
        depth = np.array([MEAN_FACE_MM[list(c), 2].mean() + IRIS_DEPTH_MM for c in EYE_CORNERS])
        out["gaze_h"] = gaze_signal(front, frontalise(ir, depth, rot, trans, k))
    return out


def remove_pose(signal: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """``signal (T,)`` less its least-squares fit on ``pose (T, k)`` (and a constant) over
    the frames where all are finite; other frames NaN. A diagnostic: what is left of a
    signal once everything that moves with the head pose is taken out."""
    s = np.asarray(signal, np.float64)
    x = np.column_stack([np.ones(len(s)), np.asarray(pose, np.float64)])
    ok = np.isfinite(s) & np.isfinite(x).all(1)
    out = np.full(len(s), np.nan)
    if ok.sum() > x.shape[1]:
        coef = np.linalg.lstsq(x[ok], s[ok], rcond=None)[0]
        out[ok] = s[ok] - x[ok] @ coef
    return out


# ---------------------------------------------------------------------------------------
# the solve's counterparts and scores


def key_signal(weights: np.ndarray, key_names: list[str], signal: str) -> np.ndarray | None:
    """The solve's counterpart of ``signal`` (:data:`KEYS_FOR_SIGNAL`): mean of its
    positive keys minus mean of its negative keys, or None if the rig has none of the
    positive keys. Keys are matched by ARKit base name, any side suffix, or on one side
    for a name with a side."""
    from fpc.core.solve.gaze import split_side

    rig = [split_side(n) for n in key_names]
    pos, neg = KEYS_FOR_SIGNAL[signal]
    w = np.asarray(weights, np.float64)

    def mean_of(names: tuple[str, ...]) -> np.ndarray | None:
        wanted = [split_side(n) for n in names]
        cols = [
            j
            for j, (base, side) in enumerate(rig)
            if any(base == b and (s is None or side == s) for b, s in wanted)
        ]
        return w[:, cols].mean(1) if cols else None

    p, n = mean_of(pos), mean_of(neg)
    if p is None:
        return None
    return p - n if n is not None else p


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson r over frames where both are finite; NaN when either is flat."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    n = min(len(a), len(b))
    a, b = a[:n], b[:n]
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) < 1e-9 or np.std(b[ok]) < 1e-9:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def solve_signals(
    weights: np.ndarray, key_names: list[str], head_euler: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """The solve's counterpart of every signal it has: :func:`key_signal` of the weights
    ``(T, m)``, and the head pose columns of ``head_euler (T, 3)`` (yaw, pitch, roll)."""
    out = {}
    for name in KEYS_FOR_SIGNAL:
        k = key_signal(weights, key_names, name)
        if k is not None:
            out[name] = k
    if head_euler is not None:
        head = np.asarray(head_euler, np.float64)
        for j, name in enumerate(POSE_SIGNALS):
            out[name] = head[:, j]
    return out


def score(
    weights: np.ndarray,
    key_names: list[str],
    judge_landmarks: np.ndarray,
    size: tuple[int, int] | None = None,
    iris: np.ndarray | None = None,
    head_euler: np.ndarray | None = None,
) -> dict:
    """``report name -> r`` between the solve (weights ``(T, m)``, optionally its head
    pose) and the judge's signals; NaN for a signal the solve or the judge lacks.
    ``size``: the frames' (width, height), default the extent of the landmarks."""
    lm = np.asarray(judge_landmarks, np.float64)
    if size is None:
        finite = lm[np.isfinite(lm).all(axis=(1, 2))]
        size = (
            tuple(int(v) for v in np.ceil(finite.reshape(-1, 2).max(0) * 1.1))
            if len(finite)
            else (1, 1)
        )
    ref = signals(lm, size, iris)
    mine = solve_signals(weights, key_names, head_euler)
    return {
        REPORT_NAMES[name]: correlation(ref[name], mine[name])
        if name in ref and name in mine
        else float("nan")
        for name in SIGNALS
    }
