"""Landmark projection of library poses without a render (numpy shape keys vs Blender's
evaluated mesh) and the per-key keypoint basis of the landmark fit."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from fpc.core.common.regions import LOWER, UPPER  # noqa: E402
from fpc.fpc_addon.bpy_io.rig import rig_spec_from_object, shape_key_names  # noqa: E402
from fpc.fpc_addon.bpy_io.sample_rig import build_sample_rig  # noqa: E402
from fpc.fpc_addon.render import library  # noqa: E402
from fpc.fpc_addon.render.scene import frame_camera  # noqa: E402


@pytest.fixture
def rig(clean_scene):
    """The two-identity sample rig and its shape-key names."""
    objects = build_sample_rig(2)
    return objects, shape_key_names(objects[0])


def _poses(keys: list[str], count: int = 5, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w = (rng.random((count, len(keys))) < 0.1) * rng.random((count, len(keys)))
    w[0] = 0.0
    return w.astype(np.float32)


def _spy(monkeypatch) -> list[str]:
    """Record the objects the evaluated (slow) path reads, once each."""
    from fpc.fpc_addon.render import landmark_positions

    calls: list[str] = []
    real = landmark_positions.evaluated_landmarks

    def spy(obj, rows):
        if obj.name not in calls:
            calls.append(obj.name)
        return real(obj, rows)

    monkeypatch.setattr(landmark_positions, "evaluated_landmarks", spy)
    return calls


def test_numpy_projection_matches_blender_evaluated_mesh(rig, monkeypatch):
    objects, keys = rig
    w = _poses(keys)
    calls = _spy(monkeypatch)
    fast = library.project_landmarks(objects, w, keys)
    assert calls == []  # no modifiers: shape keys in numpy only
    assert fast.shape == (2, 5, 68, 2) and fast.dtype == np.float32
    assert np.isfinite(fast).all() and (fast > 0).all() and (fast < 256).all()
    framings = [frame_camera(o) for o in objects]  # each identity framed on its own
    slow = library._project_evaluated(objects, w, keys, 256, framings)
    np.testing.assert_allclose(fast, slow, atol=1e-3)
    # the poses move the landmarks, and the two identities differ
    assert np.abs(fast[:, 1:] - fast[:, :1]).max() > 1.0
    assert np.abs(fast[0] - fast[1]).max() > 1.0
    # every shape key is back at 0 after the evaluated path
    for obj in objects:
        assert all(kb.value == 0.0 for kb in obj.data.shape_keys.key_blocks)
    # framings given explicitly are the ones used; a smaller image scales the pixels
    np.testing.assert_allclose(
        library.project_landmarks(objects, w, keys, 128, framings), fast / 2, atol=1e-3
    )
    shared = library.project_landmarks(objects, w, keys, 256, framings[0])
    np.testing.assert_array_equal(shared[0], fast[0])
    assert np.abs(shared[1] - fast[1]).max() > 0.5  # identity 0's framing differs


def test_object_with_a_render_modifier_goes_through_blender(rig, monkeypatch):
    objects, keys = rig
    w = _poses(keys, seed=1)
    plain = library.project_landmarks(objects, w, keys)
    framings = [frame_camera(o) for o in objects]
    mod = objects[1].modifiers.new("noop", "DISPLACE")
    mod.strength = 0.0
    calls = _spy(monkeypatch)
    out = library.project_landmarks(objects, w, keys, 256, framings)
    assert calls == [objects[1].name]  # only the object with the modifier
    np.testing.assert_allclose(out, plain, atol=1e-3)
    # ... and the modifier's geometry is what is projected: a lift along local +Z
    mod.direction = "Z"
    mod.strength = 0.02
    lifted = library.project_landmarks(objects, w, keys, 256, framings)
    np.testing.assert_array_equal(lifted[0], out[0])
    dy = lifted[1, ..., 1] - out[1, ..., 1]
    assert (dy < -0.1).all()  # every landmark higher in the image (y down)
    assert np.abs(lifted[1, ..., 0] - out[1, ..., 0]).max() < 0.5 * np.abs(dy).min()


def test_object_without_landmarks_projects_to_nan(rig):
    objects, keys = rig
    objects[1].data.attributes.remove(objects[1].data.attributes["fpc_landmark"])
    out = library.project_landmarks(objects, _poses(keys), keys)
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all()


def test_key_basis_halves_and_jaw_direction(rig):
    from fpc.core.solve.landmark_motion import FIT_POINTS

    objects, keys = rig
    spec = rig_spec_from_object(objects[0])
    basis = library.key_basis(objects[0], spec, keys)
    up, low = FIT_POINTS[UPPER], FIT_POINTS[LOWER]
    assert basis[UPPER].shape == (len(keys), 2 * len(up))
    assert basis[LOWER].shape == (len(keys), 2 * len(low))
    halves = np.asarray(spec.halves)
    for half in (UPPER, LOWER):
        np.testing.assert_array_equal(basis[half][halves != half], 0.0)
        assert (np.abs(basis[half][halves == half]).sum(1) > 0).mean() > 0.7
    jaw = basis[LOWER][keys.index("jawOpen")].reshape(-1, 2)
    lower_lip = [low.index(i) for i in (55, 56, 57, 58, 59, 65, 66, 67)]
    mouth_corners = [low.index(48), low.index(54)]
    # down, in inter-ocular units, the chin too
    assert (jaw[lower_lip, 1] > 0.02).all() and jaw[low.index(8), 1] > 0.02
    assert (np.abs(jaw[mouth_corners]) < 0.5 * jaw[lower_lip, 1].min()).all()
    blink = basis[UPPER][keys.index("eyeBlink_L")].reshape(-1, 2)
    assert (blink[[up.index(43), up.index(44)], 1] > 0).all()  # the left upper lid comes down
    np.testing.assert_allclose(blink[[up.index(i) for i in range(36, 42)]], 0.0, atol=1e-6)


def _jaw_and_blink(keys: list[str]) -> np.ndarray:
    w = np.zeros((2, len(keys)), np.float32)
    w[1, [keys.index("jawOpen"), keys.index("eyeBlink_L")]] = 1.0
    return w


def test_numpy_projection_honours_shape_key_vertex_groups(rig):
    objects, keys = rig
    obj = objects[0]
    group = obj.vertex_groups.new(name="right_side")
    x = np.array([v.co.x for v in obj.data.vertices])
    group.add([int(i) for i in np.flatnonzero(x > 0)], 1.0, "REPLACE")
    obj.data.shape_keys.key_blocks["jawOpen"].vertex_group = group.name
    w = _jaw_and_blink(keys)
    fast = library.project_landmarks([obj], w, keys)
    slow = library._project_evaluated([obj], w, keys, 256, frame_camera(obj))
    np.testing.assert_allclose(fast, slow, atol=1e-3)


def test_numpy_projection_skips_muted_shape_keys(rig):
    objects, keys = rig
    obj = objects[0]
    obj.data.shape_keys.key_blocks["eyeBlink_L"].mute = True
    w = _jaw_and_blink(keys)
    fast = library.project_landmarks([obj], w, keys)
    slow = library._project_evaluated([obj], w, keys, 256, frame_camera(obj))
    np.testing.assert_allclose(fast, slow, atol=1e-3)


def test_the_rigs_keypoint_cache_is_keyed_on_the_models_precision():
    """bf16 keypoints are cached apart from fp32 ones; fp32 keeps the key it had before
    the precision was part of it (the meta without a precision entry)."""
    from fpc.core.pipeline.capture import rig_cache_key
    from fpc.fpc_addon.render import motion_library as ml

    landmarks, poses = np.zeros((3, 68, 2)), _poses(["a", "b"], 3)
    args = ("0123abcd", ["a", "b"], landmarks, poses)
    before = rig_cache_key(
        {"version": ml.KEYPOINTS_VERSION, "model": "0123abcd", "keys": ["a", "b"],
         "size": ml.RENDER_SIZE}, landmarks, poses,
    )  # fmt: skip
    assert ml.cache_key(*args) == ml.cache_key(*args, "fp32") == before
    assert ml.cache_key(*args, "bf16") != before
