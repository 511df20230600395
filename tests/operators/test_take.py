"""Blender side of the take step: add_take, the preprocess job's command, preview, overrides."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_media import FRAMES, write_take_video

bpy = pytest.importorskip("bpy")

from strict_layout import StrictLayout, draw_panel  # noqa: E402


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("take_blender") / "actor.avi"
    write_take_video(path)
    return path


def test_add_take_sets_fps_range_and_camera_background(registered, video):
    scene = registered
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    assert bpy.ops.fpc.add_take(filepath=str(video)) == {"FINISHED"}
    assert scene.render.fps == 25 and scene.render.fps_base == pytest.approx(1.0)
    assert (scene.frame_start, scene.frame_end) == (1, FRAMES)
    clip = bpy.data.movieclips[video.name]
    background = cam.data.background_images[0]
    assert background.source == "MOVIE_CLIP" and background.clip == clip
    assert cam.data.show_background_images
    assert scene.fpc_take.video == str(video)
    with pytest.raises(RuntimeError, match="not found"):
        bpy.ops.fpc.add_take(filepath=str(video.parent / "missing.mp4"))
    junk = video.parent / "junk.mp4"
    junk.write_bytes(b"not a video" * 20)
    with pytest.raises(RuntimeError, match="junk.mp4: the video has no readable frames"):
        bpy.ops.fpc.add_take(filepath=str(junk))
    assert "junk.mp4" not in bpy.data.movieclips
    assert scene.fpc_take.video == str(video)  # the failed load changed nothing


def test_add_take_from_an_image_sequence(registered, tmp_path):
    import cv2

    for i in range(4):
        cv2.imwrite(str(tmp_path / f"shot_{i:03d}.png"), np.full((32, 32, 3), 40 * i, np.uint8))
    assert bpy.ops.fpc.add_take(filepath=str(tmp_path / "shot_000.png")) == {"FINISHED"}
    assert registered.fpc_take.video == str(tmp_path)  # FPC reads the whole folder
    assert registered.frame_end == 4


def _draw_panel(scene) -> StrictLayout:
    from types import SimpleNamespace

    from fpc.panels.take import FPC_PT_take

    return draw_panel(FPC_PT_take, SimpleNamespace(scene=scene))


def test_panel_draws_take_status(registered, video, tmp_path):
    from synthetic_media import preprocess_haar

    from fpc.fpc_addon.props import take as props_take

    scene = registered
    assert "Add the actor's video to start" in _draw_panel(scene).labels()
    scene.fpc_take.video = str(video)
    scene.fpc_take.take_path = str(tmp_path / "panel.fpctake")
    assert "Not preprocessed yet" in _draw_panel(scene).labels()
    preprocess_haar(video, scene.fpc_take.take_path)
    # draw() reads the disk once per take folder: the take written behind its back shows
    # only after what a finished preprocessing job does, forgetting the cached take.
    assert "Not preprocessed yet" in _draw_panel(scene).labels()
    props_take.forget_takes()
    scene.frame_set(2)
    drawn = _draw_panel(scene)
    texts = drawn.labels()
    assert f"Faces {FRAMES - 1}/{FRAMES}, filled 1, missing 0" in texts
    assert any(t and t.startswith("Landmarks: estimated") for t in texts)
    assert "frame 1: detected" in texts
    operators = drawn.operators()
    assert "fpc.preprocess_take" in operators and "fpc.set_take_crop" in operators


def test_preprocess_job_command_line(registered, video, tmp_path):
    from fpc.operators.take import FPC_OT_preprocess_take

    props = registered.fpc_take
    props.video = str(video)
    props.take_path = str(tmp_path / "t.fpctake")
    props.helmet = True
    props.margin = 7
    props.every = 3

    class Ctx:
        scene = registered

    argv = FPC_OT_preprocess_take.job_argv(None, Ctx)
    assert argv == [
        "preprocess",
        "--video",
        str(video.resolve()),
        "--out",
        str((tmp_path / "t.fpctake").resolve()),
        "--margin",
        "7",
        "--helmet",
        "--every",
        "3",
        "--face",
        "largest",
    ]
    props.actor, props.actor_number = "number", 2  # the second face from the left
    assert FPC_OT_preprocess_take.job_argv(None, Ctx)[-2:] == ["--face", "2"]
    props.video = str(tmp_path / "gone.mp4")
    with pytest.raises(ValueError, match="gone.mp4: video not found"):
        FPC_OT_preprocess_take.job_argv(None, Ctx)


def test_preview_and_crop_override(registered, video, tmp_path):
    from synthetic_media import preprocess_haar

    from fpc.fpc_addon.props import take as props_take

    scene = registered
    props = scene.fpc_take
    props.video = str(video)
    props.take_path = str(tmp_path / "p.fpctake")
    preprocess_haar(video, props.take_path)
    props_take.forget_takes()  # as a finished preprocessing job does
    scene.frame_set(3)  # the frame_change_post handler draws the preview
    # The status is on the window manager (not saved in, nor dirtying, the file).
    assert bpy.context.window_manager.fpc_runtime.take_preview_status == "frame 2: detected"
    assert not hasattr(scene, "fpc_take_status")
    image = bpy.data.images[props_take.PREVIEW_NAME]
    pixels = np.empty(256 * 256 * 4, np.float32)
    image.pixels.foreach_get(pixels)
    rgb = pixels.reshape(256, 256, 4)[::-1, :, :3]
    assert rgb.max() > 0.5 and rgb.std() > 0.05  # a face, not a blank image
    assert bpy.ops.fpc.set_take_crop(box=(10, 10, 150, 150)) == {"FINISHED"}
    take = props_take.open_take(scene)
    assert np.allclose(take.crop_boxes, [10, 10, 150, 150]) and take.overrides["crop"]
    assert bpy.ops.fpc.clear_take_overrides() == {"FINISHED"}
    assert "crop" not in props_take.open_take(scene).overrides
