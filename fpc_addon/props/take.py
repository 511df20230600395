"""Scene settings of the take step (``bpy.types.Scene.fpc_take``) and the take preview.

The preview is a 256 px image ``"FPC Take Preview"`` in ``bpy.data.images``: the
current frame's face crop with the region mask outlines, refreshed by a
``frame_change_post`` handler. The panel shows it through the image's preview icon;
it can also be opened in an Image Editor.
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np

from ...core.common.images import has_opencv
from . import ui_cache
from .runtime import runtime

# The preview decodes video frames and draws masks with OpenCV inside Blender itself,
# so unlike preprocessing it cannot move to the worker Python.
PREVIEW_NEEDS_OPENCV = "Take preview needs OpenCV, which this Blender's Python lacks"

PREVIEW_NAME = "FPC Take Preview"
PREVIEW_SIZE = 256

# Video readers of open takes by take folder (the takes themselves are in ui_cache).
_READERS: dict[str, object] = {}
_TOPIC = "take"


class FPC_PG_take(bpy.types.PropertyGroup):
    """The recorded take: its video, where its preprocessed cache lives, and how to make it."""

    video: bpy.props.StringProperty(
        name="Video",
        description="Video file or image folder of the actor's performance",
        default="",
        subtype="FILE_PATH",
    )
    take_path: bpy.props.StringProperty(
        name="Take Folder",
        description="Preprocessed take (.fpctake folder); empty: <video name>.fpctake next to the .blend",
        default="",
        subtype="DIR_PATH",
    )
    start_frame: bpy.props.IntProperty(
        name="Start Frame",
        description="Scene frame showing the take's first frame",
        default=1,
    )
    helmet: bpy.props.BoolProperty(
        name="Helmet Camera",
        description="The camera is fixed to the head: one crop and one set of masks for the whole take",
        default=False,
    )
    face_model: bpy.props.StringProperty(
        name="Face Model",
        description="Optional: YuNet .onnx, FacemarkLBF .yaml or dlib .dat instead of the default face mesh",
        default="",
        subtype="FILE_PATH",
    )
    margin: bpy.props.FloatProperty(
        name="Mask Margin",
        description="Pixels (of the 256 px crop) by which the mouth and eye masks grow",
        default=10.0,
        min=0.0,
        max=64.0,
        subtype="PIXEL",
    )
    every: bpy.props.IntProperty(
        name="Detect Every",
        description="Run the face detector on every N-th frame (0: automatic)",
        default=0,
        min=0,
    )
    actor: bpy.props.EnumProperty(
        name="Actor",
        description="Which face is the actor when the video shows several: FPC starts with it "
        "and follows it, also when actors cross",
        items=[
            ("largest", "Largest Face", "The largest face in the first frame with a face"),
            ("left", "Leftmost Face", "The face furthest to the left in the image"),
            ("right", "Rightmost Face", "The face furthest to the right in the image"),
            ("number", "Face Number", "The N-th face counted from the left"),
        ],
        default="largest",
    )
    actor_number: bpy.props.IntProperty(
        name="Face Number",
        description="The actor is this face, counted from the left of the image (1: leftmost)",
        default=1,
        min=1,
        max=16,
    )
    show_preview: bpy.props.BoolProperty(name="Preview", default=True)

    def face_choice(self) -> str:
        """The ``--face`` value of :attr:`actor`."""
        return str(self.actor_number) if self.actor == "number" else self.actor

    def resolved_video(self, resolve: bool = True) -> Path | None:
        """Absolute video path, or None if unset (``resolve``: with links resolved, which
        asks the disk; False for draw() and poll())."""
        return _absolute(self.video, resolve) if self.video else None

    def resolved_take(self, resolve: bool = True) -> Path | None:
        """Absolute take folder (the default next to the .blend, or the video if unsaved)."""
        if self.take_path:
            return _absolute(self.take_path, resolve)
        video = self.resolved_video(resolve)
        if video is None:
            return None
        base = Path(bpy.path.abspath("//")) if bpy.data.filepath else video.parent
        return _absolute(str(base / (video.stem + ".fpctake")), resolve)


def _absolute(path: str, resolve: bool) -> Path:
    absolute = Path(os.path.abspath(bpy.path.abspath(path)))
    return absolute.resolve() if resolve else absolute


def open_take(scene: bpy.types.Scene, quiet: bool = False):
    """The scene's preprocessed :class:`core.take.Take`, or None if not made yet.

    Read once per folder and kept until :func:`forget_takes` (preprocessing, overrides,
    Add Take, a finished job, a file load), so draw() and poll() can call it. A broken
    take raises (TakeError / FormatError), or gives None when ``quiet``."""
    folder = scene.fpc_take.resolved_take(resolve=False)
    if folder is None:
        return None
    found = ui_cache.cached(_TOPIC, str(folder), lambda: _read_take(folder))
    if isinstance(found, Exception):
        if quiet:
            return None
        raise found.with_traceback(None)  # the cached error, without the last raise's frames
    return found


def _read_take(folder: Path):
    """The take in ``folder``, None if there is none, or the error that reading it raised."""
    from ...core.take.store import Take

    if not (folder / "take.json").is_file():
        return None
    try:
        return Take.open(folder)
    except (ValueError, OSError) as exc:
        return exc


def forget_takes() -> None:
    """Drop cached takes and close their video readers (the folder may have changed)."""
    for reader in _READERS.values():
        reader.close()
    _READERS.clear()
    ui_cache.invalidate(_TOPIC)


def _reader(scene, take):
    from ...core.take.video import RandomAccessReader, open_video

    key = str(take.folder)
    reader = _READERS.get(key)
    if reader is None:
        reader = RandomAccessReader(open_video(take.video_path, fps=take.fps))
        _READERS[key] = reader
    return reader


def set_preview_status(text: str) -> None:
    """The take preview's status line (on the window manager: not part of the file)."""
    status = runtime()
    if status is not None and status.take_preview_status != text:
        status.take_preview_status = text


