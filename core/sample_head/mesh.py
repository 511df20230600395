"""The canonical (mean-face) mesh of the sample head, before any identity warp.

Conventions as in :mod:`.sample_head`: metres, +Z up, the face looks toward -Y, +X is
the subject's left. The skin is a latitude/longitude grid over an implicit head, pushed
forward by a face relief; its rows bend around the mouth so that the lip outlines are
grid rows, the mouth row is cut open between the corners (outer and inner lip rows),
and cells inside the eye spheres are removed. Eyeballs, lid shells, brow strips, teeth,
the mouth cavity, the tongue and the neck are separate parametric parts. All identities
share this topology and the landmark vertex ids chosen here.

Its length is one table-driven construction (profile curves, rings, landmark placement)
that reads top to bottom; split, the pieces would only make sense together.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..common.regions import LANDMARK_COUNT

# Part labels stored per vertex (``HeadGeometry.parts``).
(
    SKIN,
    BROW,
    EYE_R,
    EYE_L,
    LID_UR,
    LID_LR,
    LID_UL,
    LID_LL,
    TEETH_UP,
    TEETH_LO,
    CAVITY,
    TONGUE,
    NECK,
) = range(13)
PART_NAMES = (
    "skin", "brow", "eye_R", "eye_L", "lid_upper_R", "lid_lower_R", "lid_upper_L",
    "lid_lower_L", "teeth_upper", "teeth_lower", "mouth_cavity", "tongue", "neck",
)  # fmt: skip

MATERIAL_NAMES = (
    "FPC_Skin", "FPC_Lips", "FPC_Brow", "FPC_Sclera", "FPC_Iris", "FPC_Pupil", "FPC_Lash",
    "FPC_MouthInterior", "FPC_Teeth", "FPC_Tongue", "FPC_Nostril",
)  # fmt: skip
(M_SKIN, M_LIPS, M_BROW, M_SCLERA, M_IRIS, M_PUPIL, M_LASH, M_MOUTH, M_TEETH, M_TONGUE,
 M_NOSTRIL) = range(len(MATERIAL_NAMES))  # fmt: skip

# Canonical (mean-face) feature positions, metres.
EYE_X = 0.032
EYE_Z = 0.002
EYE_RADIUS = 0.0125
LID_RADIUS_UPPER = 1.13  # times the eye radius
LID_RADIUS_LOWER = 1.10
LID_HALF_WIDTH = 1.05  # rad, azimuth of the eye corners seen from the eye centre
LID_UPPER_OPEN = 0.58  # rad, elevation of the upper-lid edge at its middle
LID_LOWER_OPEN = 0.40  # rad, depression of the lower-lid edge
LID_OVERLAP = 0.04  # rad, how far the lids overlap past the corners
LID_COLUMNS = 19  # spaced LID_HALF_WIDTH / 6 apart, so +-A and +-A/3 are columns
BROW_Z = 0.024
NOSE_TOP_Z = 0.010
NOSE_TIP_Z = -0.036
MOUTH_HALF_WIDTH = 0.025
MOUTH_ROW_ELEVATION = -0.62  # rad, the grid row along which the lips part
LIP_UPPER_HEIGHT = 0.0085
LIP_LOWER_HEIGHT = 0.0095
JAW_PIVOT = (0.0, 0.004, -0.018)
INNER_LIP_DEPTH = 0.0045


# ---------------------------------------------------------------------------------------
# small numeric helpers


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    """0 at ``e0``, 1 at ``e1`` (either order), cubic in between."""
    t = np.clip((np.asarray(x, dtype=np.float64) - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def gauss(d2: np.ndarray) -> np.ndarray:
    """``exp(-d2 / 2)`` for a squared, already scaled distance."""
    return np.exp(-0.5 * d2)


def rotate(points: np.ndarray, centre: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotate (N, 3) points about the line through ``centre`` along ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    v = points - centre
    c, s = np.cos(angle), np.sin(angle)
    return centre + v * c + np.cross(k, v) * s + np.outer(v @ k, k) * (1.0 - c)


def turn_axis(target: np.ndarray) -> np.ndarray:
    """Axis that, with a positive angle, turns the forward direction (-Y) toward ``target``."""
    return np.cross(np.array([0.0, -1.0, 0.0]), np.asarray(target, dtype=np.float64))


def _direction(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Unit vectors for azimuth ``theta`` (0 = front/-Y, + toward +X) and elevation ``phi``."""
    theta, phi = np.broadcast_arrays(theta, phi)
    cp = np.cos(phi)
    return np.stack([np.sin(theta) * cp, -np.cos(theta) * cp, np.sin(phi)], axis=-1)


# ---------------------------------------------------------------------------------------
# the canonical skin


