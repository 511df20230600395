"""Finding a rig's landmark vertices from a front render (Workbench, the face mesh)."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from face_mesh_marks import needs_mediapipe  # noqa: E402

from fpc.core.rig.spec import RigError  # noqa: E402
from fpc.fpc_addon.bpy_io import landmarks  # noqa: E402
from fpc.fpc_addon.bpy_io.sample_rig import build_sample_rig  # noqa: E402
from fpc.fpc_addon.render import landmark_finder  # noqa: E402

pytestmark = needs_mediapipe

GROUPS = {"eyes": range(36, 48), "nose": range(27, 36), "lips": range(48, 68)}


def test_the_sample_heads_landmarks_are_found_near_its_own_marks(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    heads = build_sample_rig(identities=2)
    marked = landmarks.landmark_vertices(heads[0].data)
    for head in heads:
        landmarks.clear_landmarks(head.data)  # a rig as a user brings it
    assert landmark_finder.face_points(heads[0]) is None  # a head: its whole box is framed
    found = landmark_finder.find_landmarks(heads[0], size=512)
    vertices = found.placement.vertices
    assert vertices.shape == (68,) and len(set(vertices.tolist())) == 68
    # each vertex projects near the point the face mesh read (the mesh is coarse)
    assert np.median(found.placement.relative_residual()) < 0.04
    co = np.array([v.co for v in heads[0].data.vertices])
    iod = np.linalg.norm(co[marked[45]] - co[marked[36]])
    apart = np.linalg.norm(co[vertices] - co[marked], axis=1) / iod
    for group, rows in GROUPS.items():  # the jaw line and brows are placed otherwise
        assert np.median(apart[list(rows)]) < 0.12, group
    # the inner lips' upper and lower points are on different lips: the jaw takes the lower
    keys = heads[0].data.shape_keys.key_blocks
    drop = np.array([v.co.z for v in keys["jawOpen"].data]) - co[:, 2]
    iod_drop = (drop[vertices[62]] - drop[vertices[66]]) / iod
    assert iod_drop > 0.1
    assert "68 landmarks found" in found.summary()
    assert found.preview(tmp_path / "preview.png").stat().st_size > 1000
    assert landmark_finder.apply_landmarks(heads, vertices) == []
    for head in heads:  # the same topology: the same vertices on every identity
        np.testing.assert_array_equal(landmarks.landmark_vertices(head.data), vertices)


def test_a_face_on_a_body_is_framed_alone():
    """A character whose face keys live on a whole-body mesh: framed whole, its face is
    too small for the face mesh; framed on what the keys move, it is found."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    head = build_sample_rig(identities=1)[0]
    marked = landmarks.landmark_vertices(head.data)
    landmarks.clear_landmarks(head.data)
    co = np.array([v.co for v in head.data.vertices])
    lo, hi = co.min(0), co.max(0)
    bpy.ops.mesh.primitive_cylinder_add(
        radius=0.2, depth=1.5, location=((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] - 0.74)
    )
    body = bpy.context.object
    with bpy.context.temp_override(
        active_object=head, object=head, selected_editable_objects=[head, body]
    ):
        bpy.ops.object.join()
    assert len(head.data.vertices) > len(co)
    # posed by an armature: the figure stands 0.3 higher than its mesh at rest
    skeleton = bpy.data.objects.new("Skeleton", bpy.data.armatures.new("Skeleton"))
    bpy.context.scene.collection.objects.link(skeleton)
    bpy.context.view_layer.objects.active = skeleton
    bpy.ops.object.mode_set(mode="EDIT")
    bone = skeleton.data.edit_bones.new("root")
    bone.head, bone.tail = (0.0, 0.0, 0.0), (0.0, 0.0, 0.5)
    bpy.ops.object.mode_set(mode="OBJECT")
    head.vertex_groups.new(name="root").add(range(len(head.data.vertices)), 1.0, "REPLACE")
    head.modifiers.new("Armature", "ARMATURE").object = skeleton
    skeleton.pose.bones["root"].location = (0.0, 0.3, 0.0)  # along the bone: world +Z
    bpy.context.view_layer.update()
    face = landmark_finder.face_points(head)
    assert face is not None and np.ptp(face[:, 2]) < 0.25 * (hi[2] - lo[2] + 1.5)
    assert face[:, 2].mean() > (lo[2] + hi[2]) / 2 + 0.2  # where the armature put it
    vertices = landmark_finder.find_landmarks(head, size=512).placement.vertices
    iod = np.linalg.norm(co[marked[45]] - co[marked[36]])
    apart = np.linalg.norm(co[vertices] - co[marked], axis=1) / iod  # the head's own indices
    for group, rows in GROUPS.items():
        assert np.median(apart[list(rows)]) < 0.12, group


