"""Rendering poses and training datasets with the bpy module (64 px, Workbench)."""

from __future__ import annotations

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from strict_layout import draw_panel  # noqa: E402

from fpc.core.common.images import read_png  # noqa: E402
from fpc.core.common.progress import Cancelled  # noqa: E402
from fpc.core.rig.dataset import Dataset, DatasetError  # noqa: E402
from fpc.core.rig.spec import RigError  # noqa: E402

KEYS = ["jawOpen", "eyeBlink_L", "eyeBlink_R"]
SIZE = 64
# A black world's pixel: 0, or 2/255 from Blender 4.2's Workbench.
BLACK = 2 if bpy.app.version < (4, 3, 0) else 0


def _make_identity(
    name: str, x: float, width: float = 1.0, keys=KEYS, jaw: float = 0.25
) -> bpy.types.Object:
    """A UV sphere 'head' facing -Y with three strong shape keys and 68 front landmarks."""
    bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16, location=(x, 0.0, 0.0))
    obj = bpy.context.object
    obj.name = name
    obj.scale = (width, 1.0, 1.0)
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    moves = {
        "jawOpen": np.where(co[:, 2:3] < -0.2, [0.0, 0.0, -jaw], 0.0),
        "eyeBlink_L": np.where((co[:, 0:1] > 0.3) & (co[:, 2:3] > 0.0), [0.3, 0.0, 0.0], 0.0),
        "eyeBlink_R": np.where((co[:, 0:1] < -0.3) & (co[:, 2:3] > 0.0), [-0.3, 0.0, 0.0], 0.0),
    }
    obj.shape_key_add(name="Basis")
    for key in keys:
        block = obj.shape_key_add(name=key)
        block.value = 0.0
        block.data.foreach_set("co", (co + moves.get(key, 0.0)).astype(np.float32).ravel())
    values = np.full(len(co), -1, dtype=np.int32)
    front = np.argsort(co[:, 1], kind="stable")[:68]  # the 68 most frontal vertices
    values[front] = np.arange(68, dtype=np.int32)
    mesh.attributes.new("fpc_landmark", "INT", "POINT").data.foreach_set("value", values)
    material = bpy.data.materials.new(f"{name}_skin")
    material.diffuse_color = (0.8, 0.6, 0.5, 1.0)
    mesh.materials.append(material)
    return obj


@pytest.fixture
def two_heads(clean_scene):
    a = _make_identity("HeadA", 0.0)
    a["fpc_identity"] = 0
    b = _make_identity("HeadB", 3.0, width=1.15)
    return a, b


@pytest.fixture
def library_file(tmp_path):
    path = tmp_path / "lib.json"
    poses = [
        {"name": "neutral", "weights": {}},
        {"name": "jaw", "weights": {"jawOpen": 1.0}},
        {"name": "blink", "weights": {"eyeBlink_L": 1.0}},
    ]
    path.write_text(
        json.dumps({"format": "fpc-poses", "version": 1, "key_names": KEYS, "poses": poses})
    )
    return path


def _settings(out, library_file, **kw):
    from fpc.fpc_addon.render.dataset import DatasetSettings

    # seed 3 with no noise gives samples [blink_R], [neutral], [neutral], [jaw + blink_R]
    args = dict(out_dir=str(out), samples=4, size=SIZE, seed=3, noise=0.0, poses=str(library_file))
    args.update(kw)
    return DatasetSettings(**args)


def _check_on_face(image: np.ndarray, landmarks: np.ndarray) -> None:
    assert np.isfinite(landmarks).all()
    assert (landmarks > 0).all() and (landmarks < SIZE).all()
    px = image[landmarks[:, 1].astype(int), landmarks[:, 0].astype(int)]
    assert (px.max(axis=1) > 20).all(), "a landmark fell on the black background"