def _head_field(p: np.ndarray) -> np.ndarray:
    """Signed implicit of the head (the neck is a separate tube): < 0 inside. ``p`` (..., 3)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    # Cranium-and-face superellipsoid; the jaw narrows toward the chin and the lower front
    # is squarer than an ellipse so the chin stands forward.
    ax = 0.079 * (1.0 - 0.19 * smoothstep(0.0, -0.105, z))
    ay = np.where(y < 0, 0.097, 0.103)
    az = np.where(z < 0, 0.117, 0.112)
    qx, qy, qz = x / ax, (y - 0.006) / ay, (z - 0.004) / az
    power = (
        2.0
        + 1.2 * smoothstep(0.0, -0.5, qz) * smoothstep(0.0, -0.4, qy)
        + 0.6 * smoothstep(0.1, 0.7, qz)
    )
    yz = (np.abs(qy) ** power + np.abs(qz) ** power) ** (1.0 / power)
    p2 = 2.0 + 0.7 * smoothstep(0.15, 0.8, qz)  # a rounder, less egg-like crown
    return ((np.abs(qx) ** p2 + yz**p2) ** (1.0 / p2) - 1.0) * 0.09


def _surface_radius(dirs: np.ndarray) -> np.ndarray:
    """Distance from the origin to the implicit head along each unit direction (bisection)."""
    lo = np.full(dirs.shape[:-1], 0.01)
    hi = np.full(dirs.shape[:-1], 0.40)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        inside = _head_field(dirs * mid[..., None]) < 0
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    return 0.5 * (lo + hi)


def _face_relief(x: np.ndarray, z: np.ndarray, z_mouth: float) -> np.ndarray:
    """Forward (-Y) relief of the face in metres at face-plane coordinates ``x, z``."""
    ax = np.abs(x)
    brow = 0.0055 * gauss(((z - 0.027) / 0.010) ** 2) * np.exp(-((x / 0.052) ** 4))
    socket = 0.012 * gauss(((ax - EYE_X) / 0.016) ** 2 + ((z - EYE_Z) / 0.0115) ** 2)
    span = NOSE_TOP_Z - NOSE_TIP_Z
    t = np.clip((NOSE_TOP_Z - z) / span, 0.0, 1.0)
    ridge = np.where(
        z > NOSE_TOP_Z,
        0.0045 * gauss(((z - NOSE_TOP_Z) / 0.007) ** 2),
        np.where(
            z >= NOSE_TIP_Z,
            0.0045 + 0.0215 * t**1.4,
            0.026 * gauss(((z - NOSE_TIP_Z) / 0.0055) ** 2),
        ),
    )
    width = 0.0055 + 0.0055 * t**2
    nose = ridge * gauss((x / width) ** 2)
    alae = 0.010 * gauss(((ax - 0.0125) / 0.0045) ** 2 + ((z - NOSE_TIP_Z + 0.003) / 0.0055) ** 2)
    cheek = 0.0065 * gauss(((ax - 0.046) / 0.014) ** 2 + ((z + 0.022) / 0.013) ** 2)
    muzzle = 0.010 * gauss((x / 0.027) ** 2 + ((z - z_mouth) / 0.022) ** 2)
    lip_x = np.clip(1.0 - (x / (MOUTH_HALF_WIDTH + 0.002)) ** 2, 0.0, 1.0) ** 0.6
    upper = 0.0032 * gauss(((z - z_mouth - 0.0045) / 0.0033) ** 2) * lip_x
    lower = 0.0045 * gauss(((z - z_mouth + 0.0055) / 0.0040) ** 2) * lip_x
    groove = 0.003 * gauss((x / 0.02) ** 2 + ((z - z_mouth + 0.017) / 0.004) ** 2)
    chin = 0.006 * gauss((x / 0.018) ** 2 + ((z + 0.097) / 0.011) ** 2)
    return brow - socket + nose + alae + cheek + muzzle + upper + lower - groove + chin


def _skin_points(theta: np.ndarray, phi: np.ndarray, z_mouth: float) -> np.ndarray:
    """Skin positions (..., 3) for grid angles: implicit head, face relief, ears."""
    d = _direction(theta, phi)
    p = d * _surface_radius(d)[..., None]
    front = smoothstep(0.15, 0.55, -d[..., 1])
    p[..., 1] -= front * _face_relief(p[..., 0], p[..., 2], z_mouth)
    side = smoothstep(0.55, 0.9, np.abs(d[..., 0]))
    ear = 0.011 * gauss(((p[..., 1] - 0.012) / 0.010) ** 2 + ((p[..., 2] + 0.006) / 0.020) ** 2)
    p[..., 0] += np.sign(p[..., 0]) * side * ear
    return p


LIP_ROWS = 5  # grid rows across each lip, so the lip outline follows a row
_LIP_BAND = 0.2  # rad of elevation above/below the mouth row whose rows bend with the lips
_ROW_SCALE = 0.081  # metres of height per rad of elevation around the mouth row


def lip_heights(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Upper and lower lip heights (m) at face-plane ``x``, with a cupid's bow."""
    lip_x = np.clip(1.0 - (x / MOUTH_HALF_WIDTH) ** 2, 0.0, 1.0)
    bow = 1.0 - 0.16 * gauss((x / 0.0045) ** 2)
    upper = np.maximum(LIP_UPPER_HEIGHT * lip_x**0.45 * bow, 0.0012)
    lower = np.maximum(LIP_LOWER_HEIGHT * lip_x**0.55, 0.0012)
    return upper, lower


