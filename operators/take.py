"""Take step: load the actor's video, preprocess it in the background, override its crop.

``fpc.add_take`` loads a video as a Movie Clip, matches the scene's fps and frame
range to it and shows it behind the scene camera (and in any open Movie Clip Editor).
``fpc.preprocess_take`` runs ``fpc preprocess`` in a worker process (progress and
Cancel in the panel, re-running resumes). ``fpc.set_take_crop`` / ``fpc.clear_take_overrides``
edit the take's overrides, which re-running preprocessing keeps (in this Python when
it has OpenCV, else as a job in the worker Python).
"""

from __future__ import annotations

from pathlib import Path

import bpy

from ..core.common.fileio import FormatError
from ..core.take.video import IMAGE_SUFFIXES
from ..fpc_addon.bpy_io.scene_time import match_scene_to_take
from ..fpc_addon.jobs import registry
from ..fpc_addon.jobs import runner as jobs
from ..fpc_addon.jobs.job_operator import JobOperatorMixin
from ..fpc_addon.polls import allowed_unless
from ..fpc_addon.prefs import get_prefs
from ..fpc_addon.props import take as props_take

_USER_ERRORS = (ValueError, OSError, RuntimeError, FormatError)


OVERRIDE_KIND = "take_override"


def _set_overrides(context, done_text, crop=None, clear_crop: bool = False, clear_masks=()):
    """Edit the take's overrides (recomputing its masks needs OpenCV): here when this
        Python has it (returns the message ``done_text(take)``), else as a job running
        ``fpc take-override`` in the worker Python (returns None; the job reports; without a UI
    the job runs to its end and its message is returned)."""
    folder = context.scene.fpc_take.resolved_take()

    def finished(scene) -> str:
        props_take.forget_takes()
        props_take.update_preview(scene)
        take = props_take.open_take(scene)
        if take is None:
            raise RuntimeError(f"{folder}: the take is gone")
        return done_text(take)

    if props_take.preview_available():
        from ..core.take.preprocess import set_overrides

        set_overrides(folder, crop=crop, clear_crop=clear_crop, clear_masks=clear_masks)
        return finished(context.scene)
    argv = ["take-override", "--take", str(folder)]
    if crop is not None:
        argv += ["--crop", *(f"{float(v):.6g}" for v in crop)]
    if clear_crop:
        argv.append("--clear-crop")
    for region in clear_masks:
        argv += ["--clear-mask", region]
    job = jobs.Job("Edit take overrides", argv, preferred=get_prefs(context).worker_python)
    job.start()
    entry = registry.start(OVERRIDE_KIND, job, context.scene, on_finished=finished)
    if entry.outcome is None:
        return None
    level, text = entry.outcome  # ran in place (no UI)
    if level != "INFO":
        raise RuntimeError(text)
    return text


def _overrides_poll(cls) -> bool:
    return allowed_unless(
        cls,
        registry.is_running(OVERRIDE_KIND),
        "The take's overrides are being edited in the worker Python",
    )


def show_clip(context, clip: bpy.types.MovieClip) -> str:
    """Show ``clip`` behind the scene camera and in open clip editors; says where."""
    shown = []
    camera = context.scene.camera
    if camera is not None and camera.type == "CAMERA":
        data = camera.data
        background = next((b for b in data.background_images if b.source == "MOVIE_CLIP"), None)
        if background is None:
            background = data.background_images.new()
        background.source = "MOVIE_CLIP"
        background.clip = clip
        background.alpha = 0.8
        data.show_background_images = True
        shown.append(f"behind camera {camera.name}")
    screen = getattr(context, "screen", None)
    for area in getattr(screen, "areas", ()):
        if area.type == "CLIP_EDITOR":
            area.spaces.active.clip = clip
            shown.append("in the Movie Clip Editor")
    return ", ".join(shown) or "as a Movie Clip (open a Movie Clip Editor to see it)"


class FPC_OT_add_take(bpy.types.Operator):
    """Load the actor's video (or the first image of a sequence) as the take: Movie Clip, scene fps and frame range"""

    bl_idname = "fpc.add_take"
    bl_label = "Add Take"
    bl_options = {"REGISTER", "UNDO"}

    filepath: bpy.props.StringProperty(name="Video", subtype="FILE_PATH")
    filter_movie: bpy.props.BoolProperty(default=True, options={"HIDDEN"})
    filter_image: bpy.props.BoolProperty(default=True, options={"HIDDEN"})
    filter_folder: bpy.props.BoolProperty(default=True, options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "fpc_take")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        path = Path(bpy.path.abspath(self.filepath)) if self.filepath else None
        if path is None or not path.is_file():
            self.report({"ERROR"}, f"{self.filepath or '(no file)'}: video file not found")
            return {"CANCELLED"}
        try:
            clip = bpy.data.movieclips.load(str(path), check_existing=True)
        except RuntimeError as exc:
            self.report({"ERROR"}, f"{path}: Blender cannot open this video ({exc})")
            return {"CANCELLED"}
        if clip.frame_duration < 1 or clip.size[0] == 0:
            self.report({"ERROR"}, f"{path}: the video has no readable frames")
            bpy.data.movieclips.remove(clip)
            return {"CANCELLED"}
        scene = context.scene
        fps = float(clip.fps) or 25.0
        match_scene_to_take(scene, fps, clip.frame_duration)
        clip.frame_start = 1
        props = scene.fpc_take
        # Blender opens an image sequence from its first image; FPC reads the folder.
        is_sequence = path.suffix.lower() in IMAGE_SUFFIXES
        props.video = str(path.parent) if is_sequence else self.filepath
        props.start_frame = 1
        props_take.forget_takes()
        where = show_clip(context, clip)
        self.report(
            {"INFO"},
            f"take {path.name}: {clip.frame_duration} frames at {fps:.3g} fps, shown {where}",
        )
        return {"FINISHED"}