def test_render_poses_images_follow_poses_and_scene_is_restored(two_heads, tmp_path):
    from fpc.fpc_addon.render.scene import frame_camera, render_poses

    a, b = two_heads
    scene = bpy.context.scene
    engine, n_objects = scene.render.engine, len(bpy.data.objects)
    weights = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 1, 0]], dtype=np.float32)
    visible = []

    def log_visible(scene_, *args):
        visible.append(tuple(o.name for o in (a, b) if not o.hide_render))

    bpy.app.handlers.render_pre.append(log_visible)
    try:
        lm = render_poses([a, b], weights, KEYS, tmp_path, size=SIZE)
    finally:
        bpy.app.handlers.render_pre.remove(log_visible)
    assert visible == [("HeadA",)] * 4 + [("HeadB",)] * 4  # the other identity is hidden
    assert lm.shape == (2, 4, 68, 2) and lm.dtype == np.float32
    for i in range(2):
        im = [read_png(tmp_path / f"{i:02d}" / f"{t:05d}.png") for t in range(4)]
        assert im[0].shape == (SIZE, SIZE, 3)
        assert im[0][0, 0].max() <= BLACK  # black background
        np.testing.assert_array_equal(im[0], im[2])  # identical poses, identical pixels
        np.testing.assert_array_equal(lm[i, 0], lm[i, 2])
        assert np.abs(im[1].astype(int) - im[0]).sum() > 1000  # jaw open
        assert np.abs(im[3].astype(int) - im[0]).sum() > 1000  # blink
        assert lm[i, 1, :, 1].max() > lm[i, 0, :, 1].max()  # the jaw moved down (y down)
        _check_on_face(im[0], lm[i, 0])
    # each identity is framed on its own: the wider head fills the view as the other one
    # does (its camera stands further back), so its face looks narrower in height
    np.testing.assert_allclose(np.ptp(lm[1, 0, :, 0]), np.ptp(lm[0, 0, :, 0]), rtol=0.01)
    assert np.ptp(lm[1, 0, :, 1]) < np.ptp(lm[0, 0, :, 1]) / 1.05
    # one framing given for both: placed relative to each, the wider head is wider
    shared = render_poses([a, b], weights[:1], KEYS, tmp_path / "s", SIZE, camera=frame_camera(a))
    assert np.ptp(shared[1, 0, :, 0]) > np.ptp(shared[0, 0, :, 0]) * 1.05
    np.testing.assert_allclose(shared[0, 0], lm[0, 0], atol=1e-3)
    # nothing left behind: engine, objects, shape-key values, visibility
    assert scene.render.engine == engine and len(bpy.data.objects) == n_objects
    assert all(kb.value == 0.0 for kb in a.data.shape_keys.key_blocks[1:])
    assert not a.hide_render and not b.hide_render
    assert frame_camera(a).intrinsics(SIZE)["cx"] == SIZE / 2


def test_render_poses_rejects_clashing_names(two_heads, tmp_path):
    from fpc.fpc_addon.render.scene import render_poses

    with pytest.raises(ValueError, match="same file name"):
        render_poses(list(two_heads), np.zeros((2, 3)), KEYS, tmp_path, name_pattern="{:05d}.png")


def test_dataset_render_two_identities_four_samples(two_heads, tmp_path, library_file):
    from fpc.fpc_addon.render.dataset import DatasetRender

    job = DatasetRender(bpy.context.scene, _settings(tmp_path / "ds", library_file))
    assert [o.name for o in job.objects] == ["HeadA", "HeadB"]
    assert job.run() == 8
    ds = Dataset.open(tmp_path / "ds")
    assert ds.is_complete() and ds.identities == ["HeadA", "HeadB"]
    poses = ds.poses
    np.testing.assert_array_equal(poses, [[0, 0, 1], [0, 0, 0], [0, 0, 0], [1, 0, 1]])
    m = ds.manifest
    assert m["rig"]["key_names"] == KEYS and m["rig"]["mirror_pairs"] == [
        ["eyeBlink_L", "eyeBlink_R"]
    ]
    assert m["library"]["pose_names"] == ["neutral", "jaw", "blink"]
    assert m["samples"][0] == {"upper": 2, "lower": 0, "mirror_upper": True, "mirror_lower": True}
    assert m["image_size"] == SIZE and m["engine"] == "workbench" and m["seed"] == 3
    assert m["camera"]["fx"] == pytest.approx(85 / 36 * SIZE)
    lm = ds.landmarks()
    assert lm.shape == (2, 4, 68, 2) and (tmp_path / "ds" / "landmarks.npz").is_file()
    for i in range(2):
        images = [ds.load_image(i, s) for s in range(4)]
        for s in range(4):
            _check_on_face(images[s], lm[i, s])
            for t in range(s):
                same = np.array_equal(poses[s], poses[t])
                assert np.array_equal(images[s], images[t]) == same, (i, s, t)


