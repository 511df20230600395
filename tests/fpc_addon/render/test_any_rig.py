"""Any rig a user brings: identities anywhere in the scene, each framed on its own, and a
render whose landmarks leave the image refused (64 px, Workbench)."""

from __future__ import annotations

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from any_rig import KEYS, head, users_rig  # noqa: E402

from fpc.core.common.images import read_png  # noqa: E402
from fpc.core.rig.dataset import Dataset  # noqa: E402

SIZE = 64
ATTACHED = {"Target": {"Eye_L", "Eye_R", "Teeth"}}


def _library(path, poses):
    path.write_text(json.dumps({"format": "fpc-poses", "version": 1, "poses": poses}))
    return str(path)


@pytest.fixture
def lib(tmp_path):
    return _library(
        tmp_path / "lib.json",
        [
            {"name": "neutral", "weights": {}},
            {"name": "jaw", "weights": {"jawOpen": 1.0}},
            {"name": "blink", "weights": {"eyeBlink_L": 1.0, "eyeBlink_R": 1.0}},
        ],
    )


def _settings(out, poses, **kw):
    from fpc.fpc_addon.render.dataset import DatasetSettings

    args = dict(out_dir=str(out), samples=2, size=SIZE, seed=1, noise=0.0, poses=poses)
    return DatasetSettings(**{**args, **kw})


def test_every_identity_of_a_users_rig_is_framed_on_its_own(clean_scene, tmp_path, lib):
    from bpy_extras.object_utils import world_to_camera_view

    from fpc.fpc_addon.render.dataset import DatasetRender

    rig = users_rig()
    seen, reference = [], []

    teeth = bpy.data.objects["Teeth"].data.shape_keys.key_blocks["jawOpen"]
    teeth_jaw = []

    def log(scene, *args):  # what is visible, and Blender's own projection of the landmarks
        shown = {o.name for o in scene.objects if not o.hide_render}
        seen.append(shown)
        teeth_jaw.append(teeth.value)
        (name,) = shown & set(rig)
        obj = rig[name]
        ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mesh = ev.to_mesh()
        values = np.empty(len(mesh.vertices), np.int32)
        mesh.attributes["fpc_landmark"].data.foreach_get("value", values)
        rows = [int(np.flatnonzero(values == k)[0]) for k in range(68)]
        pts = [
            world_to_camera_view(scene, scene.camera, ev.matrix_world @ mesh.vertices[v].co)
            for v in rows
        ]
        reference.append([(p.x * SIZE, (1 - p.y) * SIZE) for p in pts])
        ev.to_mesh_clear()

    job = DatasetRender(bpy.context.scene, _settings(tmp_path / "ds", lib))
    assert [o.name for o in job.objects] == list(rig)
    bpy.app.handlers.render_pre.append(log)
    try:
        assert job.run() == 10
    finally:
        bpy.app.handlers.render_pre.remove(log)
    ds = Dataset.open(tmp_path / "ds")
    lm = ds.landmarks()
    # The teeth (a child with the rig's keys) are no identity: they follow the target's pose.
    assert teeth_jaw[:2] == pytest.approx(ds.poses[:, 0].tolist()) and teeth.value == 0.0
    assert ds.poses[:, 0].max() > 0.5  # a sample opens the jaw
    # Landmarks computed by FPC are Blender's projection of the rendered mesh.
    np.testing.assert_allclose(lm.reshape(-1, 68, 2), np.array(reference), atol=0.01)
    for i, name in enumerate(rig):
        shown = seen[i * 2]
        assert shown == {name, "FPC_RenderCamera"} | ATTACHED.get(name, set()), name
        for s in range(2):
            points = lm[i, s]
            assert (points > 0.05 * SIZE).all() and (points < 0.95 * SIZE).all(), (name, s)
            span = np.ptp(points, axis=0).max()
            assert 0.3 * SIZE < span < 0.85 * SIZE, (name, s, span)  # heads of any size
            image = ds.load_image(i, s)
            face = (image.max(axis=2) > 20).mean()
            assert 0.25 < face < 0.95, (name, s, face)
            centre = points.mean(axis=0)
            assert np.abs(centre - SIZE / 2).max() < 0.15 * SIZE, (name, s, centre)
    # The target's eyes (separate child objects, blue) are in its image and nobody else's.
    blue = [
        (ds.load_image(i, 0)[..., 2].astype(int) - ds.load_image(i, 0)[..., 0] > 80).sum()
        for i in range(5)
    ]
    assert blue[0] > 10 and blue[1:] == [0, 0, 0, 0], blue
    # The contact sheet shows it: one row per identity, every landmark drawn inside (green).
    from fpc.core.rig.dataset_sheet import INSIDE, OUTSIDE, write_framing_sheet

    sheet = read_png(write_framing_sheet(ds, tmp_path / "framing.png", columns=2))
    assert sheet.shape[0] > 5 * SIZE and sheet.shape[1] > 2 * SIZE
    green = (sheet == INSIDE).all(axis=2).sum()
    assert green > 5 * 2 * 30 and not (sheet == OUTSIDE).all(axis=2).any()
    # Every identity's camera is in the manifest, relative to that identity.
    cams = [x["camera"]["matrix_object"] for x in ds.manifest["identities"]]
    assert len({json.dumps(c) for c in cams}) == 5
    assert ds.manifest["camera"]["matrix_object"] == cams[0]


