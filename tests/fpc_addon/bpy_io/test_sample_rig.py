"""The sample rig in Blender: objects, shape keys, materials, landmarks, the CLI round trip."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from fpc.core.sample_head import head as sh  # noqa: E402
from fpc.core.sample_head import keys as sample_head_keys  # noqa: E402
from fpc.fpc_addon.bpy_io import landmarks, sample_rig  # noqa: E402
from fpc.fpc_addon.cli import main as cli  # noqa: E402


def _co(data) -> np.ndarray:
    out = np.empty(len(data) * 3, dtype=np.float32)
    data.foreach_get("co", out)
    return out.reshape(-1, 3)


def test_build_sample_rig(clean_scene):
    objs = sample_rig.build_sample_rig(identities=2, seed=0)
    assert [o.name for o in objs] == ["FPC_Head_00", "FPC_Head_01"]
    assert [o["fpc_identity"] for o in objs] == [0, 1]
    assert objs[1].location.x - objs[0].location.x >= 0.2
    assert bpy.data.collections["FPC Sample Rig"].objects[:] == objs
    geos = [sh.build_head(p) for p in sh.identity_params(2, 0)]
    for obj, geo in zip(objs, geos, strict=True):
        mesh = obj.data
        assert len(mesh.vertices) == len(geo.vertices)
        assert len(mesh.polygons) == len(geo.polygon_sizes)
        np.testing.assert_allclose(_co(mesh.vertices), geo.vertices, atol=1e-6)
        blocks = mesh.shape_keys.key_blocks
        assert [b.name for b in blocks] == ["Basis", *sample_head_keys.KEY_NAMES]
        assert all(b.value == 0.0 for b in blocks)
        jaw = blocks["jawOpen"]
        assert jaw.relative_key.name == "Basis"
        k = geo.key_names.index("jawOpen")
        np.testing.assert_allclose(_co(jaw.data), geo.vertices + geo.key_deltas[k], atol=1e-6)
        attr = mesh.attributes["fpc_landmark"]
        assert attr.domain == "POINT" and attr.data_type == "INT"
        values = np.empty(len(mesh.vertices), dtype=np.int32)
        attr.data.foreach_get("value", values)
        assert (values >= 0).sum() == 68 and set(np.unique(values)) == set(range(-1, 68))
        np.testing.assert_array_equal(values[geo.landmarks], np.arange(68))
        np.testing.assert_array_equal(landmarks.landmark_vertices(mesh), geo.landmarks)
        assert [m.name.rsplit("_", 1)[0] for m in mesh.materials] == list(sh.MATERIAL_NAMES)
        skin = mesh.materials[sh.M_SKIN]
        np.testing.assert_allclose(
            skin.diffuse_color[:3], geo.material_colors[sh.M_SKIN], atol=1e-6
        )
        bsdf = skin.node_tree.nodes["Principled BSDF"]
        np.testing.assert_allclose(
            bsdf.inputs["Base Color"].default_value[:3], geo.material_colors[sh.M_SKIN], atol=1e-6
        )
        mats = np.empty(len(mesh.polygons), dtype=np.int32)
        mesh.polygons.foreach_get("material_index", mats)
        np.testing.assert_array_equal(mats, geo.polygon_materials)
        assert all(p.use_smooth for p in mesh.polygons[:50])
    skin0 = objs[0].data.materials[sh.M_SKIN].diffuse_color[:3]
    skin1 = objs[1].data.materials[sh.M_SKIN].diffuse_color[:3]
    assert np.abs(np.subtract(skin0, skin1)).max() > 0.02


def test_landmark_attribute_round_trip_and_errors(clean_scene):
    mesh = bpy.data.meshes.new("grid")
    n = 100
    mesh.from_pydata([(i % 10, i // 10, 0) for i in range(n)], [], [])
    assert landmarks.landmark_vertices(mesh) is None
    idx = np.arange(99, 31, -1)
    landmarks.set_landmark_vertices(mesh, idx)
    np.testing.assert_array_equal(landmarks.landmark_vertices(mesh), idx)
    landmarks.set_landmark_vertices(mesh, np.arange(68))  # overwrite keeps one attribute
    np.testing.assert_array_equal(landmarks.landmark_vertices(mesh), np.arange(68))
    with pytest.raises(ValueError, match="need 68"):
        landmarks.set_landmark_vertices(mesh, np.arange(10))
    with pytest.raises(ValueError, match="distinct"):
        landmarks.set_landmark_vertices(mesh, np.zeros(68))
    with pytest.raises(ValueError, match=r"0\.\.99"):
        landmarks.set_landmark_vertices(mesh, np.arange(68) + 50)
    mesh.attributes["fpc_landmark"].data[80].value = 5  # two vertices claim landmark 5
    with pytest.raises(ValueError, match="grid.*exactly one"):
        landmarks.landmark_vertices(mesh)


def test_cli_writes_a_blend_that_loads(clean_scene, tmp_path, capsys):
    out = tmp_path / "rigs" / "sample.blend"
    assert cli.main(["sample-rig", "--out", str(out), "--identities", "2", "--seed", "5"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("sample-rig: wrote") and "2 objects" in line and "53 shape keys" in line
    assert out.is_file()
    assert sorted(p.name for p in out.parent.iterdir()) == ["sample.blend"]  # no temp files left
    bpy.ops.wm.open_mainfile(filepath=str(out))
    objs = sorted(
        (o for o in bpy.data.objects if o.name.startswith("FPC_Head_")), key=lambda o: o.name
    )
    assert [o["fpc_identity"] for o in objs] == [0, 1]
    expected = sh.build_head(sh.identity_params(2, 5)[1])
    mesh = objs[1].data
    np.testing.assert_allclose(_co(mesh.vertices), expected.vertices, atol=1e-6)
    assert len(mesh.shape_keys.key_blocks) == 1 + len(expected.key_names)
    assert all(b.value == 0.0 for b in mesh.shape_keys.key_blocks)
    np.testing.assert_array_equal(landmarks.landmark_vertices(mesh), expected.landmarks)


def test_cli_errors(tmp_path, capsys):
    assert cli.main(["sample-rig", "--out", str(tmp_path / "a.blend"), "--identities", "0"]) == 2
    assert "argument --identities: 0 is out of range: use an integer in [1, 64]" in (
        capsys.readouterr().err
    )
    assert cli.main(["sample-rig", "--out", str(tmp_path / "a.txt")]) == 2
    assert "must be a .blend" in capsys.readouterr().err
    assert cli.main(["sample-rig", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a folder")
    assert cli.main(["sample-rig", "--out", str(blocker / "a.blend")]) == 2
    assert "cannot write into" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.blend"))


def _render(scene, path) -> np.ndarray:
    import cv2

    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return cv2.imread(str(path))


def test_workbench_render_reads_as_a_face(clean_scene, tmp_path):
    """OpenCV's stock face detector finds the head; the open mouth is dark inside."""
    import math

    import cv2
    from bpy_extras.object_utils import world_to_camera_view

    obj = sample_rig.build_sample_rig(identities=2, seed=0)[0]
    scene = clean_scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "MATERIAL"
    size = 192
    scene.render.resolution_x = scene.render.resolution_y = size
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.data.lens = 85
    cam.location = (obj.location.x, -0.75, -0.01)
    cam.rotation_euler = (math.radians(90), 0, 0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    for other in scene.objects:
        other.hide_render = other.type == "MESH" and other is not obj
    detector = cv2.CascadeClassifier(cv2.data.haarcascades + "haarcascade_frontalface_default.xml")
    obj.data.shape_keys.key_blocks["jawOpen"].value = 1.0
    image = _render(scene, tmp_path / "open.png")
    faces = detector.detectMultiScale(
        cv2.equalizeHist(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)), 1.1, 3
    )
    assert len(faces) == 1
    x, y, w, h = faces[0]
    assert w > size / 3 and abs(x + w / 2 - size / 2) < size / 8
    # Project the inner-lip landmarks of the evaluated (posed) mesh.
    mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
    idx = landmarks.landmark_vertices(obj.data)
    pix = []
    for i in (62, 66, 28):
        p = world_to_camera_view(scene, cam, obj.matrix_world @ mesh.vertices[int(idx[i])].co)
        pix.append((p.x * size, (1 - p.y) * size))
    obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh_clear()
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(float)

    def patch(x: float, y: float) -> float:
        c, r = int(round(x)), int(round(y))
        return float(gray[r - 2 : r + 3, c - 2 : c + 3].mean())

    mouth_val = patch(*np.mean(pix[:2], axis=0))  # between the parted inner lips
    skin_val = patch(*pix[2])  # the nose bridge
    assert mouth_val < 0.4 * skin_val, (mouth_val, skin_val)


