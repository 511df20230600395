"""Shape keys of the sample head: ARKit names with ``_L/_R``, each with its real meaning.

Every key is a displacement field (V, 3) in metres on one identity's neutral vertices.
Soft tissue (skin, brows, the hidden far ends of the lids) moves with smooth Gaussian
fields anchored on the identity's own features; the jaw is a rotation about a hinge
below the ears; eyeballs rotate about their centres; lids are regenerated with moved
edges so that they slide over the eyeball. Rotations become linear deltas (the key at
weight 1 is the rotated position), which is accurate enough at these angles.
``_L`` is the subject's left, +X.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import mesh as sh

KEY_NAMES: tuple[str, ...] = (
    "browDown_L", "browDown_R", "browInnerUp_L", "browInnerUp_R", "browOuterUp_L", "browOuterUp_R",
    "cheekPuff_L", "cheekPuff_R", "cheekSquint_L", "cheekSquint_R",
    "eyeBlink_L", "eyeBlink_R", "eyeLookDown_L", "eyeLookDown_R", "eyeLookIn_L", "eyeLookIn_R",
    "eyeLookOut_L", "eyeLookOut_R", "eyeLookUp_L", "eyeLookUp_R", "eyeSquint_L", "eyeSquint_R",
    "eyeWide_L", "eyeWide_R",
    "jawForward", "jawLeft", "jawOpen", "jawRight",
    "mouthClose", "mouthDimple_L", "mouthDimple_R", "mouthFrown_L", "mouthFrown_R", "mouthFunnel",
    "mouthLeft", "mouthLowerDown_L", "mouthLowerDown_R", "mouthPress_L", "mouthPress_R",
    "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower",
    "mouthShrugUpper", "mouthSmile_L", "mouthSmile_R", "mouthStretch_L", "mouthStretch_R",
    "mouthUpperUp_L", "mouthUpperUp_R", "noseSneer_L", "noseSneer_R",
)  # fmt: skip

JAW_OPEN_ANGLE = 0.28  # rad
EYE_LOOK_VERTICAL = 0.38  # rad
EYE_LOOK_HORIZONTAL = 0.5  # rad

_LID_PARTS = {  # part -> (eye index 0 = right, upper?)
    sh.LID_UR: (0, True),
    sh.LID_LR: (0, False),
    sh.LID_UL: (1, True),
    sh.LID_LL: (1, False),
}


class _Ctx:
    """Per-identity anchors and masks shared by the key fields."""

    def __init__(
        self, verts: np.ndarray, can: sh.Canonical, centres: np.ndarray, scale: float
    ) -> None:
        self.v = verts
        self.parts = can.parts
        self.side = can.side.astype(np.float64)
        self.can = can
        self.centres = centres
        self.scale = scale
        lm = verts[can.landmarks]
        self.lm = lm
        self.corner_r, self.corner_l = verts[can.mouth_corners[0]], verts[can.mouth_corners[1]]
        self.mouth_c = 0.5 * (self.corner_r + self.corner_l)
        self.half_width = 0.5 * (self.corner_l[0] - self.corner_r[0])
        self.z_m = float(self.mouth_c[2])
        self.pivot = np.array(sh.JAW_PIVOT, dtype=np.float64)  # hinge below the ears
        self.pivot[2] += self.z_m - can.z_mouth
        tissue = np.isin(self.parts, (sh.SKIN, sh.BROW)).astype(np.float64)
        lids = np.isin(self.parts, tuple(_LID_PARTS))
        rows = can.lid_coords[:, 1] / (sh.LID_ROWS - 1)
        tissue[lids] = sh.smoothstep(0.35, 1.0, rows[lids])
        self.tissue = tissue
        self.skin = (self.parts == sh.SKIN).astype(np.float64)
        x = verts[:, 0] - self.mouth_c[0]
        self.mx = x
        self.mz = verts[:, 2] - self.z_m
        self.lip_x = np.clip(1.0 - (x / self.half_width) ** 2, 0.0, 1.0) ** 0.6
        # The face in front of the cheeks (lip fields must not reach the inner mouth parts).
        self.front = sh.smoothstep(self.mouth_c[1] + 0.035, self.mouth_c[1] + 0.01, verts[:, 1])
        self.jaw = self._jaw_weights()

    def g(self, centre, sigma) -> np.ndarray:
        d = (self.v - np.asarray(centre)) / np.asarray(sigma)
        return sh.gauss(np.sum(d * d, axis=1))

    def field(self, centre, sigma, delta, weight=None) -> np.ndarray:
        w = self.g(centre, sigma) * self.tissue
        if weight is not None:
            w = w * weight
        return w[:, None] * np.asarray(delta, dtype=np.float64)

    def lips(self, reach: float = 0.011) -> np.ndarray:
        """Soft mask of the lips region, 1 on the lips, fading at the corners and away."""
        fade = sh.smoothstep(self.half_width + 0.009, self.half_width - 0.002, np.abs(self.mx))
        return fade * sh.gauss((self.mz / reach) ** 2) * self.front * self.tissue

    def _jaw_weights(self) -> np.ndarray:
        v = self.v
        lower = self.side < 0
        xi = np.abs(self.mx) / self.half_width
        depth = sh.smoothstep(0.0, 0.02, -self.mz)
        lip = np.where(lower & (xi < 1.0), np.clip(1.0 - xi**2, 0.0, 1.0), 0.0)
        lateral = np.where(
            xi <= 1.0, 1.0, 1.0 - sh.smoothstep(self.half_width, 0.072, np.abs(self.mx))
        )
        w = (lip + (1.0 - lip) * depth) * lateral
        w *= 1.0 - sh.smoothstep(-0.035, 0.025, v[:, 1])  # behind the jaw angle
        w *= sh.smoothstep(-0.17, -0.125, v[:, 2])  # the neck stays
        w = np.where(self.side > 0, 0.0, w) * self.skin
        w[np.isin(self.parts, (sh.TEETH_LO, sh.TONGUE))] = 1.0
        cav = self.parts == sh.CAVITY
        w[cav] = sh.smoothstep(0.004, -0.012, self.mz[cav])
        return w

    def side_weight(self, sign: float) -> np.ndarray:
        """1 on the subject's left (sign +1, +X) or right (sign -1), blending at the midline."""
        return sh.smoothstep(-0.004, 0.004, sign * self.v[:, 0])