def test_cancelled_render_resumes_with_the_rest(two_heads, tmp_path, library_file):
    from fpc.fpc_addon.render.dataset import DatasetRender

    out = tmp_path / "ds"
    first = DatasetRender(bpy.context.scene, _settings(out, library_file))
    with pytest.raises(Cancelled):
        first.run(should_cancel=lambda: first.rendered >= 3)
    assert first.rendered == 3 and len(bpy.data.objects) == 2  # camera removed on cancel
    ds = Dataset.open(out)
    assert len(ds.missing()) == 5 and not (out / "landmarks.npz").exists()
    stamps = {p: p.stat().st_mtime_ns for p in (out / "images").rglob("*.png")}
    assert len(stamps) == 3
    second = DatasetRender(bpy.context.scene, _settings(out, library_file))
    assert second.done == 3
    updates = []
    assert second.run(lambda d, t, msg: updates.append((d, t))) == 5
    assert updates[0] == (3, 8) and updates[-1] == (8, 8)
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())  # not re-rendered
    assert Dataset.open(out).is_complete()
    assert DatasetRender(bpy.context.scene, _settings(out, library_file)).run() == 0


def test_different_parameters_refuse_unless_overwrite(two_heads, tmp_path, library_file):
    from fpc.fpc_addon.render.dataset import DatasetRender

    out = tmp_path / "ds"
    DatasetRender(bpy.context.scene, _settings(out, library_file, samples=1)).run()
    with pytest.raises(DatasetError, match=r"different parameters \(.*seed.*\)"):
        DatasetRender(bpy.context.scene, _settings(out, library_file, samples=1, seed=4))
    job = DatasetRender(
        bpy.context.scene, _settings(out, library_file, samples=1, seed=4, overwrite=True)
    )
    assert len(job.pending) == 2


def test_clear_errors_for_bad_rigs(clean_scene, tmp_path, library_file):
    from fpc.fpc_addon.render.dataset import DatasetRender

    bpy.ops.mesh.primitive_cube_add()
    bpy.context.object.name = "Plain"
    with pytest.raises(RigError, match="no mesh with shape keys"):
        DatasetRender(bpy.context.scene, _settings(tmp_path / "a", library_file))
    with pytest.raises(RigError, match="Plain: has no shape keys"):
        DatasetRender(bpy.context.scene, _settings(tmp_path / "a", library_file, target="Plain"))
    _make_identity("HeadA", 0.0)
    _make_identity("Odd", 3.0, keys=["jawOpen", "eyeBlink_L"])
    job = DatasetRender(bpy.context.scene, _settings(tmp_path / "b", library_file, samples=1))
    assert [o.name for o in job.objects] == ["HeadA"]  # Odd does not match, left out
    with pytest.raises(
        RigError, match=r"Odd: shape keys do not match the target rig \(missing eyeBlink_R\)"
    ):
        DatasetRender(
            bpy.context.scene,
            _settings(tmp_path / "c", library_file, identities=["HeadA", "Odd"]),
        )
    with pytest.raises(RigError, match="identity 'Nobody': no such object"):
        DatasetRender(
            bpy.context.scene, _settings(tmp_path / "c", library_file, identities=["Nobody"])
        )


