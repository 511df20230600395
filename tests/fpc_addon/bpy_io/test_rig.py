"""Blender side of the rig step (bpy module): rig I/O, pose libraries, rig operators."""

from __future__ import annotations

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from strict_layout import draw_panel  # noqa: E402

from fpc.core.rig.poses import POSES_FORMAT, PoseLibraryError  # noqa: E402
from fpc.core.rig.spec import RigError  # noqa: E402
from fpc.fpc_addon.bpy_io import landmarks  # noqa: E402
from fpc.fpc_addon.bpy_io import poses as pose_io  # noqa: E402
from fpc.fpc_addon.bpy_io import rig as rig_io  # noqa: E402

KEYS = ["eyeBlink_L", "eyeBlink_R", "jawOpen", "mouthSmile_L", "mouthSmile_R", "phoneme_x"]
ARKIT_KEYS = ["eyeBlinkLeft", "eyeBlinkRight", "browInnerUp", "jawOpen", "mouthSmileLeft",
              "mouthSmileRight"]  # fmt: skip


def make_rig(name: str, keys: list[str] | None = None) -> bpy.types.Object:
    """A 4-vertex quad with a Basis and the given shape keys (values 0)."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)], [], [(0, 1, 3, 2)])
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    if keys:
        obj.shape_key_add(name="Basis", from_mix=False)
        for i, key in enumerate(keys):
            block = obj.shape_key_add(name=key, from_mix=False)
            block.value = 0.0
            block.data[i % 4].co.z = 0.1 * (i + 1)
    return obj


def key_action(obj: bpy.types.Object, name: str, curves: dict[str, list[tuple[float, float]]]):
    """An Action on ``obj``'s Key with one F-curve per shape key (layered on 4.4+)."""
    from fpc.fpc_addon.bpy_io.fcurves import curve_factory

    key = obj.data.shape_keys
    action = bpy.data.actions.new(name)
    anim = key.animation_data_create()
    anim.action = action
    new_curve = curve_factory(action, anim, key, "Test")
    for key_name, points in curves.items():
        fcurve = new_curve(f'key_blocks["{key_name}"].value')
        fcurve.keyframe_points.add(len(points))
        fcurve.keyframe_points.foreach_set("co", np.array(points, dtype=np.float32).ravel())
        fcurve.update()
    return action


# ---------------------------------------------------------------- rig_io


def test_shape_key_names_skip_basis(clean_scene):
    obj = make_rig("Head", KEYS)
    assert rig_io.shape_key_names(obj) == KEYS
    assert rig_io.has_shape_keys(obj)


def test_clear_errors_for_meshes_without_shape_keys(clean_scene):
    bare = make_rig("Bare")
    with pytest.raises(RigError, match="Bare: has no shape keys; add shape keys"):
        rig_io.shape_key_names(bare)
    only_basis = make_rig("OnlyBasis")
    only_basis.shape_key_add(name="Basis")
    with pytest.raises(RigError, match="OnlyBasis: has no shape keys"):
        rig_io.rig_spec_from_object(only_basis)
    empty = bpy.data.objects.new("Empty", None)
    with pytest.raises(RigError, match=r"Empty: is not a mesh \(type EMPTY\)"):
        rig_io.shape_key_names(empty)
    assert not rig_io.has_shape_keys(bare)


def test_overrides_round_trip_through_custom_property_and_blend_file(clean_scene, tmp_path):
    obj = make_rig("Head", KEYS)
    spec = rig_io.rig_spec_from_object(obj)
    assert spec.unassigned == ["phoneme_x"]
    assert spec.mirror_pairs() == [("eyeBlink_L", "eyeBlink_R"), ("mouthSmile_L", "mouthSmile_R")]
    rig_io.store_overrides(obj, {"phoneme_x": "upper"}, {"jawOpen": "phoneme_x"})
    assert isinstance(obj[rig_io.OVERRIDES_PROP], str)
    path = tmp_path / "rig.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = bpy.data.objects["Head"]
    assert rig_io.load_overrides(obj) == ({"phoneme_x": "upper"}, {"jawOpen": "phoneme_x"})
    spec = rig_io.rig_spec_from_object(obj)
    assert spec.halves[KEYS.index("phoneme_x")] == "upper"
    assert spec.unassigned == []
    assert ("jawOpen", "phoneme_x") in spec.mirror_pairs()
    rig_io.store_overrides(obj, {}, {})
    assert rig_io.OVERRIDES_PROP not in obj
    assert rig_io.rig_spec_from_object(obj).unassigned == ["phoneme_x"]