def test_second_build_gets_its_own_names_and_leaves_the_first_alone(clean_scene):
    first = sample_rig.build_sample_rig(identities=2, seed=0)
    before = [(_co(o.data.vertices), o.data.materials[sh.M_SKIN].diffuse_color[:]) for o in first]
    # A user object that happens to carry the first free name of build 3.
    bpy.data.objects.new("FPC_Head_01_3", None)
    second = sample_rig.build_sample_rig(identities=2, seed=4, origin=(0.0, 1.0, 0.5))
    third = sample_rig.build_sample_rig(identities=2, seed=4)
    assert [o.name for o in second] == ["FPC_Head_00_2", "FPC_Head_01_2"]
    assert [o.name for o in third] == ["FPC_Head_00_4", "FPC_Head_01_4"]
    assert [o.data.name for o in second] == ["FPC_Head_00_2", "FPC_Head_01_2"]
    assert bpy.data.collections["FPC Sample Rig 2"].objects[:] == second
    assert bpy.data.collections["FPC Sample Rig 4"].objects[:] == third
    assert "FPC Sample Rig 3" not in bpy.data.collections
    assert not [d.name for d in (*bpy.data.objects, *bpy.data.meshes, *bpy.data.materials)
                if "." in d.name]  # fmt: skip
    assert second[1].data.materials[sh.M_SKIN].name == f"{sh.MATERIAL_NAMES[sh.M_SKIN]}_01_2"
    assert tuple(second[1].location) == pytest.approx((sample_rig.SPACING, 1.0, 0.5))
    for obj, (co, skin) in zip(first, before, strict=True):
        assert obj.name in bpy.data.objects and obj.users_collection[0].name == "FPC Sample Rig"
        np.testing.assert_array_equal(_co(obj.data.vertices), co)
        assert obj.data.materials[sh.M_SKIN].diffuse_color[:] == skin
    assert sample_rig.build_names(2) == ("FPC Sample Rig 5", "_5")
    with pytest.raises(ValueError, match="at least 1"):
        sample_rig.build_sample_rig(identities=0)


