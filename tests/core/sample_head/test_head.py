"""The procedural sample head (numpy only): geometry, keys with their meaning, identities."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.rig.spec import RigSpec
from fpc.core.sample_head import head as sh


@pytest.fixture(scope="module")
def head() -> sh.HeadGeometry:
    return sh.build_head()


@pytest.fixture(scope="module")
def identities() -> list[sh.HeadGeometry]:
    return [sh.build_head(p) for p in sh.identity_params(3, seed=1)]


def lm(geo: sh.HeadGeometry, pose: dict[str, float] | None = None) -> np.ndarray:
    """Landmark positions (68, 3) in ``pose``."""
    verts = geo.posed(pose) if pose else geo.vertices
    return verts[geo.landmarks].astype(np.float64)


def test_geometry_shapes_and_values(head):
    v = head.vertices
    assert v.dtype == np.float32 and v.ndim == 2 and v.shape[1] == 3
    assert 3000 <= len(v) <= 10000
    assert np.isfinite(v).all()
    height = v[:, 2].max() - v[head.parts == sh.SKIN, 2].min()
    assert 0.2 < height < 0.5  # head plus neck, metres
    n_poly = len(head.polygon_sizes)
    assert head.polygon_vertices.shape == (int(head.polygon_sizes.sum()),)
    assert head.polygon_sizes.min() >= 3
    assert 0 <= head.polygon_vertices.min() and head.polygon_vertices.max() < len(v)
    assert head.polygon_materials.shape == (n_poly,)
    assert set(np.unique(head.polygon_materials)) == set(range(len(head.material_names)))
    assert head.material_colors.shape == (len(head.material_names), 3)
    assert ((head.material_colors >= 0) & (head.material_colors <= 1)).all()
    assert head.key_deltas.shape == (len(head.key_names), len(v), 3)
    assert np.isfinite(head.key_deltas).all()
    # Every vertex is used by some polygon, and polygons have no repeated vertex.
    assert len(np.unique(head.polygon_vertices)) == len(v)
    polys = head.polygons()
    assert len(polys) == n_poly and all(len(set(p)) == len(p) for p in polys)


def test_face_looks_toward_minus_y(head):
    skin = head.vertices[head.parts == sh.SKIN]
    nose_tip = lm(head)[30]
    assert nose_tip[1] == pytest.approx(skin[:, 1].min(), abs=0.002)
    assert abs(nose_tip[0]) < 1e-6


def test_keys_arkit_names_with_mirror_twins(head):
    names = list(head.key_names)
    assert len(names) >= 30 and len(set(names)) == len(names)
    for name in names:
        if name.endswith("_L"):
            assert name[:-2] + "_R" in names
    for must in (
        "jawOpen",
        "eyeBlink_L",
        "eyeLookUp_R",
        "mouthSmile_L",
        "browInnerUp_R",
        "mouthPucker",
    ):
        assert must in names
    spec = RigSpec.from_names(names)
    assert len(spec.mirror_pairs()) == sum(n.endswith("_L") for n in names) + 2  # + jaw/mouth L/R
    assert not spec.unassigned
    # Every key moves something.
    assert (np.abs(head.key_deltas).max(axis=(1, 2)) > 0.002).all()


def test_left_keys_move_the_left_side(head):
    for name in head.key_names:
        if not name.endswith("_L") or name.startswith("eyeLook"):
            continue
        d = np.linalg.norm(head.key_deltas[head.key_names.index(name)], axis=1)
        x = head.vertices[:, 0]
        assert d[x > 0.01].max() > 5 * d[x < -0.01].max(), name


def test_landmarks_unique_and_semantic(head):
    idx = head.landmarks
    assert idx.shape == (68,) and len(np.unique(idx)) == 68
    assert idx.min() >= 0 and idx.max() < len(head.vertices)
    p = lm(head)
    x, z = p[:, 0], p[:, 2]
    parts = head.parts[idx]
    assert (parts[:17] == sh.SKIN).all() and (parts[27:36] == sh.SKIN).all()
    assert (parts[48:68] == sh.SKIN).all() and (parts[17:27] == sh.BROW).all()
    # iBUG sides: 0, 17-21, 36-41, 48 on the subject's right (image left, -X).
    assert x[0] < -0.05 and x[16] > 0.05 and np.argmin(z[:17]) == 8
    assert (np.diff(x[:17]) > -0.001).all() and (np.diff(x[2:15]) > 0).all()
    assert (x[17:22] < 0).all() and (x[22:27] > 0).all()
    assert x[17] < x[21] and x[22] < x[26]
    right_eye, left_eye = sh.EYE_RADIUS * 1.6, sh.EYE_RADIUS * 1.6
    c = head.eye_centres
    assert (np.linalg.norm(p[36:42] - c[0], axis=1) < right_eye).all()
    assert (np.linalg.norm(p[42:48] - c[1], axis=1) < left_eye).all()
    assert np.isin(parts[36:48], (sh.LID_UR, sh.LID_LR, sh.LID_UL, sh.LID_LL)).all()
    assert x[36] < x[39] < 0 < x[42] < x[45]
    assert z[37] > z[41] and z[44] > z[46]
    assert (z[17:27].min() > max(z[36:48])) and z[27] > z[30] > z[33] > z[51] > z[57] > z[8]
    assert x[48] < x[51] < x[54] and x[60] < x[62] < x[64]
    assert z[51] > z[62] >= z[66] > z[57]


def test_smile_raises_the_mouth_corner(head):
    n, s = lm(head), lm(head, {"mouthSmile_L": 1.0})
    assert s[54, 2] - n[54, 2] > 0.004
    assert s[54, 0] - n[54, 0] > 0.002
    assert np.linalg.norm(s[48] - n[48]) < 0.001
    f = lm(head, {"mouthFrown_R": 1.0})
    assert f[48, 2] - n[48, 2] < -0.004


def test_jaw_open_parts_the_lips_and_moves_lower_teeth(head):
    n = lm(head)
    assert abs(n[62, 2] - n[66, 2]) < 1e-4  # lips closed at rest
    o = lm(head, {"jawOpen": 1.0})
    assert o[62, 2] - o[66, 2] > 0.015
    assert o[8, 2] < n[8, 2] - 0.008
    assert np.linalg.norm(o[27] - n[27]) < 1e-6
    d = head.key_deltas[head.key_names.index("jawOpen")]
    assert d[head.parts == sh.TEETH_LO, 2].mean() < -0.01
    assert np.abs(d[head.parts == sh.TEETH_UP]).max() == 0.0
    # mouthClose undoes the parting of the lips while the jaw stays open.
    c = lm(head, {"jawOpen": 1.0, "mouthClose": 1.0})
    assert abs(c[62, 2] - c[66, 2]) < 0.002 and c[8, 2] < n[8, 2] - 0.008
    # The mouth interior is dark and sits behind the lips.
    cav = head.vertices[head.parts == sh.CAVITY]
    assert cav[:, 1].min() > n[62, 1]
    assert head.material_colors[sh.M_MOUTH].max() < 0.1


def test_blink_closes_that_eye_only(head):
    n, b = lm(head), lm(head, {"eyeBlink_L": 1.0})
    for up, low in ((43, 47), (44, 46)):
        assert np.linalg.norm(b[up] - b[low]) < 0.2 * np.linalg.norm(n[up] - n[low])
        assert b[up, 2] < n[up, 2] - 0.004
    assert np.abs(b[36:42] - n[36:42]).max() == 0.0
    # Lids slide over the eyeball instead of cutting through it.
    v = head.posed({"eyeBlink_L": 1.0})
    c = head.eye_centres[1]
    lid = v[head.parts == sh.LID_UL]
    assert np.linalg.norm(lid - c, axis=1).min() > 1.02 * sh.EYE_RADIUS


def test_eye_look_rotates_the_eyeball(head):
    eye = head.parts == sh.EYE_L
    front = np.argmin(np.where(eye, head.vertices[:, 1], np.inf))  # the pupil's pole
    for name, axis, sign in (
        ("eyeLookUp_L", 2, 1),
        ("eyeLookDown_L", 2, -1),
        ("eyeLookOut_L", 0, 1),
        ("eyeLookIn_L", 0, -1),
    ):
        d = head.key_deltas[head.key_names.index(name)]
        assert sign * d[front, axis] > 0.003, name
        assert np.abs(d[head.parts == sh.EYE_R]).max() == 0.0
    d = head.key_deltas[head.key_names.index("eyeLookIn_R")]
    front_r = np.argmin(np.where(head.parts == sh.EYE_R, head.vertices[:, 1], np.inf))
    assert d[front_r, 0] > 0.003  # the right eye looks in toward +X


def test_brows_and_cheeks(head):
    n = lm(head)
    u = lm(head, {"browInnerUp_L": 1.0})
    assert u[22, 2] - n[22, 2] > 0.004 and u[22, 2] - n[22, 2] > 2 * (u[26, 2] - n[26, 2])
    assert np.abs(u[17:22] - n[17:22]).max() < 0.001
    o = lm(head, {"browOuterUp_R": 1.0})
    assert o[17, 2] - n[17, 2] > 0.004
    d = lm(head, {"browDown_L": 1.0, "browDown_R": 1.0})
    drop = n[17:27, 2] - d[17:27, 2]
    assert drop.min() > 0.0015 and drop.mean() > 0.003
    puff = head.key_deltas[head.key_names.index("cheekPuff_L")]
    assert puff[:, 0].max() > 0.005 and puff[:, 0].min() > -1e-4


def test_identities_differ_but_share_keys(identities):
    a, b, c = identities
    assert a.key_names == b.key_names == c.key_names
    assert np.array_equal(a.polygon_vertices, b.polygon_vertices)
    assert np.array_equal(a.landmarks, c.landmarks)
    for g in (b, c):
        assert np.linalg.norm(g.vertices - a.vertices, axis=1).mean() > 0.001
        assert np.abs(g.material_colors[sh.M_SKIN] - a.material_colors[sh.M_SKIN]).max() > 0.02
    # The same key has the same meaning on another identity.
    o = lm(b, {"jawOpen": 1.0})
    assert o[62, 2] - o[66, 2] > 0.012


def test_identity_params_are_deterministic_and_varied():
    p1, p2 = sh.identity_params(8, seed=3), sh.identity_params(8, seed=3)
    assert [p.as_dict() for p in p1] == [p.as_dict() for p in p2]
    assert p1[0] == sh.IdentityParams()
    tones = sorted(p.skin_tone for p in p1[1:])
    assert tones[0] < 0.25 and tones[-1] > 0.75
    assert sh.identity_params(8, seed=4)[1] != p1[1]
    with pytest.raises(ValueError, match="at least one identity"):
        sh.identity_params(0)


def test_posed_checks_its_input(head):
    with pytest.raises(KeyError, match="noSuchKey"):
        head.posed({"noSuchKey": 1.0})
    with pytest.raises(ValueError, match="shape"):
        head.posed(np.zeros(3))
    w = np.zeros(len(head.key_names))
    assert np.array_equal(head.posed(w), head.vertices)
