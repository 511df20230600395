"""A procedural blendshape head built from code alone (the embedded sample rig).

Conventions: metres, +Z up, the face looks toward -Y (Blender's front view), +X is the
subject's left (Blender's ``.L`` side), the head centre (about ear height) is the origin;
the head is about 0.22 tall from chin to crown. Colours are linear RGB in [0, 1].

The canonical mesh (:mod:`.sample_head_mesh`) is built once; every identity is a smooth
warp of it (eyes and lids move rigidly), so all identities share one topology, one set
of landmark vertices and the same shape keys (:mod:`.sample_head_keys`). This module
holds the identity parameters, the warp, the colours and :func:`build_head`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from .keys import KEY_NAMES, shape_key_deltas
from .mesh import (
    BROW,
    BROW_Z,
    CAVITY,
    EYE_L,
    EYE_R,
    EYE_RADIUS,
    LID_LL,
    LID_LR,
    LID_UL,
    LID_UR,
    M_BROW,
    M_IRIS,
    M_LASH,
    M_LIPS,
    M_MOUTH,
    M_NOSTRIL,
    M_PUPIL,
    M_SCLERA,
    M_SKIN,
    M_TEETH,
    M_TONGUE,
    MATERIAL_NAMES,
    NECK,
    NOSE_TIP_Z,
    PART_NAMES,
    SKIN,
    TEETH_LO,
    TEETH_UP,
    TONGUE,
    Canonical,
    canonical,
    gauss,
    smoothstep,
)

__all__ = [
    "KEY_NAMES", "PART_NAMES", "MATERIAL_NAMES", "EYE_RADIUS", "HeadGeometry", "IdentityParams",
    "build_head", "identity_params", "random_identity_params", "srgb_to_linear", "canonical",
    "SKIN", "BROW", "EYE_R", "EYE_L", "LID_UR", "LID_LR", "LID_UL", "LID_LL", "TEETH_UP",
    "TEETH_LO", "CAVITY", "TONGUE", "NECK", "M_SKIN", "M_LIPS", "M_BROW", "M_SCLERA", "M_IRIS",
    "M_PUPIL", "M_LASH", "M_MOUTH", "M_TEETH", "M_TONGUE", "M_NOSTRIL",
]  # fmt: skip

_TONE_PALETTE_SRGB = np.array(
    [
        [0.96, 0.80, 0.70],
        [0.86, 0.64, 0.52],
        [0.72, 0.50, 0.36],
        [0.55, 0.36, 0.24],
        [0.36, 0.23, 0.15],
        [0.24, 0.15, 0.10],
    ]
)
_IRIS_SRGB = np.array(
    [
        [0.30, 0.18, 0.09],
        [0.18, 0.10, 0.05],
        [0.25, 0.42, 0.60],
        [0.33, 0.45, 0.26],
        [0.45, 0.33, 0.16],
    ]
)


def srgb_to_linear(rgb: np.ndarray) -> np.ndarray:
    """sRGB-encoded colours -> linear RGB (what Blender's base colour expects)."""
    rgb = np.asarray(rgb, dtype=np.float64)
    return np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)