def _grid_angles() -> tuple[np.ndarray, np.ndarray, int]:
    """Column azimuths (C,), per-vertex row elevations (R, C) top to bottom, mouth row index.

    Around the mouth row the rows bend so that the lip outlines are grid rows.
    """
    s = np.linspace(-1.0, 1.0, 97)[:-1]
    theta = np.pi * (0.36 * s + 0.64 * s**3)
    m = MOUTH_ROW_ELEVATION
    top = np.concatenate(
        [
            np.linspace(1.45, 0.55, 9, endpoint=False),
            np.linspace(0.55, m + _LIP_BAND, 30, endpoint=False),
        ]
    )
    bottom = np.concatenate(
        [np.linspace(m - _LIP_BAND, -1.05, 13, endpoint=False)[1:], np.linspace(-1.05, -1.45, 7)]
    )
    up_h, low_h = lip_heights(0.095 * np.sin(theta))
    du, dl = up_h / _ROW_SCALE, low_h / _ROW_SCALE
    band = 2 * LIP_ROWS
    j = np.arange(band, 0, -1)[:, None]  # rows above the mouth row, far to near
    above = np.where(
        j <= LIP_ROWS, j / LIP_ROWS * du, du + (j - LIP_ROWS) / LIP_ROWS * (_LIP_BAND - du)
    )
    below = np.where(
        j[::-1] <= LIP_ROWS,
        j[::-1] / LIP_ROWS * dl,
        dl + (j[::-1] - LIP_ROWS) / LIP_ROWS * (_LIP_BAND - dl),
    )
    rows = [np.broadcast_to(top[:, None], (len(top), len(theta))), m + above, np.full((1, len(theta)), m), m - below,
            np.broadcast_to(bottom[:, None], (len(bottom), len(theta)))]  # fmt: skip
    phi = np.concatenate(rows)
    return theta, phi, len(top) + band


@dataclass
class Canonical:
    """The mean head before any identity warp, plus what the warps and keys need."""

    vertices: np.ndarray  # (V, 3) float64
    polygon_vertices: np.ndarray
    polygon_sizes: np.ndarray
    polygon_materials: np.ndarray
    parts: np.ndarray
    side: np.ndarray  # (V,) +1 above the lip cut, -1 below, 0 on the merged line
    landmarks: np.ndarray
    eye_centres: np.ndarray  # (2, 3): right (x<0), left (x>0)
    lid_coords: np.ndarray  # (V, 3) per lid vertex: column index, row fraction, 0; else 0
    mouth_corners: np.ndarray  # (2,) vertex indices: right, left
    z_mouth: float
    y_mouth: float


class _MeshBuilder:
    """Collects parts: points with a part label, lip side and lid grid coordinates."""

    def __init__(self) -> None:
        self.points: list[np.ndarray] = []
        self.parts: list[np.ndarray] = []
        self.sides: list[np.ndarray] = []
        self.lid_coords: list[np.ndarray] = []
        self.polys: list[tuple[int, ...]] = []
        self.mats: list[int] = []
        self.count = 0

    def add_points(
        self,
        pts: np.ndarray,
        part: int,
        side: int | np.ndarray = 0,
        lid_coords: np.ndarray | None = None,
    ) -> int:
        """Append points (..., 3); returns the index of the first one."""
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        start = self.count
        self.points.append(pts)
        self.parts.append(np.full(len(pts), part, dtype=np.int8))
        self.sides.append(np.broadcast_to(np.asarray(side, dtype=np.int8), (len(pts),)).copy())
        self.lid_coords.append(np.zeros((len(pts), 3)) if lid_coords is None else lid_coords)
        self.count += len(pts)
        return start

    def add_poly(self, idx: list[int] | tuple[int, ...], mat: int) -> None:
        unique: list[int] = []
        for i in idx:
            if i not in unique:
                unique.append(int(i))
        if len(unique) >= 3:
            self.polys.append(tuple(unique))
            self.mats.append(mat)

    def add_grid(
        self,
        start: int,
        rows: int,
        cols: int,
        mats: np.ndarray,
        wrap: bool = False,
        flip: bool = False,
    ) -> None:
        """Quads over a row-major (rows, cols) block; ``mats`` (rows-1, cols-1 or cols)."""
        ncell = cols if wrap else cols - 1
        for r in range(rows - 1):
            for c in range(ncell):
                c1 = (c + 1) % cols
                quad = [
                    start + r * cols + c,
                    start + (r + 1) * cols + c,
                    start + (r + 1) * cols + c1,
                    start + r * cols + c1,
                ]
                self.add_poly(quad[::-1] if flip else quad, int(mats[r, c]))