def test_bad_overrides_are_refused(clean_scene):
    obj = make_rig("Head", KEYS)
    with pytest.raises(RigError, match="unknown shape keys: ghost"):
        rig_io.store_overrides(obj, {"ghost": "upper"}, {})
    assert rig_io.OVERRIDES_PROP not in obj
    obj[rig_io.OVERRIDES_PROP] = "{broken"
    with pytest.raises(RigError, match="Head: rig overrides are not valid JSON"):
        rig_io.rig_spec_from_object(obj)
    # Overrides of keys that were since deleted are ignored, not fatal.
    obj[rig_io.OVERRIDES_PROP] = json.dumps(
        {"halves": {"gone": "upper"}, "mirror": {"jawOpen": "gone"}}
    )
    assert rig_io.rig_spec_from_object(obj).key_names == KEYS


def test_set_and_get_pose(clean_scene):
    obj = make_rig("Head", KEYS)
    subset = ["jawOpen", "eyeBlink_R"]
    blocks = obj.data.shape_keys.key_blocks
    basis = blocks["Basis"].value  # 1.0 on Blender 5, 0.0 on 4.x: either way untouched
    rig_io.set_pose(obj, np.array([0.25, 0.75]), subset)
    assert blocks["jawOpen"].value == pytest.approx(0.25)
    assert blocks["eyeBlink_R"].value == pytest.approx(0.75)
    assert blocks["eyeBlink_L"].value == 0.0
    assert blocks["Basis"].value == basis
    np.testing.assert_allclose(rig_io.get_pose(obj, subset), [0.25, 0.75])
    full = np.linspace(0, 1, len(KEYS), dtype=np.float32)
    rig_io.set_pose(obj, full, KEYS)
    out = rig_io.get_pose(obj, KEYS)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, full, atol=1e-7)
    with pytest.raises(RigError, match="Head: has no shape keys named tongueOut"):
        rig_io.set_pose(obj, np.zeros(1), ["tongueOut"])
    with pytest.raises(ValueError, match=r"expected \(2,\)"):
        rig_io.set_pose(obj, np.zeros(3), subset)


def test_find_and_check_identities(clean_scene):
    target = make_rig("Target", KEYS)
    twin_b = make_rig("B", KEYS)
    make_rig("Reordered", list(reversed(KEYS)))
    make_rig("Fewer", KEYS[:-1])
    make_rig("NoKeys")
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Empty", None))
    twin_a = make_rig("A", KEYS)
    found = rig_io.find_identities(bpy.context.scene, target)
    assert found[0] == target
    assert {o.name for o in found[1:]} == {"A", "B"}
    assert rig_io.find_identities([twin_b, target], target) == [target, twin_b]
    rig_io.check_identities(target, [target, twin_a, twin_b])
    with pytest.raises(
        RigError, match=r"Fewer: shape keys do not match the target rig \(missing phoneme_x\)"
    ):
        rig_io.check_identities(target, [twin_a, bpy.data.objects["Fewer"]])
    with pytest.raises(RigError, match="Reordered: .*different order"):
        rig_io.check_identities(target, [bpy.data.objects["Reordered"]])
    with pytest.raises(RigError, match="NoKeys: has no shape keys"):
        rig_io.check_identities(target, [bpy.data.objects["NoKeys"]])


# ---------------------------------------------------------------- pose_io


def test_library_from_action_round_trip(clean_scene):
    obj = make_rig("Head", KEYS)
    action = key_action(
        obj,
        "Library",
        {
            "jawOpen": [(1, 0.0), (5, 1.0), (9, 0.5)],
            "eyeBlink_L": [(1, 0.0), (9, 0.8)],
            "mouthSmile_R": [(5, 0.3), (13, 0.6)],
        },
    )
    marker = action.pose_markers.new("open")
    marker.frame = 5
    lib = pose_io.library_from_action(action, KEYS)
    assert lib.key_names == KEYS
    assert lib.frames == [1.0, 5.0, 9.0, 13.0]
    assert lib.names == ["Library f1", "open", "Library f9", "Library f13"]
    col = KEYS.index
    np.testing.assert_allclose(lib.weights[:, col("jawOpen")], [0.0, 1.0, 0.5, 0.5], atol=1e-6)
    np.testing.assert_allclose(lib.weights[[0, 2], col("eyeBlink_L")], [0.0, 0.8], atol=1e-6)
    np.testing.assert_allclose(lib.weights[[1, 3], col("mouthSmile_R")], [0.3, 0.6], atol=1e-6)
    assert np.all(lib.weights[:, col("phoneme_x")] == 0.0)
    assert lib.weights.min() >= 0.0 and lib.weights.max() <= 1.0