def test_cli_end_to_end_with_blend_and_open_file(two_heads, tmp_path, library_file, capsys):
    from fpc.fpc_addon.cli import main as cli

    blend = tmp_path / "heads.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    out = tmp_path / "ds"
    argv = ["render-dataset", "--out", str(out), "--samples", "2", "--size", str(SIZE)]
    argv += ["--poses", str(library_file), "--seed", "3", "--noise", "0"]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert cli.main([*argv, "--blend", str(blend)]) == 0
    assert "rendered 4 images" in capsys.readouterr().out
    ds = Dataset.open(out)
    assert ds.is_complete() and ds.identities == ["HeadA", "HeadB"]
    # No --blend: the file open in Blender (as in `blender -b FILE --python cli.py -- ...`).
    assert cli.main(argv) == 0
    assert "rendered 0 images" in capsys.readouterr().out
    assert cli.main([*argv[:-1], "0.1"]) == 2
    assert "different parameters (noise" in capsys.readouterr().err
    assert cli.main([*argv, "--blend", str(tmp_path / "missing.blend")]) == 2
    assert "missing.blend: .blend file not found" in capsys.readouterr().err
    assert cli.main([*argv, "--identities", "HeadB", "--out", str(tmp_path / "b")]) == 0
    assert Dataset.open(tmp_path / "b").identities == ["HeadB"]


def test_operator_and_panel(two_heads, tmp_path, library_file):
    import fpc

    fpc.register()
    try:
        props = bpy.context.scene.fpc_dataset
        props.output_dir = str(tmp_path / "ds")
        props.samples, props.size, props.seed, props.noise = 2, SIZE, 3, 0.0
        bpy.context.scene.fpc_rig.pose_source = "FILE"
        bpy.context.scene.fpc_rig.pose_file = str(library_file)
        assert hasattr(bpy.types, "FPC_PT_dataset")
        assert bpy.ops.fpc.render_dataset.poll()
        assert bpy.ops.fpc.render_dataset() == {"FINISHED"}
        assert Dataset.open(tmp_path / "ds").is_complete()
        from fpc.fpc_addon.render.dataset import disk_status

        assert disk_status(props.output_dir, max_age=0) == "4 of 4 images on disk"
        props.size = SIZE * 2
        with pytest.raises(RuntimeError, match="different parameters"):
            bpy.ops.fpc.render_dataset()
    finally:
        fpc.unregister()


def test_render_job_renders_one_image_per_tick_and_cancel_stops_it(
    two_heads, tmp_path, library_file
):
    """Invoked from the UI the render is a job of the registry: each timer tick renders one
    image; Cancel stops after the current one and the next run resumes."""
    import fpc

    fpc.register()
    try:
        from fpc.fpc_addon.jobs import registry
        from fpc.operators.dataset import start_render_job

        registry.IN_PLACE = False  # the timer path, as with Blender's UI

        said = []

        def report(kind, text):
            said.append(text)

        scene = bpy.context.scene
        props = scene.fpc_dataset
        props.output_dir = str(tmp_path / "ds")
        props.samples, props.size, props.seed, props.noise = 4, SIZE, 3, 0.0
        scene.fpc_rig.pose_source = "FILE"
        scene.fpc_rig.pose_file = str(library_file)
        runtime = bpy.context.window_manager.fpc_runtime

        # What invoking the operator does (the bpy module never invokes).
        assert start_render_job(bpy.context, report) == {"FINISHED"}
        assert said == ["rendering 8 images (Cancel in the panel)"]
        assert registry.is_running("dataset") and len(bpy.data.objects) == 3  # our camera
        assert not bpy.ops.fpc.render_dataset.poll()  # one render at a time
        # The bpy module runs no timers by itself: call the registry's timer directly.
        assert registry.poll_jobs() == pytest.approx(0.01)
        registry.poll_jobs()
        assert registry.JOBS["dataset"].task.done == 2
        assert bpy.ops.fpc.cancel_job(kind="dataset") == {"FINISHED"}
        assert registry.poll_jobs() is None  # no job left: the timer ends
        assert not registry.is_running("dataset") and len(bpy.data.objects) == 2  # restored
        assert runtime.job_message.startswith("Render training data cancelled at 2/8")
        assert runtime.job_level == "WARNING"
        assert len(Dataset.open(tmp_path / "ds").missing()) == 6

        assert start_render_job(bpy.context, report) == {"FINISHED"}
        assert said[-1] == "rendering 6 images (Cancel in the panel)"  # it resumes
        results = [registry.poll_jobs() for _ in range(6)]
        assert results[-1] is None and None not in results[:-1]
        assert runtime.job_message == (
            f"Render training data finished: rendered 6 images; dataset complete in "
            f"{tmp_path / 'ds'}"
        )
        assert (tmp_path / "ds" / "landmarks.npz").is_file()
    finally:
        registry.IN_PLACE = None
        fpc.unregister()