@dataclass
class IdentityParams:
    """Shape and colour of one identity; 0.0 everywhere is the mean face.

    Shape fields are unitless in about [-1, 1]; ``skin_tone`` and ``hair_tone`` run from
    0 (light) to 1 (dark); ``iris`` indexes a small palette of eye colours.
    """

    skin_tone: float = 0.35
    hair_tone: float = 0.7
    iris: int = 0
    head_width: float = 0.0
    head_height: float = 0.0
    jaw_width: float = 0.0
    chin_length: float = 0.0
    nose_length: float = 0.0
    nose_width: float = 0.0
    nose_projection: float = 0.0
    eye_size: float = 0.0
    eye_spacing: float = 0.0
    lip_fullness: float = 0.0
    mouth_width: float = 0.0
    brow_height: float = 0.0
    cheekbones: float = 0.0

    def as_dict(self) -> dict:
        """Plain dict (for custom properties and manifests)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


_SHAPE_FIELDS = (
    "head_width", "head_height", "jaw_width", "chin_length", "nose_length", "nose_width",
    "nose_projection", "eye_size", "eye_spacing", "lip_fullness", "mouth_width", "brow_height",
    "cheekbones",
)  # fmt: skip


def random_identity_params(
    rng: np.random.Generator, skin_tone: float | None = None
) -> IdentityParams:
    """A random identity: shape fields uniform in [-1, 1], random tone and eye colour."""
    values = {name: float(rng.uniform(-1.0, 1.0)) for name in _SHAPE_FIELDS}
    tone = float(rng.uniform(0.0, 1.0)) if skin_tone is None else float(skin_tone)
    hair = float(np.clip(0.45 + 0.55 * tone + rng.uniform(-0.35, 0.25), 0.0, 1.0))
    iris = int(rng.integers(0, len(_IRIS_SRGB))) if tone < 0.5 else int(rng.integers(0, 2))
    return IdentityParams(skin_tone=tone, hair_tone=hair, iris=iris, **values)


def identity_params(n: int, seed: int = 0) -> list[IdentityParams]:
    """``n`` identities: 0 is the mean face, the rest random with tones spread light->dark."""
    if n < 1:
        raise ValueError(f"need at least one identity, got {n}")
    rng = np.random.default_rng(seed)
    tones = (np.arange(n - 1) + rng.uniform(0.1, 0.9, size=n - 1)) / max(n - 1, 1)
    rng.shuffle(tones)
    return [IdentityParams()] + [random_identity_params(rng, t) for t in tones]


@dataclass
class HeadGeometry:
    """One identity of the sample head, ready for ``Mesh.from_pydata`` or foreach_set.

    ``vertices`` (V, 3) float32 metres; polygon ``p`` uses
    ``polygon_vertices[polygon_starts[p] : polygon_starts[p] + polygon_sizes[p]]``;
    ``polygon_materials`` (P,) int32 index into ``material_names``; ``material_colors``
    (M, 3) float32 linear RGB; ``key_deltas`` (K, V, 3) float32 with ``key_names``;
    ``landmarks`` (68,) int32 vertex indices in iBUG-68 order; ``parts`` (V,) int8 labels
    (``PART_NAMES``); ``eye_centres`` (2, 3) eyeball centres, subject's right then left.
    """

    vertices: np.ndarray
    polygon_vertices: np.ndarray
    polygon_sizes: np.ndarray
    polygon_materials: np.ndarray
    material_names: tuple[str, ...]
    material_colors: np.ndarray
    key_names: tuple[str, ...]
    key_deltas: np.ndarray
    landmarks: np.ndarray
    parts: np.ndarray
    eye_centres: np.ndarray
    params: IdentityParams = field(default_factory=IdentityParams)

    @property
    def polygon_starts(self) -> np.ndarray:
        """(P,) int32 offset of each polygon in ``polygon_vertices``."""
        return (np.cumsum(self.polygon_sizes) - self.polygon_sizes).astype(np.int32)

    def polygons(self) -> list[tuple[int, ...]]:
        """Polygons as index tuples (for ``from_pydata``)."""
        starts = self.polygon_starts
        flat = self.polygon_vertices.tolist()
        return [
            tuple(flat[s : s + n])
            for s, n in zip(starts.tolist(), self.polygon_sizes.tolist(), strict=True)
        ]

    def posed(self, weights: dict[str, float] | np.ndarray) -> np.ndarray:
        """Vertices (V, 3) with shape keys applied; ``weights`` by name or (K,) in key order."""
        if isinstance(weights, dict):
            unknown = sorted(set(weights) - set(self.key_names))
            if unknown:
                raise KeyError(f"unknown shape keys: {', '.join(unknown)}")
            w = np.array([weights.get(n, 0.0) for n in self.key_names], dtype=np.float32)
        else:
            w = np.asarray(weights, dtype=np.float32)
            if w.shape != (len(self.key_names),):
                raise ValueError(f"weights must have shape ({len(self.key_names)},), got {w.shape}")
        return self.vertices + np.tensordot(w, self.key_deltas, axes=1)


# ---------------------------------------------------------------------------------------
# identities


def _warp(p: np.ndarray, prm: IdentityParams, can: Canonical) -> np.ndarray:
    """Identity warp of canonical points (N, 3): smooth local edits, then global scale."""
    q = p.copy()
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    ax = np.abs(x)
    front = smoothstep(0.0, -0.06, y)
    zm = can.z_mouth
    # Mouth width and lip fullness.
    g_mouth = gauss((x / 0.032) ** 2 + ((z - zm) / 0.02) ** 2) * front
    q[:, 0] += 0.12 * prm.mouth_width * x * g_mouth
    g_lip = gauss((x / 0.03) ** 2 + ((z - zm) / 0.012) ** 2) * front
    q[:, 2] += 0.35 * prm.lip_fullness * (z - zm) * g_lip
    q[:, 1] -= 0.0018 * prm.lip_fullness * g_lip
    # Nose: length moves the tip down, width spreads the lower nose, projection pushes out.
    g_nose = gauss((x / 0.02) ** 2 + ((z - NOSE_TIP_Z) / 0.016) ** 2) * front
    g_tip = gauss((x / 0.016) ** 2 + ((z - NOSE_TIP_Z) / 0.01) ** 2) * front
    q[:, 2] -= 0.006 * prm.nose_length * g_nose
    q[:, 0] += 0.3 * prm.nose_width * x * g_tip
    q[:, 1] -= 0.006 * prm.nose_projection * g_tip
    # Eyes: spacing moves the whole eye region, size scales it about the eye centre.
    for centre in can.eye_centres:
        g_eye = gauss(((x - centre[0]) / 0.02) ** 2 + ((z - centre[2]) / 0.016) ** 2) * front
        q[:, 0] += np.sign(centre[0]) * 0.0035 * prm.eye_spacing * g_eye
        q += (0.09 * prm.eye_size * g_eye)[:, None] * (p - centre)
    # Brow height, cheekbones, chin and jaw.
    g_brow = gauss((ax / 0.05) ** 4 + ((z - BROW_Z) / 0.012) ** 2) * front
    q[:, 2] += 0.003 * prm.brow_height * g_brow
    g_cheek = gauss(((ax - 0.046) / 0.018) ** 2 + ((z + 0.02) / 0.016) ** 2)
    q[:, 1] -= 0.0035 * prm.cheekbones * g_cheek * front
    q[:, 0] += 0.004 * prm.cheekbones * np.sign(x) * g_cheek
    chin = smoothstep(zm, -0.115, z) * smoothstep(0.03, -0.03, y)
    q[:, 2] -= 0.011 * prm.chin_length * chin
    q[:, 0] *= 1.0 + 0.15 * prm.jaw_width * smoothstep(-0.02, -0.1, z)
    scale = np.array(
        [1.0 + 0.08 * prm.head_width, 1.0 + 0.03 * prm.head_width, 1.0 + 0.07 * prm.head_height]
    )
    return q * scale


def _eye_transform(prm: IdentityParams, can: Canonical) -> tuple[np.ndarray, float]:
    """Warped eye centres (2, 3) and the eyes' uniform scale for an identity."""
    centres = _warp(can.eye_centres, prm, can)
    scale = (1.0 + 0.09 * prm.eye_size) * (1.0 + 0.05 * prm.head_width + 0.035 * prm.head_height)
    return centres, float(scale)


