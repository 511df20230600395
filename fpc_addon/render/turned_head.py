"""Renders of a head turned by known angles, with the face mesh found in each: the ground
truth for head pose and gaze (the demo's head-pose figure, ``bench/bench_head_pose.py``).

The camera stays where :func:`fpc_addon.render.scene.frame_camera` puts it in front of the
unturned head; the head object turns about the centre of the head.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from ...core.common.images import read_png
from ...core.common.quiet import quiet_descriptor
from ...core.take.face_mesh import NUM_POINTS
from ..bpy_io.rig import set_pose, shape_key_names
from .scene import SceneRenderer, basis_coords, frame_camera, rig_landmarks

MARGIN = 1.8  # framing margin over the landmark box: the face stays in view at 30 degrees


@dataclass
class TurnedRenders:
    """Face-mesh points ``(N, 478, 3)`` px of the renders (NaN where no face was found) and
    how long rendering and detection took, seconds."""

    points: np.ndarray
    render_s: float = 0.0
    detect_s: float = 0.0


def camera_rotation(euler_deg: Sequence[float]) -> np.ndarray:
    """Head rotation ``(3, 3)`` in Blender world axes for (yaw, pitch, roll) degrees in the
    camera frame of :mod:`core.take.head_pose` (the camera looks along +Y, +Z up, so camera
    (x right, y down, z away) = world (X, -Z, Y))."""
    from ...core.take import head_pose

    m = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    return m.T @ head_pose.euler_to_rotation(euler_deg) @ m


def head_pivot(obj) -> np.ndarray:
    """Object-local centre of the head: the landmarks' middle in x and z, the middle of the
    head's depth (vertices at landmark height) in y."""
    co = basis_coords(obj).astype(np.float64)
    idx = rig_landmarks(obj)
    lm = co[idx] if idx is not None else co
    lo, hi = lm[:, 2].min(), lm[:, 2].max()
    head = co[(co[:, 2] >= lo) & (co[:, 2] <= hi)]
    return np.array([lm[:, 0].mean(), (head[:, 1].min() + head[:, 1].max()) / 2, lm[:, 2].mean()])


def render_turned(
    obj,
    eulers: Sequence[Sequence[float]],
    poses: Sequence[dict[str, float]],
    size: int,
    folder: str | Path,
    detector,
) -> TurnedRenders:
    """Render ``obj`` turned by each ``eulers[i]`` (degrees) in shape-key pose ``poses[i]``
    (key name -> weight) with Workbench at ``size`` px into ``folder``, and run ``detector``
    (a :class:`core.take.face_mesh.FaceMeshDetector`) on each render."""
    names = shape_key_names(obj)
    framing = frame_camera(obj, margin=MARGIN)
    pivot = head_pivot(obj)
    base = obj.matrix_world.copy()
    to_pivot, from_pivot = Matrix.Translation(pivot.tolist()), Matrix.Translation((-pivot).tolist())
    out = TurnedRenders(np.full((len(eulers), NUM_POINTS, 3), np.nan, np.float32))
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    scene = bpy.context.scene
    try:
        with SceneRenderer([obj], framing, size=size) as renderer:
            renderer.show(0)  # the camera is placed once, in front of the unturned head
            for i, (euler, pose) in enumerate(zip(eulers, poses, strict=True)):
                t0 = time.perf_counter()
                w = np.zeros(len(names), np.float32)
                for key, value in pose.items():
                    w[names.index(key)] = value
                set_pose(obj, w, names)
                rot = Matrix(camera_rotation(euler).tolist()).to_4x4()
                obj.matrix_world = base @ to_pivot @ rot @ from_pivot
                bpy.context.view_layer.update()
                path = folder / f"{i:04d}.png"
                scene.render.filepath = str(path)
                with quiet_descriptor(1):  # Blender's "Saved: ..." line
                    bpy.ops.render.render(write_still=True)
                t1 = time.perf_counter()
                face = detector.detect_rgb(read_png(path))
                if face is not None:
                    out.points[i] = face.points
                out.render_s += t1 - t0
                out.detect_s += time.perf_counter() - t1
    finally:
        obj.matrix_world = base
    return out