def test_action_errors_and_unknown_curves(clean_scene):
    obj = make_rig("Head", KEYS)
    action = key_action(obj, "WithExtra", {"jawOpen": [(1, 0.4)], "tongueOut": [(1, 0.9)]})
    lib, unknown = pose_io.resolve_pose_library("WithExtra", KEYS)
    assert unknown == ["tongueOut"]
    assert lib.key_names == KEYS
    assert lib.weights[0, KEYS.index("jawOpen")] == pytest.approx(0.4)
    empty = bpy.data.actions.new("NoCurves")
    with pytest.raises(PoseLibraryError, match="action 'NoCurves': has no shape-key F-curves"):
        pose_io.library_from_action(empty, KEYS)
    assert action.name == "WithExtra"


def test_resolve_builtin_for_left_right_rig(clean_scene):
    lib, unknown = pose_io.resolve_pose_library("builtin", ARKIT_KEYS)
    assert lib.key_names == ARKIT_KEYS and len(lib) >= 100
    assert "eyeBlink_L" not in unknown and "browInnerUp_R" not in unknown
    assert "noseSneer_L" in unknown
    wink = lib.weights[lib.names.index("wink_L")]
    assert wink[0] == 1.0 and wink[1] == 0.0


def test_resolve_json_and_errors(clean_scene, tmp_path):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"format": POSES_FORMAT, "version": 1,
                                "poses": [{"name": "o", "weights": {"jawOpen": 0.6}}]}))  # fmt: skip
    lib, unknown = pose_io.resolve_pose_library(str(path), KEYS)
    assert unknown == [] and lib.names == ["o"]
    assert lib.weights[0, KEYS.index("jawOpen")] == pytest.approx(0.6)
    with pytest.raises(PoseLibraryError, match=r"missing\.json: pose library file not found"):
        pose_io.resolve_pose_library(str(tmp_path / "missing.json"), KEYS)
    with pytest.raises(PoseLibraryError, match="'NoSuchAction': no Action of that name"):
        pose_io.resolve_pose_library("NoSuchAction", KEYS)
    with pytest.raises(PoseLibraryError, match="none of its shape keys"):
        pose_io.resolve_pose_library("builtin", ["foo", "bar"])
    with pytest.raises(PoseLibraryError, match="no pose library chosen"):
        pose_io.resolve_pose_library("", KEYS)


# ---------------------------------------------------------------- operators


def _activate(obj):
    for other in bpy.context.view_layer.objects:
        other.select_set(False)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)


def test_rig_operators(registered):
    target = make_rig("Target", KEYS)
    make_rig("Other", KEYS)
    make_rig("Different", KEYS[:2])
    scene = bpy.context.scene
    assert hasattr(bpy.types, "FPC_PT_rig") and hasattr(bpy.types, "FPC_UL_identities")
    assert not bpy.ops.fpc.refresh_identities.poll()
    _activate(target)
    assert bpy.ops.fpc.set_target_rig() == {"FINISHED"}
    props = scene.fpc_rig
    assert props.target == target
    assert [i.object.name for i in props.identities] == ["Target", "Other"]
    props.identities[1].include = False
    assert bpy.ops.fpc.refresh_identities() == {"FINISHED"}
    assert [i.include for i in props.identities] == [True, False]
    assert props.included_identities() == [target]

    target.active_shape_key_index = 0  # Basis: nothing to override
    assert not bpy.ops.fpc.set_key_half.poll()
    target.active_shape_key_index = 1 + KEYS.index("phoneme_x")
    assert bpy.ops.fpc.set_key_half(half="upper") == {"FINISHED"}
    assert rig_io.rig_spec_from_object(target).halves[KEYS.index("phoneme_x")] == "upper"
    assert bpy.ops.fpc.set_key_mirror(twin="jawOpen") == {"FINISHED"}
    spec = rig_io.rig_spec_from_object(target)
    assert spec.mirror[KEYS.index("jawOpen")] == KEYS.index("phoneme_x")
    with pytest.raises(RuntimeError, match="no shape key named 'ghost'"):
        bpy.ops.fpc.set_key_mirror(twin="ghost")
    target.active_shape_key_index = 1 + KEYS.index("eyeBlink_L")
    assert bpy.ops.fpc.set_key_mirror(twin="eyeBlink_L") == {"FINISHED"}  # itself: a centre key
    assert rig_io.rig_spec_from_object(target).mirror[0] == 0
    assert bpy.ops.fpc.set_key_mirror(reset=True) == {"FINISHED"}
    assert rig_io.rig_spec_from_object(target).mirror[0] == 1
    target.active_shape_key_index = 1 + KEYS.index("phoneme_x")
    assert bpy.ops.fpc.set_key_half(half="RULE") == {"FINISHED"}
    assert rig_io.load_overrides(target)[0] == {}
    assert bpy.ops.fpc.clear_rig_overrides() == {"FINISHED"}
    assert rig_io.OVERRIDES_PROP not in target
    assert not bpy.ops.fpc.clear_rig_overrides.poll()

    assert props.pose_library_spec() == "builtin"
    assert bpy.ops.fpc.check_pose_library() == {"FINISHED"}  # warns: builtin keys not on the rig
    props.pose_source, props.pose_action = "ACTION", "Lib"
    assert props.pose_library_spec() == "Lib"
    with pytest.raises(RuntimeError, match="'Lib': no Action of that name"):
        bpy.ops.fpc.check_pose_library()