class FPC_OT_preprocess_take(JobOperatorMixin, bpy.types.Operator):
    """Find the face, fix the 256 px crops and region masks of the take (background job)"""

    bl_idname = "fpc.preprocess_take"
    bl_label = "Preprocess Take"
    bl_options = {"REGISTER"}

    job_kind = "take"
    job_label = "Preprocess take"

    overwrite: bpy.props.BoolProperty(options={"HIDDEN", "SKIP_SAVE"})

    @classmethod
    def poll(cls, context):
        props = getattr(context.scene, "fpc_take", None)
        if props is None or not props.video:
            cls.poll_message_set("Add the actor's video first (Add Take)")
            return False
        return cls.job_poll()

    def invoke(self, context, event):
        from ..core.take.take_folder import take_of_another_video

        props = context.scene.fpc_take
        video, out = props.resolved_video(), props.resolved_take()
        if video is not None and video.exists() and take_of_another_video(out, video):
            self.overwrite = True  # the CLI replaces it only with --overwrite
            return context.window_manager.invoke_confirm(
                self,
                event,
                title="Replace the take?",
                message=f"{out} is a take of another video; its overrides are dropped",
                icon="WARNING",
            )
        return self.execute(context)

    def job_argv(self, context) -> list[str]:
        props = context.scene.fpc_take
        video = props.resolved_video()
        if video is None or not video.exists():
            raise ValueError(f"{props.video}: video not found; use Add Take")
        out = props.resolved_take()
        argv = [
            "preprocess",
            "--video",
            str(video),
            "--out",
            str(out),
            "--margin",
            f"{props.margin:g}",
        ]
        if props.helmet:
            argv.append("--helmet")
        if props.face_model:
            argv += ["--face-model", str(Path(bpy.path.abspath(props.face_model)).resolve())]
        if props.every > 0:
            argv += ["--every", str(props.every)]
        argv += ["--face", props.face_choice()]
        return argv + (["--overwrite"] if getattr(self, "overwrite", False) else [])

    @classmethod
    def job_finished(cls, scene, job) -> str:
        props_take.forget_takes()
        take = props_take.open_take(scene)
        if take is None:
            raise RuntimeError("the worker ended but wrote no take")
        props_take.update_preview(scene)
        return take.describe()


class FPC_OT_set_take_crop(bpy.types.Operator):
    """Fix the take's crop box (video pixels) for every frame; kept when preprocessing again"""

    bl_idname = "fpc.set_take_crop"
    bl_label = "Set Crop"
    bl_options = {"REGISTER"}  # the take folder changes, not the .blend: no undo step

    box: bpy.props.FloatVectorProperty(
        name="Box", description="x0, y0, x1, y1 in video pixels (made square)", size=4
    )

    @classmethod
    def poll(cls, context):
        if props_take.open_take(context.scene, quiet=True) is None:
            cls.poll_message_set("Preprocess the take first")
            return False
        return _overrides_poll(cls)

    def invoke(self, context, event):
        take = props_take.open_take(context.scene)
        index = min(max(props_take.take_frame(context.scene), 0), take.frame_count - 1)
        self.box = [float(v) for v in take.crop_boxes[index]]
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        try:
            text = _set_overrides(
                context, lambda take: f"crop fixed to {take.overrides['crop']}", list(self.box)
            )
        except _USER_ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, text or "setting the crop in the worker Python")
        return {"FINISHED"}


class FPC_OT_clear_take_overrides(bpy.types.Operator):
    """Go back to the automatic crop and masks of the take"""

    bl_idname = "fpc.clear_take_overrides"
    bl_label = "Clear Overrides"
    bl_options = {"REGISTER"}  # the take folder changes, not the .blend: no undo step

    @classmethod
    def poll(cls, context):
        take = props_take.open_take(context.scene, quiet=True)
        if take is None or not (take.overrides.get("crop") or take.overrides.get("masks")):
            cls.poll_message_set("The take has no crop or mask overrides")
            return False
        return _overrides_poll(cls)

    def execute(self, context):
        from ..core.take.store import MASK_REGIONS

        def cleared(take) -> str:
            return "take overrides cleared"

        try:
            text = _set_overrides(context, cleared, clear_crop=True, clear_masks=MASK_REGIONS)
        except _USER_ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, text or "clearing the overrides in the worker Python")
        return {"FINISHED"}


class FPC_OT_refresh_take_preview(bpy.types.Operator):
    """Redraw the take preview for the current frame"""

    bl_idname = "fpc.refresh_take_preview"
    bl_label = "Refresh Preview"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        if not props_take.preview_available():
            cls.poll_message_set(props_take.PREVIEW_NEEDS_OPENCV)
            return False
        return allowed_unless(
            cls,
            props_take.open_take(context.scene, quiet=True) is None,
            "Preprocess the take first",
        )

    def execute(self, context):
        props_take.forget_takes()  # read the take folder again: it may have changed on disk
        try:
            text = props_take.update_preview(context.scene)
        except _USER_ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, text)
        return {"FINISHED"}


CLASSES = (
    FPC_OT_add_take,
    FPC_OT_preprocess_take,
    FPC_OT_set_take_crop,
    FPC_OT_clear_take_overrides,
    FPC_OT_refresh_take_preview,
)