def _jaw_rotation(ctx: _Ctx, angle: float) -> np.ndarray:
    rotated = sh.rotate(ctx.v, ctx.pivot, np.array([1.0, 0.0, 0.0]), angle)
    return ctx.jaw[:, None] * (rotated - ctx.v)


def _eye_rotation(ctx: _Ctx, eye: int, target: np.ndarray, angle: float) -> np.ndarray:
    part = sh.EYE_R if eye == 0 else sh.EYE_L
    mask = ctx.parts == part
    out = np.zeros_like(ctx.v)
    pts = ctx.v[mask]
    out[mask] = sh.rotate(pts, ctx.centres[eye], sh.turn_axis(target), angle) - pts
    return out


def _lid_move(
    ctx: _Ctx, eye: int, upper_fn: Callable | None, lower_fn: Callable | None
) -> np.ndarray:
    """Regenerate one eye's lids with new edges; ``*_fn(up, low, k) -> new edge`` (rad)."""
    columns = sh.lid_columns()
    outer = -1.0 if eye == 0 else 1.0
    up, low = sh.lid_edges(columns, outer)
    k = np.clip(1.0 - (columns / sh.LID_HALF_WIDTH) ** 2, 0.0, 1.0) ** 0.7
    out = np.zeros_like(ctx.v)
    for part, (e, upper) in _LID_PARTS.items():
        fn = upper_fn if upper else lower_fn
        if e != eye or fn is None:
            continue
        radius = (sh.LID_RADIUS_UPPER if upper else sh.LID_RADIUS_LOWER) * sh.EYE_RADIUS * ctx.scale
        old = sh.lid_points(ctx.centres[eye], radius, columns, up if upper else low, upper)
        new = sh.lid_points(ctx.centres[eye], radius, columns, fn(up, low, k), upper)
        mask = ctx.parts == part
        coords = ctx.can.lid_coords[mask].astype(int)
        out[mask] = (new - old)[coords[:, 1], coords[:, 0]]
    return out


def _close_line(up, low):
    return low + 0.3 * (up - low)


