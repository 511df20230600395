"""A rig's 68 landmark vertices chosen from landmarks detected on a render of it.

The face mesh reads the 68 iBUG points on a frontal render of the rig. Each point then
becomes the vertex of the face's skin that projects nearest to it among those the
camera sees:

- only vertices whose normal faces the camera count, on the connected piece of mesh
  under the nose tip and on every other open piece (lids, brows or lips modelled apart);
  closed pieces (eyeballs, most teeth) do not;
- of the vertices within :data:`SEARCH_RADIUS` inter-ocular distances of the point, the
  front-most surface is kept (those within ``depth_tolerance`` of the nearest one), so a
  point on the lid's edge does not land on the cheek behind it;
- every landmark gets its own vertex: where two points would take the same one, the
  point farther from it takes its next best.

Pure numpy; the Blender half renders, detects and projects
(:mod:`fpc.fpc_addon.render.landmark_finder`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.regions import LANDMARK_COUNT

NOSE_TIP = 30
EYE_CORNERS = (36, 45)  # outer corners: the inter-ocular distance
SEARCH_RADIUS = 0.05  # inter-ocular distances around each detected point
NEAREST = 8  # vertices considered where none lie within the radius


class PlacementError(ValueError):
    """The detected points and the mesh do not give 68 distinct landmark vertices."""


@dataclass
class Placement:
    """The chosen vertices and how well they fit the detected points."""

    vertices: np.ndarray  # (68,) int64 vertex index per iBUG landmark
    residual: np.ndarray  # (68,) px from each detected point to its vertex's projection
    inter_ocular: float  # px between the detected outer eye corners

    def relative_residual(self) -> np.ndarray:
        """``(68,)`` :attr:`residual` in inter-ocular distances."""
        return self.residual / self.inter_ocular


def inter_ocular(points: np.ndarray) -> float:
    """The distance between the outer eye corners of 68 points ``(68, 2)`` (their units)."""
    points = np.asarray(points, np.float64)
    return float(np.linalg.norm(points[EYE_CORNERS[1]] - points[EYE_CORNERS[0]]))


def connected_components(edges: np.ndarray, count: int) -> np.ndarray:
    """``(count,)`` int64 label of each vertex's connected piece, from ``edges (E, 2)``
    vertex pairs (labels are the smallest vertex index of each piece)."""
    parent = np.arange(count)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in np.asarray(edges, np.int64).reshape(-1, 2):
        ra, rb = root(int(a)), root(int(b))
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    return np.array([root(i) for i in range(count)], np.int64)


def choose_vertices(
    points: np.ndarray,
    pixels: np.ndarray,
    depth: np.ndarray,
    candidates: np.ndarray,
    depth_tolerance: float | np.ndarray,
) -> Placement:
    """The landmark vertices for detected ``points (68, 2)`` px.

    ``pixels (V, 2)`` and ``depth (V,)`` are every vertex's projection and distance in
    front of the camera (world units); ``candidates (V,)`` bool the vertices that may
    hold a landmark (facing the camera, on the skin); ``depth_tolerance`` (world units,
    one for all or ``(68,)``) how far behind the front-most vertex near a point a vertex
    still counts as seen."""
    points = np.asarray(points, np.float64)
    if points.shape != (LANDMARK_COUNT, 2) or not np.isfinite(points).all():
        raise PlacementError(f"need 68 finite detected points, got {points.shape}")
    pool = np.flatnonzero(np.asarray(candidates, bool) & np.isfinite(pixels).all(1))
    if len(pool) < LANDMARK_COUNT:
        raise PlacementError(
            f"only {len(pool)} vertices face the camera on the face's skin; 68 are needed"
        )
    iod = inter_ocular(points)
    if not iod > 0:
        raise PlacementError("the detected eye corners coincide")
    pix = np.asarray(pixels, np.float64)[pool]
    dep = np.asarray(depth, np.float64)[pool]
    tolerance = np.broadcast_to(np.asarray(depth_tolerance, np.float64), (LANDMARK_COUNT,))
    ranked: list[np.ndarray] = []  # per landmark: pool positions, best first
    for p, tol in zip(points, tolerance, strict=True):
        dist = np.linalg.norm(pix - p, axis=1)
        near = np.flatnonzero(dist <= SEARCH_RADIUS * iod)
        if not len(near):
            near = np.argsort(dist)[:NEAREST]
        seen = near[dep[near] <= dep[near].min() + tol]
        ranked.append(seen[np.argsort(dist[seen], kind="stable")])
    chosen = np.full(LANDMARK_COUNT, -1, np.int64)
    taken: set[int] = set()
    best = [np.linalg.norm(pix[r[0]] - points[i]) for i, r in enumerate(ranked)]
    for i in np.argsort(best, kind="stable"):  # the surest points choose first
        free = [int(j) for j in ranked[i] if int(j) not in taken]
        if not free:
            dist = np.linalg.norm(pix - points[i], axis=1)
            free = [int(j) for j in np.argsort(dist, kind="stable") if int(j) not in taken][:1]
        chosen[i] = free[0]
        taken.add(free[0])
    vertices = pool[chosen]
    residual = np.linalg.norm(pix[chosen] - points, axis=1)
    return Placement(vertices.astype(np.int64), residual, iod)


def open_pieces(labels: np.ndarray, edges: np.ndarray, faces_per_edge: np.ndarray) -> np.ndarray:
    """``(V,)`` bool: vertices of the pieces (``labels``, :func:`connected_components`)
    with a boundary, an edge of ``edges (E, 2)`` that only one face uses
    (``faces_per_edge (E,)``)."""
    border = np.asarray(edges, np.int64).reshape(-1, 2)[np.asarray(faces_per_edge) == 1, 0]
    return np.isin(labels, labels[border])


def skin_candidates(
    pixels: np.ndarray,
    depth: np.ndarray,
    facing: np.ndarray,
    labels: np.ndarray,
    open_piece: np.ndarray,
    nose_tip: np.ndarray,
) -> np.ndarray:
    """``(V,)`` bool: the vertices facing the camera on an open piece (``open_piece``,
    :func:`open_pieces`) or on the piece at the detected ``nose_tip (2,)`` px: that of
    the front-most of the :data:`NEAREST` facing vertices projecting nearest to it (a
    closed head is skin too). ``labels``: :func:`connected_components`."""
    facing = np.asarray(facing, bool)
    index = np.flatnonzero(facing & np.isfinite(pixels).all(1))
    if not len(index):
        raise PlacementError("no vertex of the mesh faces the camera")
    dist = np.linalg.norm(np.asarray(pixels, np.float64)[index] - nose_tip, axis=1)
    near = index[np.argsort(dist)[:NEAREST]]
    tip = near[np.argmin(np.asarray(depth)[near])]
    return facing & (np.asarray(open_piece, bool) | (labels == labels[tip]))