def _sphere_rows(
    center: np.ndarray, axes: np.ndarray, polar: np.ndarray, cols: int, forward: np.ndarray
) -> np.ndarray:
    """Points (rows, cols, 3) of an ellipsoid in rings at ``polar`` angles from ``forward``."""
    forward = forward / np.linalg.norm(forward)
    up = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(up, forward)
    u /= np.linalg.norm(u)
    w = np.cross(forward, u)
    az = np.linspace(0.0, 2 * np.pi, cols, endpoint=False)
    d = np.cos(polar)[:, None, None] * forward + np.sin(polar)[:, None, None] * (
        np.cos(az)[None, :, None] * u + np.sin(az)[None, :, None] * w
    )
    return center + d * axes


def lid_edges(columns: np.ndarray, outer_sign: float) -> tuple[np.ndarray, np.ndarray]:
    """Neutral upper and lower lid-edge elevations (rad) at lid azimuths ``columns``."""
    k = np.clip(1.0 - (columns / LID_HALF_WIDTH) ** 2, 0.0, 1.0) ** 0.7
    tilt = 0.06 * outer_sign * columns
    upper = LID_UPPER_OPEN * k - LID_OVERLAP + tilt
    lower = -LID_LOWER_OPEN * k + LID_OVERLAP + tilt
    return upper, lower


LID_TOP = 1.25  # rad, where the upper lid shell ends (hidden under the skin)
LID_BOTTOM = -1.2
LID_ROWS = 9


def lid_points(
    centre: np.ndarray, radius: float, columns: np.ndarray, edge: np.ndarray, upper: bool
) -> np.ndarray:
    """Lid shell points (LID_ROWS, C, 3): rows from the edge (row 0) to the hidden far end."""
    far = LID_TOP if upper else LID_BOTTOM
    t = (np.arange(LID_ROWS) / (LID_ROWS - 1)) ** 1.4
    elev = edge[None, :] + (far - edge[None, :]) * t[:, None]
    az = np.broadcast_to(columns[None, :], elev.shape)
    return centre + radius * _direction(az, elev)


@dataclass
class _Skin:
    points: np.ndarray  # (R + 3, C, 3) grid rows incl. the split mouth rows
    ids: np.ndarray  # (R + 3, C) vertex id of each grid point (merged copies share one)
    cut_rows: tuple[int, int, int, int]  # U0 outer upper, U1 inner upper, L1, L0
    corner_cols: tuple[int, int]  # mouth corner columns: right (x<0), left
    z_mouth: float
    y_mouth: float


