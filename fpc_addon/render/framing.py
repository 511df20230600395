"""Camera framing of one identity, the pinhole projection, and the in-frame check.

Every identity is framed on its own (:func:`frame_camera`): the camera looks at the face
from the object's local -Y (+Z up, so a rotated or parented head is seen from the front)
and is centred on, and sized to, that identity's landmarks in world space as Blender
renders them (modifiers, parents, object scale), in the rest pose and with each shape key
at weight 1. Heads of any size and anywhere in the scene fill the image alike.

:class:`CameraFraming` stores the camera relative to the identity object, so the same
framing follows the object if it moves, and one framing can be applied to several
objects (``render_poses(camera=...)``) where that is wanted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import bpy
import numpy as np
from mathutils import Euler, Matrix

from ...core.common.regions import LANDMARK_COUNT
from ...core.rig.spec import RigError
from .landmark_positions import (
    basis_coords,
    evaluable,
    landmark_world_positions,
    rig_landmarks,
    to_world,
    world_matrix,
)

# Object types that put geometry in a render (attachments of an identity shown with it).
GEOMETRY_TYPES = frozenset(
    ("MESH", "CURVE", "SURFACE", "META", "FONT", "CURVES", "POINTCLOUD", "VOLUME", "GREASEPENCIL")
)
# Camera-to-object rotation looking along local +Y: the camera's -Z onto +Y, its +Y onto +Z.
_FRONT_VIEW = np.array(Euler((math.pi / 2.0, 0.0, 0.0)).to_matrix(), np.float64)


class FramingError(RigError):
    """A render whose landmarks would fall outside the image (named identity and pose)."""


@dataclass
class CameraFraming:
    """A camera described relative to an identity object.

    ``matrix_object`` is the camera-to-object transform (4x4, object-local units;
    Blender camera axes: looks down -Z, +Y up). ``lens_mm``/``sensor_mm`` give the
    horizontal field of view; images are square.
    """

    matrix_object: Matrix
    lens_mm: float = 85.0
    sensor_mm: float = 36.0
    clip_start: float = 0.01
    clip_end: float = 100.0

    def intrinsics(self, size: int) -> dict:
        """Pinhole intrinsics in pixels for a ``size`` x ``size`` image."""
        f = self.lens_mm / self.sensor_mm * size
        return {"fx": f, "fy": f, "cx": size / 2.0, "cy": size / 2.0}

    def to_dict(self, size: int) -> dict:
        """JSON-ready description for manifests."""
        return {
            **self.intrinsics(size),
            "lens_mm": float(self.lens_mm),
            "sensor_width_mm": float(self.sensor_mm),
            "clip_start": float(self.clip_start),
            "clip_end": float(self.clip_end),
            "matrix_object": _rounded(self.matrix_object),
            "axes": "Blender camera: looks down -Z, +Y up; pose relative to each identity",
        }

    def world_matrix(self, obj: bpy.types.Object) -> Matrix:
        """Camera-to-world for ``obj`` (scale removed, so the camera stays a rigid frame)."""
        placed = Matrix(world_matrix(obj).tolist()) @ self.matrix_object
        loc, rot, _scale = placed.decompose()
        return Matrix.LocRotScale(loc, rot, None)


def _rounded(matrix) -> list[list[float]]:
    return [[round(float(v), 6) for v in row] for row in matrix]


def _rotation(matrix: np.ndarray) -> np.ndarray:
    """The rotation ``(3, 3)`` of an object matrix, scale and shear removed."""
    return np.array(Matrix(matrix.tolist()).to_quaternion().to_matrix(), np.float64)


def rendered_children(obj: bpy.types.Object) -> list[bpy.types.Object]:
    """Descendants of ``obj`` that put geometry in its renders (eyes, teeth, hair)."""
    return [c for c in obj.children_recursive if c.type in GEOMETRY_TYPES and not c.hide_render]


def _geometry_corners(obj: bpy.types.Object) -> np.ndarray:
    """``(8 * n, 3)`` world corners of the bounding boxes of ``obj`` and of the geometry
    children the user renders with it (eyes, teeth, hair as separate objects)."""
    parts = [obj, *rendered_children(obj)]
    return np.concatenate(
        [to_world(np.array([tuple(v) for v in o.bound_box]), world_matrix(o)) for o in parts]
    )


def framing_points(
    obj: bpy.types.Object, poses: np.ndarray | None = None, key_names: Sequence[str] = ()
) -> tuple[np.ndarray, bool]:
    """World points the framing of ``obj`` keeps in view, and whether they are landmarks.

    The 68 landmarks in the rest pose, with each shape key alone at weight 1 (the per-key
    extremes, so a wide jawOpen keeps the chin in frame) and in every pose of ``poses``
    (``(n, len(key_names))`` weights). Without landmarks: the bounding boxes of the mesh
    and its rendered child objects. Returns ``((P, 3) float64, has_landmarks)``."""
    if rig_landmarks(obj) is None:
        return _geometry_corners(obj), False
    keys = obj.data.shape_keys
    all_keys = [kb.name for kb in keys.key_blocks[1:]] if keys is not None else []
    single = np.vstack([np.zeros((1, len(all_keys)), np.float32), np.eye(len(all_keys))])
    parts = [landmark_world_positions([obj], single, all_keys)[0]]
    if poses is not None and len(key_names):
        weights = np.atleast_2d(np.asarray(poses, dtype=np.float32))
        if weights.shape[1] != len(key_names):
            raise ValueError(f"poses have {weights.shape[1]} columns for {len(key_names)} keys")
        parts.append(landmark_world_positions([obj], weights, list(key_names))[0])
    return np.concatenate([p.reshape(-1, 3) for p in parts]), True


def frame_camera(
    target: bpy.types.Object,
    lens_mm: float = 85.0,
    margin: float = 1.4,
    poses: np.ndarray | None = None,
    key_names: Sequence[str] = (),
    points: np.ndarray | None = None,
) -> CameraFraming:
    """Frame ``target``'s face so that it stays in view in every expression.

    Seen from the object's local -Y, centred on the box around :func:`framing_points`
    (world space) and spanning ``margin`` times the box's larger side across the view
    (``margin`` 1.25 for a rig without landmarks, whose box already holds the whole
    head). It depends only on the object (and ``poses``), so every caller framing the
    same identity gets the same camera. ``points`` ``(P, 3)`` world: frame these instead
    of :func:`framing_points`, with ``margin`` as given.
    """
    if target is None or target.type != "MESH":
        raise RigError("frame_camera needs a mesh object")
    if len(basis_coords(target)) == 0:
        raise RigError(f"{target.name}: mesh has no vertices to frame")
    with evaluable([target, *rendered_children(target)]):
        if points is None:
            pts, has_landmarks = framing_points(target, poses, key_names)
        else:
            pts, has_landmarks = np.asarray(points, np.float64).reshape(-1, 3), True
        to_object = world_matrix(target)
        corners = _geometry_corners(target)
    if not has_landmarks:
        margin = 1.25
    axes = _rotation(to_object) @ _FRONT_VIEW  # camera axes in world, columns x, y, z
    q = pts @ axes  # the points in camera-aligned coordinates
    lo, hi = q.min(axis=0), q.max(axis=0)
    centre = (lo + hi) / 2.0
    extent = max(float(hi[0] - lo[0]), float(hi[1] - lo[1]), 1e-6) * margin
    sensor_mm = 36.0
    distance = extent / 2.0 / math.tan(math.atan(sensor_mm / 2.0 / lens_mm))
    camera = np.eye(4)
    camera[:3, :3] = axes
    camera[:3, 3] = axes @ np.array([centre[0], centre[1], centre[2] + distance])
    depth = np.ptp(corners @ axes[:, 2])
    return CameraFraming(
        matrix_object=Matrix((np.linalg.inv(to_object) @ camera).tolist()),
        lens_mm=lens_mm,
        sensor_mm=sensor_mm,
        clip_start=max(distance * 0.05, 1e-4),
        clip_end=distance + float(depth) * 2.0 + extent * 4.0,
    )


def framings_for(
    objects: Sequence[bpy.types.Object],
    camera: CameraFraming | Sequence[CameraFraming] | None = None,
) -> list[CameraFraming]:
    """One framing per object: each framed on its own (``camera`` None), one framing
    shared by all (placed relative to each object), or one given per object."""
    if camera is None:
        return [frame_camera(o) for o in objects]
    if isinstance(camera, CameraFraming):
        return [camera] * len(objects)
    camera = list(camera)
    if len(camera) != len(objects):
        raise ValueError(f"{len(camera)} camera framings for {len(objects)} objects")
    return camera


def project_points(
    world: np.ndarray, framing: CameraFraming, obj: bpy.types.Object, size: int
) -> tuple[np.ndarray, np.ndarray]:
    """World points ``(..., 3)`` -> ``((..., 2) float32 pixels, (...,) depth)`` through
    ``framing``'s camera in front of ``obj``: x right, y down from the top-left image
    corner; depth in front of the camera (<= 0 behind it)."""
    camera = np.array(framing.world_matrix(obj), np.float64)
    to_cam = np.linalg.inv(camera)
    pts = to_world(world, to_cam)
    f = framing.intrinsics(size)["fx"]
    depth = -pts[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = size / 2.0 + f * pts[..., 0] / depth
        y = size / 2.0 - f * pts[..., 1] / depth
    return np.stack([x, y], -1).astype(np.float32), depth


def outside_image(pixels: np.ndarray, depth: np.ndarray, size: int) -> np.ndarray:
    """``(...,)`` bool: landmarks behind the camera or outside the ``size`` px image (NaN,
    a rig without landmarks, counts as inside)."""
    with np.errstate(invalid="ignore"):
        out = (pixels < 0).any(-1) | (pixels > size).any(-1) | (depth <= 0)
    return out & np.isfinite(pixels).all(-1)


def check_in_frame(pixels: np.ndarray, depth: np.ndarray, size: int, what: str) -> None:
    """Raise :class:`FramingError` naming ``what`` (identity and pose) when any of the
    ``(68, 2)`` landmarks lies outside the image."""
    bad = outside_image(pixels, depth, size)
    if not bad.any():
        return
    shown = pixels[np.isfinite(pixels).all(-1)]
    raise FramingError(
        f"{what}: {int(bad.sum())} of {LANDMARK_COUNT} landmarks fall outside the {size} px "
        f"image (x {shown[:, 0].min():.0f}..{shown[:, 0].max():.0f}, y "
        f"{shown[:, 1].min():.0f}..{shown[:, 1].max():.0f}); nothing was written for it. "
        "The camera frames each identity from its local -Y on its fpc_landmark vertices: "
        "check that the face looks toward the object's local -Y, that the landmarks are "
        "marked on the face, and that no modifier or driver moves the face out of view"
    )