def _eye_keys(ctx: _Ctx, eye: int, sign: float) -> dict[str, np.ndarray]:
    """Eye keys for one eye (``sign`` +1 left, -1 right)."""
    c = ctx.centres[eye]
    r = sh.EYE_RADIUS * ctx.scale
    inward = np.array([-sign, 0.0, 0.0])
    keys = {
        "eyeBlink": _lid_move(
            ctx, eye,
            lambda up, low, k: np.minimum(up, _close_line(up, low) - 0.03),
            lambda up, low, k: np.maximum(low, _close_line(up, low) + 0.01),
        ),
        "eyeWide": _lid_move(ctx, eye, lambda up, low, k: up + 0.22 * k, lambda up, low, k: low - 0.05 * k),
        "eyeSquint": _lid_move(
            ctx, eye, lambda up, low, k: up - 0.06 * k, lambda up, low, k: low + 0.32 * (up - low) * k
        )
        + ctx.field(c + [0.0, 0.0, -1.6 * r], [1.4 * r, 0.03, 1.0 * r], [0.0, -0.0006, 0.0025]),
        "eyeLookUp": _eye_rotation(ctx, eye, np.array([0.0, 0.0, 1.0]), EYE_LOOK_VERTICAL)
        + _lid_move(ctx, eye, lambda up, low, k: up + 0.1 * k, lambda up, low, k: low + 0.05 * k),
        "eyeLookDown": _eye_rotation(ctx, eye, np.array([0.0, 0.0, -1.0]), EYE_LOOK_VERTICAL)
        + _lid_move(ctx, eye, lambda up, low, k: up - 0.22 * k, lambda up, low, k: low - 0.05 * k),
        "eyeLookIn": _eye_rotation(ctx, eye, inward, EYE_LOOK_HORIZONTAL),
        "eyeLookOut": _eye_rotation(ctx, eye, -inward, EYE_LOOK_HORIZONTAL),
    }  # fmt: skip
    return keys


def _side_keys(ctx: _Ctx, sign: float) -> dict[str, np.ndarray]:
    """Tissue keys for one side (``sign`` +1 left/+X, -1 right)."""
    lm = ctx.lm
    left = sign > 0
    inner, mid, outer = (lm[22], lm[24], lm[26]) if left else (lm[21], lm[19], lm[17])
    ala = lm[35] if left else lm[31]
    corner = ctx.corner_l if left else ctx.corner_r
    eye = ctx.centres[1 if left else 0]
    sw = ctx.side_weight(sign)
    lower = (ctx.side < 0).astype(np.float64)
    upper = (ctx.side > 0).astype(np.float64)
    s = sign
    lips = ctx.lips()
    half = np.clip(sw, 0.0, 1.0)
    cheek_bulge = ctx.field(
        corner + [s * 0.012, -0.004, 0.014], [0.013, 0.03, 0.012], [s * 0.001, -0.0025, 0.003]
    )
    keys = {
        "browDown": ctx.field(mid, [0.025, 0.03, 0.013], [-s * 0.0025, -0.001, -0.0065], sw),
        "browInnerUp": ctx.field(
            inner + [-s * 0.003, 0, 0], [0.011, 0.03, 0.012], [0.0, -0.0005, 0.0075], sw
        ),
        "browOuterUp": ctx.field(
            outer + [-s * 0.004, 0, 0], [0.013, 0.03, 0.013], [0.0, 0.0, 0.007], sw
        ),
        "cheekPuff": ctx.field(
            [s * 0.04, corner[1] + 0.012, ctx.z_m + 0.006],
            [0.017, 0.02, 0.017],
            [s * 0.008, -0.005, 0.0],
        ),
        "cheekSquint": ctx.field(
            eye + [s * 0.007, 0.0, -0.023], [0.016, 0.03, 0.011], [0.0, -0.001, 0.0042]
        ),
        "noseSneer": ctx.field(
            ala + [0.0, 0.0, 0.006], [0.008, 0.03, 0.011], [s * 0.0005, -0.0005, 0.0038]
        )
        + ctx.field(ala + [s * 0.006, 0.0, 0.012], [0.008, 0.03, 0.008], [0.0, 0.0, 0.002]),
        "mouthSmile": ctx.field(corner, [0.016, 0.03, 0.016], [s * 0.006, 0.003, 0.0085])
        + cheek_bulge,
        "mouthFrown": ctx.field(corner, [0.014, 0.03, 0.014], [s * 0.001, 0.0, -0.007]),
        "mouthDimple": ctx.field(corner, [0.012, 0.03, 0.012], [s * 0.003, 0.004, 0.0]),
        "mouthStretch": ctx.field(corner, [0.018, 0.03, 0.018], [s * 0.007, 0.002, -0.003])
        + ctx.field(corner, [0.02, 0.03, 0.012], [0.0, 0.0, -0.003], lower * ctx.lip_x * sw),
        "mouthPress": (lips * half)[:, None]
        * np.stack([np.zeros_like(ctx.mz), np.full_like(ctx.mz, 0.0015), -0.35 * ctx.mz], axis=1),
        "mouthLowerDown": (
            (lower * half * ctx.lip_x * ctx.lips(0.016))[:, None] * [0.0, -0.0005, -0.0065]
        ),
        "mouthUpperUp": (
            (upper * half * ctx.lip_x * ctx.lips(0.012))[:, None] * [0.0, -0.0008, 0.0055]
        ),
    }
    return keys