def test_add_sample_rig_operator(registered):
    scene = registered
    mine = bpy.data.objects.new("MyHead", bpy.data.meshes.new("MyHead"))
    scene.collection.objects.link(mine)
    scene.cursor.location = (1.0, 0.0, 0.0)
    assert bpy.ops.fpc.add_sample_rig(identities=2, seed=3) == {"FINISHED"}
    props = scene.fpc_rig
    heads = list(bpy.data.collections["FPC Sample Rig"].objects)
    assert props.target == heads[0] and heads[0].name == "FPC_Head_00"
    assert [i.object for i in props.identities] == heads
    assert all(i.include for i in props.identities)
    assert bpy.context.view_layer.objects.active == heads[0]
    assert heads[0].location.x == pytest.approx(1.0)
    expected = sh.build_head(sh.identity_params(2, 3)[1])
    np.testing.assert_allclose(_co(heads[1].data.vertices), expected.vertices, atol=1e-6)
    assert mine.name == "MyHead" and mine.data.name == "MyHead"
    # Again: a new build with clean names; the target moves to its first head.
    props.identities[1].include = False
    assert bpy.ops.fpc.add_sample_rig(identities=1) == {"FINISHED"}
    assert props.target.name == "FPC_Head_00_2"
    names = [i.object.name for i in props.identities]
    assert names == ["FPC_Head_00_2", "FPC_Head_00", "FPC_Head_01"]
    assert [i.include for i in props.identities] == [True, True, False]  # kept the user's choice
    bpy.context.view_layer.objects.active = heads[0]
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        assert not bpy.ops.fpc.add_sample_rig.poll()  # Object Mode only
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