def _colors(prm: IdentityParams) -> np.ndarray:
    tone = float(np.clip(prm.skin_tone, 0.0, 1.0)) * (len(_TONE_PALETTE_SRGB) - 1)
    i = min(int(tone), len(_TONE_PALETTE_SRGB) - 2)
    skin = _TONE_PALETTE_SRGB[i] * (1 - (tone - i)) + _TONE_PALETTE_SRGB[i + 1] * (tone - i)
    lips = skin * np.array([0.86, 0.58, 0.58])
    hair_t = float(np.clip(prm.hair_tone, 0.0, 1.0))
    brow = np.array([0.55, 0.42, 0.28]) * (1 - hair_t) + np.array([0.07, 0.05, 0.04]) * hair_t
    iris = _IRIS_SRGB[int(prm.iris) % len(_IRIS_SRGB)]
    srgb = {
        M_SKIN: skin, M_LIPS: lips, M_BROW: brow, M_SCLERA: np.array([0.93, 0.91, 0.88]),
        M_IRIS: iris, M_PUPIL: np.array([0.02, 0.02, 0.02]), M_LASH: np.array([0.06, 0.04, 0.035]),
        M_MOUTH: np.array([0.20, 0.04, 0.05]), M_TEETH: np.array([0.95, 0.93, 0.86]),
        M_TONGUE: np.array([0.72, 0.36, 0.36]), M_NOSTRIL: skin * 0.5,
    }  # fmt: skip
    return srgb_to_linear(np.stack([srgb[m] for m in range(len(MATERIAL_NAMES))])).astype(
        np.float32
    )


def build_head(params: IdentityParams | None = None) -> HeadGeometry:
    """Build one identity of the sample head with all its shape keys (see module doc)."""
    prm = params or IdentityParams()
    can = canonical()
    verts = _warp(can.vertices, prm, can)
    centres, scale = _eye_transform(prm, can)
    for e, (eye_part, lid_parts) in enumerate(
        ((EYE_R, (LID_UR, LID_LR)), (EYE_L, (LID_UL, LID_LL)))
    ):
        mask = np.isin(can.parts, (eye_part, *lid_parts))
        verts[mask] = centres[e] + scale * (can.vertices[mask] - can.eye_centres[e])
    names, deltas = shape_key_deltas(verts, can, centres, scale)
    return HeadGeometry(
        vertices=verts.astype(np.float32),
        polygon_vertices=can.polygon_vertices.copy(),
        polygon_sizes=can.polygon_sizes.copy(),
        polygon_materials=can.polygon_materials.copy(),
        material_names=MATERIAL_NAMES,
        material_colors=_colors(prm),
        key_names=tuple(names),
        key_deltas=deltas.astype(np.float32),
        landmarks=can.landmarks.copy(),
        parts=can.parts.copy(),
        eye_centres=centres.astype(np.float32),
        params=prm,
    )