def test_set_target_rig_reports_missing_shape_keys(registered):
    bare = make_rig("Bare")
    _activate(bare)
    with pytest.raises(RuntimeError, match="Bare: has no shape keys"):
        bpy.ops.fpc.set_target_rig()
    assert bpy.context.scene.fpc_rig.target is None


def test_assign_and_clear_landmarks(registered):
    import bmesh

    obj = make_rig("Head", KEYS)
    _activate(obj)
    bpy.context.scene.fpc_rig.target = obj
    assert not bpy.ops.fpc.assign_landmark.poll()  # Object Mode
    bpy.ops.object.mode_set(mode="EDIT")
    try:

        def select_only(index):
            bm = bmesh.from_edit_mesh(obj.data)
            bm.verts.ensure_lookup_table()
            for v in bm.verts:
                v.select = v.index == index

        select_only(None)
        with pytest.raises(RuntimeError, match="select exactly one vertex"):
            bpy.ops.fpc.assign_landmark(index=30)
        select_only(2)
        assert bpy.ops.fpc.assign_landmark(index=30) == {"FINISHED"}
        assert bpy.context.scene.fpc_rig.landmark_index == 0  # only advances from itself
        select_only(3)
        bpy.context.scene.fpc_rig.landmark_index = 8
        assert bpy.ops.fpc.assign_landmark(index=8) == {"FINISHED"}
        assert bpy.context.scene.fpc_rig.landmark_index == 9
        assert landmarks.marked_count(obj.data) == 2  # read from the edit BMesh
        select_only(0)
        assert bpy.ops.fpc.assign_landmark(index=30) == {"FINISHED"}  # moves landmark 30
        assert landmarks.marked_count(obj.data) == 2
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    values = np.empty(4, dtype=np.int32)
    obj.data.attributes[landmarks.ATTRIBUTE].data.foreach_get("value", values)
    np.testing.assert_array_equal(values, [30, -1, -1, 8])
    assert landmarks.marked_count(obj.data) == 2
    with pytest.raises(ValueError, match="Head: .*found 2 marked vertices"):
        landmarks.landmark_vertices(obj.data)  # partial marking: renderers refuse it
    assert bpy.ops.fpc.clear_landmarks() == {"FINISHED"}
    assert landmarks.ATTRIBUTE not in obj.data.attributes
    assert landmarks.marked_count(obj.data) == 0
    assert bpy.ops.fpc.clear_landmarks() == {"FINISHED"}  # nothing left: reports, no error