def test_panel_draws_settings_button_and_disk_status(two_heads, tmp_path):
    from types import SimpleNamespace

    import fpc

    fpc.register()
    try:
        from fpc.fpc_addon.jobs import registry
        from fpc.panels.dataset import FPC_PT_dataset

        scene = bpy.context.scene
        scene.fpc_dataset.output_dir = str(tmp_path / "nothing")
        scene.fpc_dataset.samples = 5
        context = SimpleNamespace(scene=scene)
        drawn = draw_panel(FPC_PT_dataset, context)
        assert drawn.use_property_split and not drawn.use_property_decorate
        props = drawn.props()
        assert props[:3] == ["output_dir", "samples", "size"] and "mirror_probability" in props
        assert drawn.drew("operator", operator="fpc.render_dataset", text="Render 10 Images")
        labels = drawn.labels()
        assert "HeadA" in labels and "HeadB" in labels and "no dataset yet" in labels
        task = SimpleNamespace(done=3, total=12, status_text=lambda: "Render training data: 3/12")
        registry.JOBS["dataset"] = SimpleNamespace(task=task)
        drawn = draw_panel(FPC_PT_dataset, context)
        (progress,) = drawn.find("progress")
        assert progress.get("factor") == pytest.approx(0.25)
        assert progress.get("text") == "3/12"
        assert drawn.drew("operator", operator="fpc.cancel_job", text="Cancel")
    finally:
        registry.JOBS.pop("dataset", None)
        fpc.unregister()