def test_one_framing_shared_by_all_is_refused_where_it_misses_a_head(clean_scene, tmp_path):
    """The issue's case: the target's camera applied to a head whose origin is elsewhere."""
    from fpc.fpc_addon.render.framing import FramingError
    from fpc.fpc_addon.render.scene import frame_camera, render_poses

    rig = users_rig()
    objects = [rig["Target"], rig["Applied"]]
    weights = np.zeros((1, len(KEYS)), np.float32)
    with pytest.raises(
        FramingError,
        match=r"^Applied, 00000\.png: 68 of 68 landmarks fall outside the 64 px image \(x \d+",
    ):
        render_poses(
            objects,
            weights,
            KEYS,
            tmp_path,
            SIZE,
            camera=frame_camera(rig["Target"]),
            check_frame=True,
        )
    assert (tmp_path / "00" / "00000.png").is_file()  # the target rendered
    assert not (tmp_path / "01").exists()  # nothing written for the head out of view
    lm = render_poses(objects, weights, KEYS, tmp_path / "own", SIZE, check_frame=True)
    assert ((lm > 0) & (lm < SIZE)).all()


def test_a_pose_beyond_the_framing_is_an_error_naming_identity_and_pose(clean_scene, tmp_path):
    from fpc.fpc_addon.render.dataset import DatasetRender
    from fpc.fpc_addon.render.framing import FramingError

    keys = ["jawLeft", "mouthLeft"]  # each alone is framed; both together leave the view
    obj = head("Wide", keys=keys, shift=0.9)
    poses = _library(
        tmp_path / "lib.json",
        [
            {"name": "left", "weights": {"jawLeft": 1.0}},
            {"name": "far", "weights": dict.fromkeys(keys, 1.0)},
        ],
    )
    settings = _settings(tmp_path / "ds", poses, samples=4, seed=2, mirror_probability=0.0)
    # Seed 2 draws 'far' (lower half) for sample 2 only, after two framed samples.
    message = "identity 0 'Wide', sample 2 (upper 'left', lower 'far'): "
    # A head posed in numpy is checked for every sample before anything is written ...
    with pytest.raises(FramingError) as err:
        DatasetRender(bpy.context.scene, settings)
    assert str(err.value).startswith(message)
    assert "landmarks fall outside the 64 px image" in str(err.value)
    assert not (tmp_path / "ds").exists()
    # ... one that Blender must evaluate (modifiers) image by image, before each render.
    obj.modifiers.new("Noop", "DISPLACE").strength = 0.0
    job = DatasetRender(bpy.context.scene, settings)
    assert [r["lower"] for r in job.recipes] == [0, 0, 1, 0]
    with pytest.raises(FramingError) as err:
        job.run()
    assert str(err.value).startswith(message)
    ds = Dataset.open(tmp_path / "ds")
    assert not ds.image_path(0, 2).exists()  # no sample made of it
    assert ds.count_finished() == 2
    assert len(bpy.data.objects) == 1 and obj.hide_render is False  # scene restored


def test_identity_in_a_collection_hidden_from_renders_is_shown(clean_scene, tmp_path):
    from fpc.core.rig.spec import RigError
    from fpc.fpc_addon.render.scene import render_poses

    obj = head("Hidden")
    coll = bpy.data.collections.new("Heads")
    bpy.context.scene.collection.children.link(coll)
    bpy.context.scene.collection.objects.unlink(obj)
    coll.objects.link(obj)
    coll.hide_render = True
    weights = np.zeros((1, len(KEYS)), np.float32)
    render_poses([obj], weights, KEYS, tmp_path, SIZE, name_pattern="{:05d}.png")
    assert (read_png(tmp_path / "00000.png").max(axis=2) > 20).mean() > 0.25  # not black
    assert coll.hide_render is True  # restored
    bpy.context.view_layer.layer_collection.children["Heads"].exclude = True
    with pytest.raises(
        RigError, match=r"Hidden: its collection \(Heads\) is excluded from view layer"
    ):
        render_poses([obj], weights, KEYS, tmp_path / "x", SIZE, name_pattern="{:05d}.png")