def test_a_mesh_without_a_face_is_refused_with_the_manual_way():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16)
    sphere = bpy.context.object
    sphere.shape_key_add(name="Basis")
    sphere.shape_key_add(name="jawOpen")
    with pytest.raises(RigError, match="found no face.*Assign"):
        landmark_finder.find_landmarks(sphere, size=256)
    bpy.ops.mesh.primitive_cube_add()
    with pytest.raises(RigError, match="fewer than 68 vertices"):
        landmark_finder.find_landmarks(bpy.context.object)


def test_find_landmarks_command_and_the_panels_button(registered, tmp_path, capsys):
    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig
    from fpc.fpc_addon.cli import main as cli
    from fpc.operators.rig import FPC_OT_find_landmarks, landmark_job_files

    blend = tmp_path / "rig.blend"
    heads = [o.name for o in save_sample_rig(blend, identities=2)]
    # the rig has its landmarks: refused unless replaced, and --blend is never written
    out = tmp_path / "found.blend"
    assert cli.main(["find-landmarks", "--blend", str(blend), "--out", str(out)]) == 2
    assert "has 68 landmarks already; pass --replace" in capsys.readouterr().err
    assert cli.main(["find-landmarks", "--blend", str(blend)]) == 2
    assert "give --out, --json or --preview" in capsys.readouterr().err

    # the Rig panel's button: the worker's command, then the result applied to the open file
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    target = bpy.data.objects[heads[0]]
    scene.fpc_rig.target = target
    argv = FPC_OT_find_landmarks.job_argv(None, bpy.context)
    assert argv[:5] == ["find-landmarks", "--blend", str(blend), "--target", target.name]
    assert cli.main(argv) == 0  # what the worker runs (here it reopens the file)
    printed = capsys.readouterr().out
    assert "68 landmarks found" in printed and "wrote" in printed
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    target = scene.fpc_rig.target = bpy.data.objects[heads[0]]
    vertices_path, preview_path = landmark_job_files(target)
    assert vertices_path.is_file() and preview_path.is_file()
    for head in bpy.data.objects:
        if head.type == "MESH":
            landmarks.clear_landmarks(head.data)
    message = FPC_OT_find_landmarks.job_finished(scene, None)
    assert "68 landmarks found on 2 objects" in message
    found = landmarks.landmark_vertices(target.data)
    assert found is not None and len(set(found.tolist())) == 68
    assert bpy.data.images.get("FPC Landmarks Preview") is not None

    # a mesh edited since (another vertex count) is refused with the fix
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_uv_sphere_add()
    with pytest.raises(RigError, match="find them again"):
        landmark_finder.load_vertices(vertices_path, bpy.context.object)

    # --out writes a new .blend with the landmarks on every identity
    written = tmp_path / "written.blend"
    assert (
        cli.main(["find-landmarks", "--blend", str(blend), "--out", str(written), "--replace"]) == 0
    )
    assert "landmarks on 2 objects" in capsys.readouterr().out
    bpy.ops.wm.open_mainfile(filepath=str(written))
    for name in heads:
        assert landmarks.marked_count(bpy.data.objects[name].data) == 68