def _add_skin(b: _MeshBuilder) -> _Skin:
    """The skin grid with the lip cut (no polygons yet; see :func:`_add_skin_polygons`)."""
    theta, phi, mouth_row = _grid_angles()
    ncol, nrow = len(theta), phi.shape[0]
    z_mouth = float(_skin_points(np.array([0.0]), np.array([MOUTH_ROW_ELEVATION]), -0.06)[0, 2])
    grid = _skin_points(np.broadcast_to(theta, phi.shape), phi, z_mouth)  # (nrow, ncol, 3)

    # The mouth row is split into an outer and an inner row for each lip; outside the
    # mouth span (and at the corners) all four copies are one vertex.
    span = (np.abs(grid[mouth_row, :, 0]) < MOUTH_HALF_WIDTH) & (grid[mouth_row, :, 1] < 0)
    span_cols = np.nonzero(span)[0]
    c_right, c_left = int(span_cols.min()), int(span_cols.max())
    inside = np.zeros(ncol, dtype=bool)
    inside[c_right + 1 : c_left] = True
    line = grid[mouth_row]
    inner = line + np.array([0.0, INNER_LIP_DEPTH, 0.0])
    points = np.concatenate(
        [grid[:mouth_row], np.stack([line, inner, inner, line]), grid[mouth_row + 1 :]]
    )
    side = np.concatenate([np.ones(mouth_row + 2), -np.ones(nrow + 1 - mouth_row)])
    side = np.repeat(side[:, None], ncol, axis=1).astype(np.int8)
    u0, u1, l1, l0 = mouth_row, mouth_row + 1, mouth_row + 2, mouth_row + 3
    keep = np.ones(points.shape[:2], dtype=bool)
    keep[[u1, l1, l0]] &= inside
    side[u0, ~inside] = 0
    start = b.add_points(points[keep], SKIN, side[keep])
    ids = np.full(points.shape[:2], -1, dtype=np.int64)
    ids[keep] = start + np.arange(int(keep.sum()))
    for r in (u1, l1, l0):
        ids[r, ~inside] = ids[u0, ~inside]
    return _Skin(
        points, ids, (u0, u1, l1, l0), (c_right, c_left), z_mouth, float(line[ncol // 2, 1])
    )


def _eye_centres(skin: _Skin) -> np.ndarray:
    """(2, 3) eyeball centres, right (x<0) then left: a third of a radius behind the socket skin."""
    pts = skin.points[: skin.cut_rows[0]].reshape(-1, 3)
    centres = []
    for sx in (-1.0, 1.0):
        d2 = (pts[:, 0] - sx * EYE_X) ** 2 + (pts[:, 2] - EYE_Z) ** 2 + 1e3 * (pts[:, 1] > 0)
        centres.append([sx * EYE_X, pts[np.argmin(d2), 1] + 0.32 * EYE_RADIUS, EYE_Z])
    return np.array(centres)


def _add_skin_polygons(b: _MeshBuilder, skin: _Skin, eye_centres: np.ndarray) -> None:
    """Skin quads with lip and nostril materials; no cells in the mouth gap or eye holes."""
    pts, ids = skin.points, skin.ids
    u0, u1, l1, l0 = skin.cut_rows
    nr, ncol = ids.shape
    cell_mat = np.full((nr - 1, ncol), M_SKIN, dtype=np.int64)
    cell_keep = np.ones((nr - 1, ncol), dtype=bool)
    cell_keep[u1, :] = False  # the cells between U1 and L1 are the mouth gap
    nxt = np.roll(pts, -1, axis=1)
    centres = 0.25 * (pts[:-1] + pts[1:] + nxt[:-1] + nxt[1:])
    cx, cy, cz = centres[..., 0], centres[..., 1], centres[..., 2]
    in_span = np.abs(cx) < MOUTH_HALF_WIDTH
    cell_mat[u0 - LIP_ROWS : u0][:, in_span[u0]] = M_LIPS
    cell_mat[l0 : l0 + LIP_ROWS][:, in_span[l0]] = M_LIPS
    cell_mat[[u0, l1], :] = M_LIPS  # the inner lip surfaces
    normal = np.cross(nxt[1:] - pts[:-1], pts[1:] - nxt[:-1])
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    ala = ((np.abs(cx) - 0.0075) / 0.0052) ** 2 + ((cz - NOSE_TIP_Z + 0.0068) / 0.0032) ** 2
    cell_mat[(ala < 1.0) & (cy < 0) & (np.abs(normal[..., 2]) > 0.55)] = M_NOSTRIL
    for centre in eye_centres:
        d = np.linalg.norm(pts - centre, axis=-1)
        d_next = np.roll(d, -1, axis=1)
        corners = np.stack([d[:-1], d[1:], d_next[:-1], d_next[1:]])
        cell_keep &= ~(corners.max(axis=0) < 1.09 * EYE_RADIUS)
    for r, c in zip(*np.nonzero(cell_keep), strict=True):
        c1 = (c + 1) % ncol
        b.add_poly([ids[r, c], ids[r + 1, c], ids[r + 1, c1], ids[r, c1]], int(cell_mat[r, c]))
    top = b.add_points(_skin_points(np.array([0.0]), np.array([np.pi / 2]), skin.z_mouth), SKIN, 1)
    bottom = b.add_points(
        _skin_points(np.array([0.0]), np.array([-np.pi / 2]), skin.z_mouth), SKIN, -1
    )
    for c in range(ncol):
        c1 = (c + 1) % ncol
        b.add_poly([top, ids[0, c1], ids[0, c]], M_SKIN)
        b.add_poly([bottom, ids[nr - 1, c], ids[nr - 1, c1]], M_SKIN)


def _add_neck(b: _MeshBuilder) -> None:
    """A tube whose top is hidden inside the head."""
    z = np.linspace(-0.05, -0.235, 9)
    cols = 32
    az = np.linspace(0.0, 2 * np.pi, cols, endpoint=False)
    radius = (0.05 + 0.006 * smoothstep(-0.17, -0.235, z))[:, None]
    pts = np.stack(
        [
            radius * np.sin(az),
            0.026 - radius * np.cos(az),
            np.broadcast_to(z[:, None], (len(z), cols)),
        ],
        axis=-1,
    )
    start = b.add_points(pts, NECK, -1)
    b.add_grid(start, len(z), cols, np.full((len(z) - 1, cols), M_SKIN), wrap=True)


def _add_cap(
    b: _MeshBuilder,
    part: int,
    mat: int,
    centre,
    axes,
    polar,
    cols: int,
    forward,
    side=0,
    flip=False,
) -> None:
    """An ellipsoid patch: a pole vertex and rings at ``polar`` angles from ``forward``."""
    rings = _sphere_rows(
        np.asarray(centre, float), np.asarray(axes, float), polar, cols, np.asarray(forward, float)
    )
    side_ring = side(rings[1:]) if callable(side) else side
    s0 = b.add_points(rings[0, :1], part, side(rings[:1, :1]) if callable(side) else side)
    s1 = b.add_points(rings[1:], part, side_ring)
    for c in range(cols):
        fan = [s0, s1 + c, s1 + (c + 1) % cols]
        b.add_poly(fan[::-1] if flip else fan, mat)
    b.add_grid(s1, len(polar) - 1, cols, np.full((len(polar) - 2, cols), mat), wrap=True, flip=flip)


def _add_eyes(b: _MeshBuilder, eye_centres: np.ndarray) -> None:
    """Eyeballs: pole forward, pupil / iris / sclera rings."""
    polar = np.array(
        [0.0, 0.12, 0.17, 0.22, 0.36, 0.47, 0.52, 0.75, 1.1, 1.5, 1.9, 2.3, 2.75, np.pi]
    )
    cols = 24
    ring_mat = [M_PUPIL, M_PUPIL, M_IRIS, M_IRIS, M_IRIS, M_IRIS] + [M_SCLERA] * 7
    forward = np.array([0.0, -1.0, 0.0])
    for part, centre in ((EYE_R, eye_centres[0]), (EYE_L, eye_centres[1])):
        rings = _sphere_rows(centre, np.full(3, EYE_RADIUS), polar, cols, forward)
        s0 = b.add_points(rings[0, :1], part)  # the poles keep one vertex each
        s1 = b.add_points(rings[1:-1], part)
        s2 = b.add_points(rings[-1, :1], part)
        last = s1 + (len(polar) - 3) * cols
        for c in range(cols):
            c1 = (c + 1) % cols
            b.add_poly([s0, s1 + c, s1 + c1], M_PUPIL)
            b.add_poly([s2, last + c1, last + c], M_SCLERA)
        mats = np.repeat(np.array(ring_mat[1:])[:, None], cols, axis=1)
        b.add_grid(s1, len(polar) - 2, cols, mats, wrap=True)


def lid_columns() -> np.ndarray:
    """(LID_COLUMNS,) lid azimuths in rad, LID_HALF_WIDTH / 6 apart, centred on 0."""
    return np.arange(-(LID_COLUMNS // 2), LID_COLUMNS // 2 + 1) * (LID_HALF_WIDTH / 6.0)


def _add_lids(b: _MeshBuilder, eye_centres: np.ndarray) -> dict[tuple[int, bool], int]:
    """Upper and lower lid shells of both eyes; returns {(eye, upper): first vertex}."""
    columns = lid_columns()
    rr, cc = np.meshgrid(np.arange(LID_ROWS), np.arange(LID_COLUMNS), indexing="ij")
    coords = np.stack([cc.ravel(), rr.ravel(), np.zeros(rr.size)], axis=1).astype(np.float64)
    starts = {}
    for eye, outer, parts in ((0, -1.0, (LID_UR, LID_LR)), (1, 1.0, (LID_UL, LID_LL))):
        edges = lid_edges(columns, outer)
        for upper, part, radius, edge in (
            (True, parts[0], LID_RADIUS_UPPER, edges[0]),
            (False, parts[1], LID_RADIUS_LOWER, edges[1]),
        ):
            pts = lid_points(eye_centres[eye], radius * EYE_RADIUS, columns, edge, upper)
            start = b.add_points(pts, part, 0, coords)
            starts[(eye, upper)] = start
            mats = np.full((LID_ROWS - 1, LID_COLUMNS - 1), M_SKIN)
            if upper:
                mats[0, :] = M_LASH
            b.add_grid(start, LID_ROWS, LID_COLUMNS, mats, flip=upper)
    return starts


BROW_COLUMNS = 13


def _add_brows(b: _MeshBuilder, z_mouth: float) -> list[int]:
    """Brow strips (3 rows) just in front of the skin; returns each strip's first vertex."""
    starts = []
    t = np.linspace(0.0, 1.0, BROW_COLUMNS)
    z_mid = BROW_Z + 0.0045 * np.sin(np.pi * (0.15 + 0.85 * t)) - 0.003 * t
    half = 0.0042 * (1.0 - 0.55 * t) + 0.0008
    for sx in (-1.0, 1.0):
        x = sx * (0.013 + 0.047 * t)
        rows = [
            _skin_at(x, z_mid + v * half, z_mouth, offset=0.0012 + 0.0008 * (v == 0.0))
            for v in (-1.0, 0.0, 1.0)
        ]
        start = b.add_points(np.stack(rows), BROW, 1)
        starts.append(start)
        b.add_grid(start, 3, BROW_COLUMNS, np.full((2, BROW_COLUMNS - 1), M_BROW), flip=sx > 0)
    return starts


def _add_mouth_interior(b: _MeshBuilder, z_mouth: float, y_mouth: float) -> None:
    """Teeth rows along the dental arch, the dark cavity behind them and the tongue."""
    cols = 25
    t = np.linspace(-1.0, 1.0, cols)
    x = 0.0195 * t
    gap = (np.arange(cols) % 2 == 0).astype(float)  # a slight groove between teeth
    for part, sign in ((TEETH_UP, 1.0), (TEETH_LO, -1.0)):
        y = y_mouth + INNER_LIP_DEPTH + 0.0025 + (0.0015 if sign < 0 else 0.0) + 0.015 * t**2
        edge = z_mouth + sign * (0.0007 + 0.0006 * gap)
        root = np.full(cols, z_mouth + (0.0095 if sign > 0 else -0.008))
        section = [
            (y + 0.0006 * gap, root),
            (y + 0.0006 * gap, 0.5 * (edge + root)),
            (y + 0.0006 * gap, edge),
            (y + 0.0045, edge),
            (y + 0.0045, root),
        ]
        pts = np.stack([np.stack([x, yy, zz], axis=1) for yy, zz in section])
        start = b.add_points(pts, part, int(sign))
        b.add_grid(
            start, len(section), cols, np.full((len(section) - 1, cols - 1), M_TEETH), flip=sign < 0
        )
    _add_cap(
        b, CAVITY, M_MOUTH, [0.0, y_mouth + 0.019, z_mouth], [0.025, 0.030, 0.0125],
        np.linspace(0.0, np.pi / 2, 8), 24, [0.0, 1.0, 0.0],
        side=lambda p: np.where(p[..., 2] < z_mouth, -1, 1).ravel(), flip=True,
    )  # fmt: skip
    _add_cap(
        b, TONGUE, M_TONGUE, [0.0, y_mouth + 0.024, z_mouth - 0.008], [0.015, 0.017, 0.005],
        np.linspace(0.0, np.pi / 2, 6), 16, [0.0, 0.0, 1.0], side=-1, flip=True,
    )  # fmt: skip


@functools.lru_cache(maxsize=1)
def canonical() -> Canonical:
    """Build (once) the mean head: all parts, materials, landmarks; unused vertices dropped."""
    b = _MeshBuilder()
    skin = _add_skin(b)
    eye_centres = _eye_centres(skin)
    _add_skin_polygons(b, skin, eye_centres)
    _add_neck(b)
    _add_eyes(b, eye_centres)
    lid_starts = _add_lids(b, eye_centres)
    brow_starts = _add_brows(b, skin.z_mouth)
    _add_mouth_interior(b, skin.z_mouth, skin.y_mouth)

    vertices = np.concatenate(b.points)
    sizes = np.array([len(p) for p in b.polys], dtype=np.int32)
    flat = np.array([i for p in b.polys for i in p], dtype=np.int64)
    used = np.zeros(len(vertices), dtype=bool)
    used[flat] = True  # the eye holes leave some skin vertices unused
    remap = np.cumsum(used) - 1
    landmarks = _pick_landmarks(skin, lid_starts, brow_starts)
    if not used[landmarks].all():
        raise AssertionError("a landmark vertex was dropped with the eye holes")
    u0 = skin.cut_rows[0]
    corners = skin.ids[u0, list(skin.corner_cols)]
    return Canonical(
        vertices=vertices[used],
        polygon_vertices=remap[flat].astype(np.int32),
        polygon_sizes=sizes,
        polygon_materials=np.array(b.mats, dtype=np.int32),
        parts=np.concatenate(b.parts)[used],
        side=np.concatenate(b.sides)[used],
        landmarks=remap[landmarks].astype(np.int32),
        eye_centres=eye_centres,
        lid_coords=np.concatenate(b.lid_coords)[used],
        mouth_corners=remap[corners].astype(np.int32),
        z_mouth=skin.z_mouth,
        y_mouth=skin.y_mouth,
    )


def _skin_at(x: np.ndarray, z: np.ndarray, z_mouth: float, offset: float = 0.0) -> np.ndarray:
    """Skin points (N, 3) in front of the face at face-plane ``x, z`` (+ ``offset`` forward)."""
    x = np.asarray(x, dtype=np.float64)
    z = np.broadcast_to(np.asarray(z, dtype=np.float64), x.shape)
    theta = np.arcsin(np.clip(x / 0.08, -1, 1))
    phi = np.arcsin(np.clip(z / 0.1, -1, 1))
    for _ in range(12):
        p = _skin_points(theta, phi, z_mouth)
        r_xy = np.hypot(p[..., 0], p[..., 1])
        theta = theta + (x - p[..., 0]) / np.maximum(r_xy, 0.02)
        phi = phi + (z - p[..., 2]) / np.maximum(np.linalg.norm(p, axis=-1), 0.02)
    p = _skin_points(theta, phi, z_mouth)
    p[..., 1] -= offset
    return p


def _pick_landmarks(
    skin: _Skin, lid_starts: dict[tuple[int, bool], int], brow_starts: list[int]
) -> np.ndarray:
    """The 68 iBUG landmark vertex ids (before compaction) on the canonical head."""
    all_pts, row_ids = skin.points, skin.ids
    u0, u1, l1, l0 = skin.cut_rows
    c_right, c_left = skin.corner_cols
    brow_cols = BROW_COLUMNS
    lm = np.full(LANDMARK_COUNT, -1, dtype=np.int64)

    def nearest_skin(x: float, z: float, rows: range) -> int:
        block = all_pts[rows.start : rows.stop]
        d2 = (block[..., 0] - x) ** 2 + (block[..., 2] - z) ** 2 + 1e3 * (block[..., 1] > -0.02)
        r, c = np.unravel_index(np.argmin(d2), d2.shape)
        return int(row_ids[rows.start + r, c])

    above = range(0, u0)
    # Jaw line 0-16: the frontal silhouette of the face (in front of the ears), from the
    # subject's right (x<0) at eye-corner height round the chin to the left.
    pts = all_pts.reshape(-1, 3)
    ids = row_ids.reshape(-1)
    face = pts[:, 1] < -0.045
    ang = np.arctan2(pts[:, 2] - EYE_Z, pts[:, 0])
    reach = np.hypot(pts[:, 0], pts[:, 2] - EYE_Z)
    for k in range(17):
        psi = -np.pi + 0.1 + (np.pi - 0.2) * k / 16  # -pi: toward -X; -pi/2: straight down
        near = face & (np.abs(np.angle(np.exp(1j * (ang - psi)))) < 0.05)
        lm[k] = ids[np.nonzero(near)[0][np.argmax(reach[near])]]
    # Brows 17-21 (subject's right, outer to inner) and 22-26 (left, inner to outer).
    picks = [0, 3, 6, 9, 12]
    for j, col in enumerate(picks[::-1]):
        lm[17 + j] = brow_starts[0] + brow_cols + col
    for j, col in enumerate(picks):
        lm[22 + j] = brow_starts[1] + brow_cols + col
    # Nose 27-35.
    for j, z in enumerate(np.linspace(EYE_Z + 0.002, NOSE_TIP_Z + 0.001, 4)):
        lm[27 + j] = nearest_skin(0.0, z, above)
    for j, x in enumerate((-0.0125, -0.0065, 0.0, 0.0065, 0.0125)):
        z = NOSE_TIP_Z - 0.0085 + (0.002 if abs(x) > 0.01 else 0.0)
        lm[31 + j] = nearest_skin(x, z, above)
    # Eyes 36-47: corner(-X), two upper, corner(+X), two lower; on the lid edges.
    centre_col = LID_COLUMNS // 2
    order_up = [-6, -2, 2, 6]
    order_low = [2, -2]
    for e, base in ((0, 36), (1, 42)):
        s_up, s_low = lid_starts[(e, True)], lid_starts[(e, False)]
        up = [s_up + centre_col + o for o in order_up]
        lm[base : base + 4] = up
        lm[base + 4 : base + 6] = [s_low + centre_col + o for o in order_low]
    # Lips: outer 48-59, inner 60-67.
    xs = (-0.66, -0.33, 0.0, 0.33, 0.66)
    lm[48] = row_ids[u0, c_right]
    lm[54] = row_ids[u0, c_left]
    cols = np.arange(all_pts.shape[1])
    xs_line = all_pts[u0, :, 0]

    def col_at(x: float) -> int:
        inside = (cols > c_right) & (cols < c_left)
        return int(cols[inside][np.argmin(np.abs(xs_line[inside] - x))])

    for j, f in enumerate(xs):
        lm[49 + j] = row_ids[u0 - LIP_ROWS, col_at(f * MOUTH_HALF_WIDTH)]
        lm[55 + j] = row_ids[l0 + LIP_ROWS, col_at(-f * MOUTH_HALF_WIDTH)]
    lm[60] = row_ids[u1, c_right + 1]
    lm[64] = row_ids[u1, c_left - 1]
    for j, f in enumerate((-0.5, 0.0, 0.5)):
        lm[61 + j] = row_ids[u1, col_at(f * MOUTH_HALF_WIDTH)]
        lm[65 + j] = row_ids[l1, col_at(-f * MOUTH_HALF_WIDTH)]
    return lm