def test_identities_disabled_in_viewports_render_and_frame_as_shown(clean_scene, tmp_path):
    """Heads switched off in the viewport (the monitor icon, to declutter a scene of many
    identities) rendered black before; they are evaluated and rendered as if shown."""
    from fpc.fpc_addon.render.scene import frame_camera, render_poses

    rig = users_rig()
    objects = [rig["Turned"], rig["Parented"]]  # a subdivided head and a parented one
    weights = np.zeros((1, len(KEYS)), np.float32)
    shown = render_poses(objects, weights, KEYS, tmp_path / "shown", SIZE)
    cameras = [np.array(frame_camera(o).matrix_object) for o in objects]
    for obj in objects:
        obj.hide_viewport = True
    bpy.data.objects["HeadRoot"].hide_viewport = True
    np.testing.assert_allclose(
        [np.array(frame_camera(o).matrix_object) for o in objects], cameras, atol=1e-6
    )
    hidden = render_poses(objects, weights, KEYS, tmp_path / "hidden", SIZE, check_frame=True)
    np.testing.assert_allclose(hidden, shown, atol=1e-3)
    for i in range(2):
        image = read_png(tmp_path / "hidden" / f"{i:02d}" / "00000.png")
        np.testing.assert_array_equal(
            image, read_png(tmp_path / "shown" / f"{i:02d}" / "00000.png")
        )  # the same pixels (also for the subdivided head: subdivision on the CPU)
        assert (image.max(axis=2) > 20).mean() > 0.25
    assert all(o.hide_viewport for o in objects)  # restored


def test_numpy_projection_follows_parents_and_falls_back_for_modifiers(clean_scene):
    """project_landmarks (no render) gives the rendered landmarks for every placement."""
    from fpc.fpc_addon.render import library

    rig = users_rig()
    objects = list(rig.values())
    w = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 1]], np.float32)
    fast = library.project_landmarks(objects, w, KEYS, SIZE)
    slow = library._project_evaluated(objects, w, KEYS, SIZE, None)
    np.testing.assert_allclose(fast, slow, atol=1e-3)
    assert ((fast > 0) & (fast < SIZE)).all()
    assert (fast[:, 1, :, 1].max(axis=1) > fast[:, 0, :, 1].max(axis=1) + 1).all()  # jaw down
    # The subdivision is applied at its render level (the viewport's is 0).
    from fpc.fpc_addon.render.scene import frame_camera

    turned, sub = rig["Turned"], rig["Turned"].modifiers["Subdivision"]
    framing = frame_camera(turned)
    subdivided = library.project_landmarks([turned], w[:1], KEYS, SIZE, framing)
    np.testing.assert_allclose(subdivided[0], fast[1, :1], atol=1e-3)
    sub.show_render = False
    coarse = library.project_landmarks([turned], w[:1], KEYS, SIZE, framing)
    assert np.abs(coarse - subdivided).max() > 0.05


def test_animated_and_driven_shape_keys_render_the_training_pose(clean_scene, tmp_path):
    """A rig with an Action on its shape keys (after Apply Animation) and a driver."""
    from fpc.fpc_addon.render.scene import render_poses

    obj = head("Animated")
    keys = obj.data.shape_keys
    jaw = keys.key_blocks["jawOpen"]
    jaw.value = 1.0
    jaw.keyframe_insert("value", frame=1)
    jaw.value = 0.0
    driver = keys.key_blocks["eyeBlink_L"].driver_add("value").driver
    driver.expression = "1.0"
    action = keys.animation_data.action
    weights = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0]], np.float32)
    lm = render_poses([obj], weights, KEYS, tmp_path, SIZE, name_pattern="{:05d}.png")
    images = [read_png(tmp_path / f"{t:05d}.png") for t in range(3)]
    np.testing.assert_array_equal(images[0], images[2])
    assert np.abs(images[1].astype(int) - images[0]).sum() > 500  # the jaw opens only in 1
    assert lm[0, 1, :, 1].max() > lm[0, 0, :, 1].max() + 1
    neutral = render_poses([head("Plain")], weights[:1], KEYS, tmp_path / "p", SIZE)
    np.testing.assert_allclose(lm[0, 0], neutral[0, 0], atol=1e-3)  # no blink from the driver
    assert keys.animation_data.action == action and not keys.animation_data.drivers[0].mute