def test_single_vertex_landmark_helpers(clean_scene):
    """The helpers behind the operators, in Object Mode and in Edit Mode alike."""
    mesh = bpy.data.meshes.new("grid")
    mesh.from_pydata([(i % 10, i // 10, 0) for i in range(100)], [], [])
    assert landmarks.marked_count(mesh) == 0 and landmarks.marked_count(None) == 0
    assert landmarks.assign_vertex(mesh, 7, 36) is None
    assert landmarks.assign_vertex(mesh, 9, 36) == 7  # one vertex per landmark
    assert landmarks.assign_vertex(mesh, 9, 36) is None  # already there
    assert landmarks.assign_vertex(mesh, 9, 45) is None  # a vertex holds one landmark
    values = np.empty(100, dtype=np.int32)
    mesh.attributes[landmarks.ATTRIBUTE].data.foreach_get("value", values)
    assert values[9] == 45 and (values >= 0).sum() == 1
    assert landmarks.marked_count(mesh) == 1
    with pytest.raises(ValueError, match="grid: landmark 68 is not an iBUG-68 index"):
        landmarks.assign_vertex(mesh, 0, 68)
    with pytest.raises(ValueError, match=r"grid: vertex 100 does not exist \(0\.\.99\)"):
        landmarks.assign_vertex(mesh, 100, 3)
    # A wrongly typed attribute of that name is replaced, not misread.
    mesh.attributes.remove(mesh.attributes[landmarks.ATTRIBUTE])
    mesh.attributes.new(landmarks.ATTRIBUTE, "FLOAT", "POINT")
    assert landmarks.marked_count(mesh) == 0
    landmarks.set_landmark_vertices(mesh, np.arange(68) + 10)
    assert mesh.attributes[landmarks.ATTRIBUTE].data_type == "INT"
    # Edit Mode: the same calls go through the BMesh layer.
    obj = bpy.data.objects.new("grid", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        assert mesh.is_editmode
        np.testing.assert_array_equal(landmarks.landmark_vertices(mesh), np.arange(68) + 10)
        assert landmarks.assign_vertex(mesh, 0, 0) == 10
        assert landmarks.marked_count(mesh) == 68
        assert landmarks.clear_landmarks(mesh) and not landmarks.clear_landmarks(mesh)
        landmarks.set_landmark_vertices(mesh, np.arange(68))
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    np.testing.assert_array_equal(landmarks.landmark_vertices(mesh), np.arange(68))
    assert landmarks.clear_landmarks(mesh) and landmarks.landmark_vertices(mesh) is None


def test_rig_panel_draws_counts_and_warnings(registered):
    from fpc.panels.rig import FPC_PT_rig

    obj = make_rig("Head", KEYS)
    drawn = draw_panel(FPC_PT_rig, bpy.context)
    assert "Select a mesh with shape keys and set it as target" in drawn.labels()
    assert "fpc.add_sample_rig" in drawn.operators()
    bpy.context.scene.fpc_rig.target = obj
    obj.active_shape_key_index = 1 + KEYS.index("jawOpen")
    drawn = draw_panel(FPC_PT_rig, bpy.context)
    labels = drawn.labels()
    assert "6 keys: 2 upper, 4 lower" in labels
    assert "2 mirror pairs" in labels
    assert "1 keys without a half rule (lower): phoneme_x" in labels
    assert "Half: lower" in labels and "Mirror: centre" in labels
    assert "Landmarks: 0 of 68 set" in labels
    operators = drawn.operators()
    assert "fpc.refresh_identities" in operators and "fpc.set_key_half" in operators
    halves = [
        c.result.half for c in drawn.find("operator") if c.get("operator") == "fpc.set_key_half"
    ]
    assert halves == ["upper", "lower", "RULE"]


def test_meshes_parented_under_a_head_are_no_identities(clean_scene):
    """Eyes or teeth with the rig's keys, parented under a head, belong to that head."""
    target = make_rig("Target", KEYS)
    other = make_rig("Other", KEYS)
    teeth = make_rig("Teeth", KEYS)
    teeth.parent = target
    lashes = make_rig("Lashes", KEYS)
    root = bpy.data.objects.new("Root", None)
    bpy.context.scene.collection.objects.link(root)
    lashes.parent, root.parent = root, other  # under the other head, through an empty
    loose = make_rig("Loose", KEYS)  # parented, but under no head: an identity
    loose.parent = bpy.data.objects.new("Stand", None)
    found = rig_io.find_identities(bpy.context.scene, target)
    assert [o.name for o in found] == ["Target", "Other", "Loose"]
    # and such a part follows its head's pose on the keys it has
    part = make_rig("Part", ["jawOpen", "extra"])
    part.data.shape_keys.key_blocks["extra"].value = 0.3
    rig_io.set_matching_keys(part, np.array([0.5, 0.8], np.float32), ["jawOpen", "eyeBlink_L"])
    values = {kb.name: kb.value for kb in part.data.shape_keys.key_blocks[1:]}
    assert values == pytest.approx({"jawOpen": 0.5, "extra": 0.3})  # reference key untouched