def test_cycles_and_a_rig_without_landmarks(clean_scene, tmp_path):
    from fpc.fpc_addon.render.scene import render_poses

    obj = _make_identity("Bare", 0.0)
    obj.data.attributes.remove(obj.data.attributes["fpc_landmark"])
    n_objects, n_lights = len(bpy.data.objects), len(bpy.data.lights)
    weights = np.zeros((1, 3), np.float32)
    lm = render_poses([obj], weights, KEYS, tmp_path, size=SIZE, name_pattern="{:05d}.png")
    assert lm.shape == (1, 1, 68, 2) and np.isnan(lm).all()
    wb = read_png(tmp_path / "00000.png")
    assert wb[SIZE // 2, SIZE // 2].max() > 20 and wb[0, 0].max() <= BLACK  # bbox framing
    render_poses(
        [obj],
        weights,
        KEYS,
        tmp_path / "cy",
        size=SIZE,
        engine="cycles",
        cycles_samples=4,
        name_pattern="{:05d}.png",
    )
    cy = read_png(tmp_path / "cy" / "00000.png")
    assert cy[SIZE // 2, SIZE // 2].max() > 20 and tuple(cy[0, 0]) == (0, 0, 0)
    assert len(bpy.data.objects) == n_objects and len(bpy.data.lights) == n_lights
    with pytest.raises(ValueError, match="engine must be one of workbench, cycles"):
        render_poses([obj], weights, KEYS, tmp_path, engine="eevee")


def test_ctrl_c_in_the_cli_keeps_finished_images(
    two_heads, tmp_path, library_file, monkeypatch, capsys
):
    from fpc.fpc_addon.cli import main as cli
    from fpc.fpc_addon.render.dataset import DatasetRender

    step = DatasetRender.step

    def interrupted(self):
        if self.rendered == 2:
            raise KeyboardInterrupt
        return step(self)

    argv = ["render-dataset", "--out", str(tmp_path / "ds"), "--samples", "2", "--size", str(SIZE)]
    argv += ["--poses", str(library_file)]
    monkeypatch.setattr(DatasetRender, "step", interrupted)
    assert cli.main(argv) == 130
    assert "resumes on the next run" in capsys.readouterr().err
    assert len(bpy.data.objects) == 2 and bpy.context.scene.camera is None  # scene restored
    assert len(Dataset.open(tmp_path / "ds").missing()) == 2
    monkeypatch.setattr(DatasetRender, "step", step)
    from fpc.core.common import progress
    from fpc.fpc_addon.cli import dataset as cmd_dataset

    firsts = []

    def recording(label, start=None):
        update = progress.cli_progress(label, start=start)

        def first_done(done, total, message):
            firsts.append(done)
            update(done, total, message)

        return first_done

    monkeypatch.setattr(cmd_dataset, "cli_progress", recording)
    assert cli.main(argv) == 0
    assert "rendered 2 images" in capsys.readouterr().out
    assert firsts[0] == 2  # the resumed run starts at 2: its ETA counts only its own images

    from fpc.core.common import outputs

    nearly_full = outputs.shutil.disk_usage(tmp_path)._replace(free=528_000)
    monkeypatch.setattr(outputs.shutil, "disk_usage", lambda _: nearly_full)
    assert cli.main(argv) == 0  # complete: nothing left to write, so no room needed
    assert "rendered 0 images" in capsys.readouterr().out
    argv[argv.index("--out") + 1] = str(tmp_path / "new")
    assert cli.main(argv) == 2  # a new dataset needs its room
    assert "new: needs about 1 MB but" in capsys.readouterr().err


def test_pose_file_given_relative_or_absolute_resumes(
    two_heads, tmp_path, library_file, monkeypatch
):
    from fpc.fpc_addon.render.dataset import DatasetRender

    out = tmp_path / "ds"
    monkeypatch.chdir(library_file.parent)
    first = DatasetRender(bpy.context.scene, _settings(out, "lib.json", samples=1))
    assert first.dataset.manifest["library"]["spec"] == str(library_file.resolve())
    for spec in (str(library_file), f"./{library_file.name}", f"../{tmp_path.name}/lib.json"):
        again = DatasetRender(bpy.context.scene, _settings(out, spec, samples=1))
        assert again.dataset.manifest == first.dataset.manifest  # accepted as a resume
    assert DatasetRender(bpy.context.scene, _settings(out, "builtin", samples=1, overwrite=True))


def _clutter(head):
    """A user's scene around the rig: a box in front of the face, a bright light, a prop
    already hidden from renders, and a mesh parented to the head (e.g. an eye)."""
    bpy.ops.mesh.primitive_cube_add(size=0.8, location=(0.0, -1.6, 0.0))
    box = bpy.context.object
    box.name = "Box"
    light = bpy.data.objects.new("UserLamp", bpy.data.lights.new("UserLamp", type="POINT"))
    light.data.energy = 5000.0
    light.location = (0.0, -3.0, 0.0)
    bpy.context.scene.collection.objects.link(light)
    bpy.ops.mesh.primitive_cube_add(size=0.2, location=(0.0, 2.0, 0.0))
    hidden = bpy.context.object
    hidden.name = "HiddenProp"
    hidden.hide_render = True
    bpy.ops.mesh.primitive_ico_sphere_add(radius=0.15, location=(0.0, 0.9, 0.0))
    eye = bpy.context.object  # behind the head: shown with it, but out of sight
    eye.name = "Eye"
    eye.parent = head
    return box, light, hidden, eye


@pytest.mark.parametrize("engine", ["workbench", "cycles"])
def test_user_objects_and_lights_are_hidden_and_restored(clean_scene, tmp_path, engine):
    from fpc.core.common.progress import Progress
    from fpc.fpc_addon.render.scene import frame_camera, render_poses

    head = _make_identity("HeadA", 0.0)
    other = _make_identity("HeadB", 3.0)
    weights = np.zeros((2, 3), np.float32)
    kw = dict(size=SIZE, engine=engine, cycles_samples=2, camera=frame_camera(head))
    render_poses([head], weights[:1], KEYS, tmp_path / "bare", name_pattern="{:05d}.png", **kw)
    bare = read_png(tmp_path / "bare" / "00000.png")
    other.shape_key_clear()  # now just a mesh, not an identity
    other.location = (0.0, -1.3, -0.5)  # covering the chin
    box, light, hidden, eye = _clutter(head)
    before = {o.name: o.hide_render for o in bpy.data.objects}
    seen = []

    def log(scene_, *args):
        seen.append({o.name for o in scene_.objects if not o.hide_render})

    bpy.app.handlers.render_pre.append(log)
    try:
        lm = render_poses(
            [head], weights[:1], KEYS, tmp_path / "busy", name_pattern="{:05d}.png", **kw
        )
        progress = Progress(2, should_cancel=lambda: True)
        with pytest.raises(Cancelled):
            render_poses([head], weights, KEYS, tmp_path / "x", progress=progress, **kw)
    finally:
        bpy.app.handlers.render_pre.remove(log)
    assert seen[0] == {"HeadA", "Eye", "FPC_RenderCamera"} | (
        {"FPC_RenderKey", "FPC_RenderFill"} if engine == "cycles" else set()
    )
    # The box and the other mesh would cover the face, the lamp would light it: all hidden.
    np.testing.assert_array_equal(read_png(tmp_path / "busy" / "00000.png"), bare)
    _check_on_face(bare, lm[0, 0])
    assert {o.name: o.hide_render for o in bpy.data.objects} == before  # also after cancel
    assert len(seen) == 2  # the cancelled call rendered one image


def _posed_landmarks(objects, framing, weights, keys):
    from fpc.fpc_addon.bpy_io.rig import set_pose
    from fpc.fpc_addon.render.scene import SceneRenderer

    out = []
    with SceneRenderer(objects, framing, SIZE) as renderer:
        for i, obj in enumerate(objects):
            renderer.show(i)
            for w in weights:
                set_pose(obj, w, keys)
                bpy.context.view_layer.update()
                out.append(renderer.project_landmarks(i))
    return np.stack(out)


def _inside(lm: np.ndarray, margin: float) -> bool:
    return bool(np.isfinite(lm).all() and lm.min() >= margin and lm.max() <= SIZE - margin)


def test_framing_keeps_a_wide_open_jaw_in_the_image(clean_scene, tmp_path, library_file):
    from fpc.fpc_addon.render.dataset import DatasetRender
    from fpc.fpc_addon.render.scene import frame_camera

    head = _make_identity("HeadA", 0.0, jaw=1.0)
    framing = frame_camera(head)
    lm = _posed_landmarks([head], framing, np.eye(3, dtype=np.float32), KEYS)
    assert _inside(lm, 0.05 * SIZE), (lm[..., 1].min(), lm[..., 1].max())
    neutral = _posed_landmarks([head], framing, np.zeros((1, 3), np.float32), KEYS)
    assert np.ptp(neutral[0, :, 0]) > 0.3 * SIZE  # still a face-filling view
    # Library poses inside the per-key extremes do not change it; bad shapes are refused.
    same = frame_camera(head, poses=np.eye(3, dtype=np.float32) * 0.5, key_names=KEYS)
    np.testing.assert_allclose(np.array(same.matrix_object), np.array(framing.matrix_object))
    with pytest.raises(ValueError, match="poses have 2 columns for 3 keys"):
        frame_camera(head, poses=np.zeros((1, 2)), key_names=KEYS)
    # The dataset uses the same framing for every image (and as other tools get it).
    job = DatasetRender(bpy.context.scene, _settings(tmp_path / "ds", library_file, samples=1))
    assert job.dataset.manifest["camera"]["matrix_object"] == pytest.approx(
        np.array(framing.matrix_object), abs=1e-6
    )


def test_sample_rig_jaw_open_stays_inside(clean_scene):
    sample_rig = pytest.importorskip("fpc.fpc_addon.bpy_io.sample_rig")
    from fpc.fpc_addon.bpy_io import rig as rig_io
    from fpc.fpc_addon.render.scene import frame_camera

    head = sample_rig.build_sample_rig(identities=1)[0]
    keys = rig_io.shape_key_names(head)
    weights = np.zeros((2, len(keys)), np.float32)
    weights[1, keys.index("jawOpen")] = 1.0
    lm = _posed_landmarks([head], frame_camera(head), weights, keys)
    assert _inside(lm, 0.05 * SIZE)
    assert lm[1, 8, 1] > lm[0, 8, 1] + 1.0  # the chin moved down


@pytest.mark.parametrize("engine", ["workbench", "cycles"])
def test_ict_rig_eyes_show_pupil_iris_and_white(clean_scene, shared_data, tmp_path, engine):
    """Close-up of an ICT eye (bench/ict_rig.py): dark pupil, grey iris, light sclera."""
    import math
    import sys

    from mathutils import Euler, Matrix, Vector

    from fpc.fpc_addon.render.scene import CameraFraming, basis_coords, render_poses
    from fpc.tests.conftest import REPO

    sys.path.insert(0, str(REPO / "bench"))
    try:
        import ict_rig
    finally:
        sys.path.remove(str(REPO / "bench"))
    npz = ict_rig.find_npz(shared_data)
    if npz is None:
        pytest.skip("ICT-FaceKit rig not in the shared data")
    # The second identity alone: its first image also shows fresh meshes render at once.
    head = ict_rig.build_ict_identities(npz, 2)[1]
    mesh = head.data
    eye_slots = [i for i, m in enumerate(mesh.materials) if "Iris" in m.name or "Pupil" in m.name]
    slots = np.empty(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("material_index", slots)
    verts = sorted({v for p in mesh.polygons if p.material_index in eye_slots for v in p.vertices})
    co = basis_coords(head)[verts]
    co = co[co[:, 0] > 0]  # the eye on +X
    front = co[co[:, 1] < co[:, 1].min() + 0.001].mean(axis=0)  # the middle of the cornea
    view = Matrix.Translation(Vector((front[0], front[1] - 0.25, front[2])))
    framing = CameraFraming(
        view @ Euler((math.pi / 2, 0, 0)).to_matrix().to_4x4(), lens_mm=300.0, clip_end=2.0
    )
    keys = [kb.name for kb in mesh.shape_keys.key_blocks[1:]]
    render_poses(
        [head], np.zeros((1, len(keys)), np.float32), keys, tmp_path, size=SIZE,
        engine=engine, camera=framing, cycles_samples=8, name_pattern="{:05d}.png",
    )  # fmt: skip
    grey = read_png(tmp_path / "00000.png").astype(float).mean(axis=2)
    px_per_cm = SIZE / 3.0  # the view is 0.25 m * 36 / 300 = 3 cm wide
    c = SIZE // 2

    def ring(r_cm: float) -> float:  # brightest of the two points left/right of the pupil
        d = int(round(r_cm * px_per_cm))
        return max(grey[c - 1 : c + 2, c - d].mean(), grey[c - 1 : c + 2, c + d].mean())

    pupil, iris, white = grey[c - 1 : c + 2, c - 1 : c + 2].mean(), ring(0.4), ring(0.75)
    assert pupil + 30 < iris < white - 15 and white > 90, (pupil, iris, white)


def test_background_job_eta_ignores_units_done_before_a_resume(monkeypatch):
    """fpc_addon.jobs reads the "start" that cli_progress sends for a resumed render."""
    from fpc.core.common.progress import PROGRESS_PREFIX
    from fpc.fpc_addon.jobs import runner as jobs

    job = jobs.Job("Render", [])
    job.started = 0.0
    monkeypatch.setattr(jobs.time, "monotonic", lambda: 10.0)
    payload = {"label": "r", "done": 95, "total": 100, "message": "", "start": 90}
    job._lines.put(PROGRESS_PREFIX + json.dumps(payload))
    assert job.poll() is None
    assert job.status_text() == "Render: 95/100 (95%), ETA 0:10"  # 10 s for 5, 5 to go