def shape_key_deltas(
    verts: np.ndarray, can: sh.Canonical, centres: np.ndarray, scale: float
) -> tuple[list[str], np.ndarray]:
    """All shape keys of one identity: names (K,) and deltas (K, V, 3) float64, metres.

    ``verts`` (V, 3) are the identity's neutral vertices (the warped canonical mesh),
    ``centres`` (2, 3) its eyeball centres and ``scale`` its eye scale.
    """
    ctx = _Ctx(np.asarray(verts, dtype=np.float64), can, centres, scale)
    keys: dict[str, np.ndarray] = {}
    for eye, sign, suffix in ((1, 1.0, "_L"), (0, -1.0, "_R")):
        for name, delta in _eye_keys(ctx, eye, sign).items():
            keys[name + suffix] = delta
        for name, delta in _side_keys(ctx, sign).items():
            keys[name + suffix] = delta
    open_delta = _jaw_rotation(ctx, JAW_OPEN_ANGLE)
    keys["jawOpen"] = open_delta
    keys["jawForward"] = ctx.jaw[:, None] * [0.0, -0.007, 0.0]
    keys["jawLeft"] = ctx.jaw[:, None] * [0.007, 0.0, 0.0]
    keys["jawRight"] = ctx.jaw[:, None] * [-0.007, 0.0, 0.0]
    lower = (ctx.side < 0).astype(np.float64)
    upper = (ctx.side > 0).astype(np.float64)
    lips = ctx.lips()
    lip_zone = sh.gauss((np.minimum(ctx.mz + 0.011, 0.0) / 0.007) ** 2) * ctx.skin
    keys["mouthClose"] = -(lower * lip_zone)[:, None] * open_delta
    shift = ctx.lips(0.014)[:, None]
    keys["mouthLeft"] = shift * [0.007, 0.0, 0.0]
    keys["mouthRight"] = shift * [-0.007, 0.0, 0.0]
    opening = (lower * -0.003 + upper * 0.002) * ctx.lip_x
    keys["mouthFunnel"] = lips[:, None] * np.stack(
        [-0.22 * ctx.mx, np.full_like(ctx.mx, -0.006), opening], axis=1
    )
    keys["mouthPucker"] = lips[:, None] * np.stack(
        [-0.33 * ctx.mx, np.full_like(ctx.mx, -0.009), -0.15 * ctx.mz], axis=1
    )
    low_lip = sh.gauss(((ctx.mz + 0.005) / 0.006) ** 2) * ctx.lip_x * ctx.front * ctx.skin
    up_lip = sh.gauss(((ctx.mz - 0.004) / 0.005) ** 2) * ctx.lip_x * ctx.front * ctx.skin
    keys["mouthRollLower"] = (lower * low_lip)[:, None] * [0.0, 0.004, 0.003]
    keys["mouthRollUpper"] = (upper * up_lip)[:, None] * [0.0, 0.004, -0.0025]
    chin = ctx.g(ctx.mouth_c + [0.0, 0.0, -0.012], [0.022, 0.03, 0.014]) * ctx.tissue
    keys["mouthShrugLower"] = (lower * chin)[:, None] * [0.0, -0.002, 0.004]
    keys["mouthShrugUpper"] = (upper * up_lip)[:, None] * [0.0, -0.0015, 0.0025]
    missing = [n for n in KEY_NAMES if n not in keys]
    if missing:
        raise AssertionError(f"sample head keys not built: {missing}")
    return list(KEY_NAMES), np.stack([keys[n] for n in KEY_NAMES])
