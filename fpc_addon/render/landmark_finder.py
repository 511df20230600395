"""Find a rig's 68 landmark vertices by itself: render its face from the front, let the
face mesh read the 68 points, and take the skin's vertex under each
(:mod:`core.rig.landmark_placement`).

The render shows the rig at rest with the jaw a little open (its ``jawOpen`` key at
:data:`JAW_OPEN`, when it has one), so that the inner lips' upper and lower points fall
on different vertices. The same vertex indices serve every identity of the same
topology. Used by the Rig panel's *Find Landmarks*, ``fpc find-landmarks`` and
``fpc.api.find_landmarks``.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ...core.common.fileio import read_json, write_json
from ...core.common.images import read_png, write_png
from ...core.pipeline.solving import by_base_name
from ...core.rig import landmark_placement as lp
from ...core.rig.spec import RigError
from ..bpy_io import landmarks
from ..bpy_io.rig import shape_key_names
from .framing import frame_camera, project_points
from .landmark_positions import basis_coords, key_deltas, to_world
from .scene import SceneRenderer

RENDER_SIZE = 768  # px: the face spans a few hundred of them when the whole head is framed
JAW_OPEN = 0.25  # the jawOpen weight of the render
DEPTH_TOLERANCE = 0.03  # inter-ocular distances behind the front-most vertex near a point
# The inner lips' points lie where the lips roll in, behind their front: taken from the
# front, the ICT rig's jaw followed the actor's lip gap at r 0.89 against 0.94 with its
# own marks (16 shared clips); from 0.3 behind it, at 0.93 (docs/rigs.md).
INNER_LIP_DEPTH_TOLERANCE = 0.3
INNER_LIPS = range(60, 68)
# A face on a larger mesh (a whole body) is framed alone: the vertices the shape keys move
# (by more than MOVED_SHARE of the largest move), when they span less than FACE_SHARE of
# the mesh across the front view. Framed with the whole body, the face of a standing
# figure is about 70 px of the render, too small for the face mesh to find. A head (the
# sample head's keys span 0.53 of its mesh, ICT-FaceKit's 0.95) keeps its whole box.
MOVED_SHARE = 0.05
FACE_SHARE = 0.4
FACE_MARGIN = 1.6  # the moved part (mostly the face) spans 1 / 1.6 of the view
VERTICES_FORMAT = "fpc-landmark-vertices"
VERTICES_VERSION = 1


@dataclass
class FoundLandmarks:
    """What :func:`find_landmarks` found on one rig."""

    placement: lp.Placement  # the chosen vertices and their residuals
    detected: np.ndarray  # (68, 2) px: the face mesh's points on the render
    projected: np.ndarray  # (68, 2) px: where the chosen vertices project on it
    image: np.ndarray  # (size, size, 3) uint8: the render

    def summary(self) -> str:
        """One line: the residuals in inter-ocular distances."""
        rel = self.placement.relative_residual()
        return (
            f"68 landmarks found; each vertex lies {np.median(rel):.3f} inter-ocular "
            f"distances from the detected point (median; largest {rel.max():.3f}, "
            f"landmark {int(np.argmax(rel))})"
        )

    def preview(self, path: str | Path) -> Path:
        """Write the render with the detected points (red) and the chosen vertices
        (green, numbered) to the PNG ``path``."""
        import cv2

        image = np.ascontiguousarray(self.image[..., ::-1])  # BGR for drawing
        scale = max(1, round(image.shape[0] / 512))
        for i, (p, q) in enumerate(zip(self.detected, self.projected, strict=True)):
            cv2.circle(image, tuple(int(v) for v in np.round(p)), 2 * scale, (0, 0, 255), -1)
            cv2.circle(image, tuple(int(v) for v in np.round(q)), 2 * scale, (0, 200, 0), 1)
            cv2.putText(
                image, str(i), tuple(int(v) + 3 for v in np.round(q)),
                cv2.FONT_HERSHEY_PLAIN, 0.6 * scale, (0, 200, 0), 1,
            )  # fmt: skip
        return write_png(path, image[..., ::-1])


def _render_pose(names: list[str]) -> np.ndarray:
    """The render's weights for shape keys ``names``: all 0, jawOpen (by base name) at
    :data:`JAW_OPEN`."""
    return np.array(by_base_name(names, {"jawOpen": JAW_OPEN}, 0.0), np.float32)


def _pieces(mesh) -> tuple[np.ndarray, np.ndarray]:
    """``(V,)`` connected-piece labels of ``mesh``'s vertices and whether each lies on an
    open piece (:func:`core.rig.landmark_placement.open_pieces`)."""
    edges = np.empty(len(mesh.edges) * 2, np.int32)
    mesh.edges.foreach_get("vertices", edges)
    loop_edges = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("edge_index", loop_edges)
    uses = np.bincount(loop_edges, minlength=len(mesh.edges))
    labels = lp.connected_components(edges.reshape(-1, 2), len(mesh.vertices))
    return labels, lp.open_pieces(labels, edges.reshape(-1, 2), uses)


def face_points(target) -> np.ndarray | None:
    """World positions ``(n, 3)``, as evaluated now (an armature's pose followed), of the
    vertices ``target``'s shape keys move (by more than :data:`MOVED_SHARE` of the largest
    move), when at rest they span less than :data:`FACE_SHARE` of the mesh across the
    front view (the object's X and Z): a face on a body. None when they span more (a head,
    framed whole) or nothing moves."""
    rest = basis_coords(target).astype(np.float64)
    moved = np.zeros(len(rest))
    for name in shape_key_names(target):  # one key at a time: a body has many vertices
        delta = key_deltas(target, [name], None)[0]
        np.maximum(moved, np.linalg.norm(delta, axis=1), out=moved)
    if not moved.max() > 0:
        return None
    face = moved > MOVED_SHARE * moved.max()
    across = [0, 2]  # the front view looks along the object's -Y
    span = np.ptp(rest[face][:, across], axis=0).max()
    if span >= FACE_SHARE * np.ptp(rest[:, across], axis=0).max():
        return None
    return _evaluated_geometry(target)[0][face]


def _evaluated_geometry(target) -> tuple[np.ndarray, np.ndarray]:
    """World ``(V, 3)`` positions and normals of ``target``'s ``V`` vertices as evaluated
    now. Modifiers that keep the mesh's vertices first (armature, subdivision) are
    followed, as the renderer's landmarks follow them."""
    count = len(target.data.vertices)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = target.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        n = len(mesh.vertices)
        if n < count:
            mods = ", ".join(m.name for m in target.modifiers if m.show_render) or "none"
            raise RigError(
                f"{target.name}: its modifiers ({mods}) remove vertices ({count} -> {n}), so "
                "landmark vertices cannot be chosen on it; disable such a modifier for "
                "renders, or mark the landmarks by hand"
            )
        co = np.empty(n * 3, np.float32)
        normals = np.empty(n * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        mesh.vertex_normals.foreach_get("vector", normals)
        matrix = np.array(evaluated.matrix_world, np.float64)
    finally:
        evaluated.to_mesh_clear()
    world = to_world(co.reshape(-1, 3)[:count], matrix)
    rotation = np.linalg.inv(matrix[:3, :3]).T  # normals follow the inverse transpose
    world_normals = normals.reshape(-1, 3)[:count].astype(np.float64) @ rotation.T
    return world, world_normals


def find_landmarks(target, detector=None, size: int = RENDER_SIZE) -> FoundLandmarks:
    """The 68 landmark vertices of ``target`` (a mesh object whose face looks along its
    local -Y, Blender's front view), found on one Workbench render of ``size`` px read by
    ``detector`` (a :class:`core.take.face_mesh.FaceMeshDetector`; default a new one).
    Writes nothing to the rig: :func:`apply_landmarks` does."""
    from ...core.take.face_mesh import FaceMeshDetector, FaceMeshUnavailable

    if target is None or target.type != "MESH":
        raise RigError("finding landmarks needs a mesh object as the target rig")
    if len(target.data.vertices) < landmarks.COUNT:
        raise RigError(f"{target.name}: the mesh has fewer than 68 vertices")
    names = shape_key_names(target)
    weights = _render_pose(names)
    face = face_points(target)
    if face is None:
        framing = frame_camera(target)
    else:
        framing = frame_camera(target, margin=FACE_MARGIN, points=face)
    own = detector is None
    try:
        detector = detector or FaceMeshDetector(video_mode=False, max_faces=1)
    except FaceMeshUnavailable as exc:
        raise RigError(f"{target.name}: finding landmarks needs the face mesh: {exc}") from exc
    try:
        with tempfile.TemporaryDirectory(prefix="fpc_landmarks_") as tmp:
            with SceneRenderer([target], framing, size) as renderer:
                path = Path(tmp) / "front.png"
                renderer.render(0, weights, names, path)
                world, normals = _evaluated_geometry(target)
            image = read_png(path)
        found = detector.detect_rgb(image)
    finally:
        if own:
            detector.close()
    if found is None:
        raise RigError(
            f"{target.name}: the face mesh found no face on a front render of the rig; its "
            "face must look along the object's -Y axis (Blender's front view) with eyes, "
            "nose and mouth visible. Mark the landmarks by hand in Edit Mode (Assign)"
        )
    detected = found.ibug68().astype(np.float64)
    pixels, depth = project_points(world, framing, target, size)
    camera = np.array(framing.world_matrix(target), np.float64)[:3, 3]
    facing = np.einsum("ij,ij->i", normals, camera - world) > 0
    labels, open_piece = _pieces(target.data)
    try:
        skin = lp.skin_candidates(pixels, depth, facing, labels, open_piece, detected[lp.NOSE_TIP])
        f = framing.intrinsics(size)["fx"]
        iod_world = lp.inter_ocular(detected) * float(np.median(depth[skin])) / f
        tolerance = np.full(landmarks.COUNT, DEPTH_TOLERANCE)
        tolerance[list(INNER_LIPS)] = INNER_LIP_DEPTH_TOLERANCE
        placement = lp.choose_vertices(detected, pixels, depth, skin, tolerance * iod_world)
    except lp.PlacementError as exc:
        raise RigError(f"{target.name}: {exc}; mark the landmarks by hand (Assign)") from exc
    projected = pixels[placement.vertices]
    return FoundLandmarks(placement, detected.astype(np.float32), projected, image)


def save_vertices(path: str | Path, target, found: FoundLandmarks) -> Path:
    """Write the found vertices of ``target`` as a landmark-vertices JSON file
    (:data:`VERTICES_FORMAT`, atomically): what a worker hands the open Blender."""
    return write_json(
        path,
        {
            "format": VERTICES_FORMAT,
            "version": VERTICES_VERSION,
            "target": target.name,
            "vertex_count": len(target.data.vertices),
            "vertices": [int(v) for v in found.placement.vertices],
            "residual_iod": [round(float(r), 5) for r in found.placement.relative_residual()],
        },
    )


def load_vertices(path: str | Path, target) -> np.ndarray:
    """``(68,)`` vertex indices of a :func:`save_vertices` file, checked against
    ``target``'s mesh (the same vertex count; indices inside it)."""
    data = read_json(path, VERTICES_FORMAT, VERTICES_VERSION, "find the landmarks again")
    vertices = np.asarray(data.get("vertices", []), np.int64)
    count = len(target.data.vertices)
    if data.get("vertex_count") != count:
        raise RigError(
            f"{path}: the landmarks were found on a mesh of {data.get('vertex_count')} "
            f"vertices, {target.name} has {count}; save the file and find them again"
        )
    if vertices.shape != (landmarks.COUNT,) or vertices.min() < 0 or vertices.max() >= count:
        raise RigError(f"{path}: not 68 vertex indices of {target.name}; find them again")
    return vertices


def apply_landmarks(objects: Sequence, vertices: np.ndarray) -> list[str]:
    """Mark ``vertices (68,)`` as the landmarks of every mesh in ``objects`` with the
    vertex count of the first; returns the names of those left as they were (another
    topology)."""
    objects = list(objects)
    count = len(objects[0].data.vertices)
    skipped = []
    for obj in objects:
        if obj.type != "MESH" or len(obj.data.vertices) != count:
            skipped.append(obj.name)
            continue
        landmarks.set_landmark_vertices(obj.data, np.asarray(vertices, np.int64))
    return skipped