def take_frame(scene: bpy.types.Scene) -> int:
    """The take frame index shown at the scene's current frame."""
    return scene.frame_current - scene.fpc_take.start_frame


def preview_image() -> bpy.types.Image:
    """The preview image datablock (created on first use)."""
    image = bpy.data.images.get(PREVIEW_NAME)
    if image is None or tuple(image.size) != (PREVIEW_SIZE, PREVIEW_SIZE):
        if image is not None:
            bpy.data.images.remove(image)
        image = bpy.data.images.new(PREVIEW_NAME, PREVIEW_SIZE, PREVIEW_SIZE)
    return image


def preview_rgb(scene: bpy.types.Scene) -> tuple[np.ndarray, str] | None:
    """(RGB (256, 256, 3) uint8 crop with mask outlines, status text) of the current
    frame, or None when there is no take."""
    from ...core.take import face_masks
    from ...core.take.store import STATUS_NAMES

    take = open_take(scene)
    if take is None:
        return None
    index = take_frame(scene)
    if not 0 <= index < take.frame_count:
        return np.zeros(
            (PREVIEW_SIZE, PREVIEW_SIZE, 3), np.uint8
        ), f"frame {index}: outside the take"
    status = STATUS_NAMES[int(take.status[index])]
    if not take.face_found[index]:
        return np.zeros((PREVIEW_SIZE, PREVIEW_SIZE, 3), np.uint8), f"frame {index}: no face"
    frame = _reader(scene, take).read(index)
    crop = face_masks.crop_image(frame, take.crop_boxes[index], PREVIEW_SIZE)
    return face_masks.draw_outlines(crop, take.masks_at(index)), f"frame {index}: {status}"


def preview_available() -> bool:
    """Whether this Python can draw the take preview (it decodes video with OpenCV;
    Blender's own Python has none). Cached: a failed import searches the disk again on
    every try, and draw() and poll() ask."""
    return ui_cache.cached("opencv", None, has_opencv)


def update_preview(scene: bpy.types.Scene) -> str:
    """Write the current frame's preview into the preview image; returns a status text
    (:data:`PREVIEW_NEEDS_OPENCV` and no image where OpenCV is missing)."""
    if not preview_available():
        set_preview_status(PREVIEW_NEEDS_OPENCV)
        return PREVIEW_NEEDS_OPENCV
    result = preview_rgb(scene)
    if result is None:
        return "no preprocessed take"
    rgb, text = result
    rgba = np.empty((PREVIEW_SIZE, PREVIEW_SIZE, 4), np.float32)
    rgba[..., :3] = rgb[::-1] / 255.0  # Blender stores rows bottom-up
    rgba[..., 3] = 1.0
    flat = rgba.ravel()
    image = preview_image()
    image.pixels.foreach_set(flat)
    image.update()
    preview = image.preview_ensure()
    preview.image_size = (PREVIEW_SIZE, PREVIEW_SIZE)
    preview.image_pixels_float.foreach_set(flat)
    set_preview_status(text)
    return text


@bpy.app.handlers.persistent
def _on_frame_change(scene, *_args) -> None:
    props = getattr(scene, "fpc_take", None)
    if props is None or not props.show_preview or not props.video:
        return
    if not preview_available():
        return
    try:
        update_preview(scene)
    except (OSError, ValueError, RuntimeError) as exc:
        set_preview_status(f"preview failed: {exc}")


CLASSES = (FPC_PG_take,)


def register_properties() -> None:
    bpy.types.Scene.fpc_take = bpy.props.PointerProperty(type=FPC_PG_take)
    if _on_frame_change not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(_on_frame_change)


def unregister_properties() -> None:
    if _on_frame_change in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.remove(_on_frame_change)
    forget_takes()
    del bpy.types.Scene.fpc_take
