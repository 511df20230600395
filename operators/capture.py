"""Capture Video: ``fpc capture`` in the background, then the solved weights (and the
head rotation) applied to the rig as new actions in this file, with undo."""

from __future__ import annotations

from pathlib import Path

import bpy

from .. import api
from ..fpc_addon.jobs.job_operator import JobOperatorMixin
from ..fpc_addon.props import capture as props_capture


def _weights_path(scene, video: str) -> Path:
    return props_capture.work_folder(scene) / f"{Path(video).stem}_weights.json"


def capture_argv(scene, blend_path: str) -> list[str]:
    """The ``fpc capture`` command for the scene's Capture settings and the saved file."""
    s = scene.fpc_capture
    video = bpy.path.abspath(s.video)
    if not Path(video).exists():
        raise ValueError(f"{video}: video not found")
    folder = props_capture.work_folder(scene)
    argv = [
        "capture",
        "--blend",
        blend_path,
        "--video",
        video,
        "--target",
        scene.fpc_rig.target.name,
        "--poses",
        scene.fpc_rig.pose_library_spec(),
        "--take",
        str(folder / f"{Path(video).stem}.fpctake"),
        "--cache",
        str(folder),
        "--json",
        str(_weights_path(scene, video)),
    ]
    take = getattr(scene, "fpc_take", None)
    if take is not None:  # the Take panel's Actor: which face, when the video shows several
        argv += ["--face", take.face_choice()]
    argv.append("--overwrite")  # the take and weights in the work folder are this panel's own
    return argv + (["--no-gaze"] if not s.gaze else [])


class FPC_OT_capture_video(JobOperatorMixin, bpy.types.Operator):
    """Animate the target rig from a video in one step: real landmarks, the rig's expression
    encoder (trained once, cached), an automatic solve and a new action (yours are kept)"""

    bl_idname = "fpc.capture_video"
    bl_label = "Capture Video"
    bl_options = {"REGISTER", "UNDO"}
    job_kind = "capture"
    job_label = "Capture video"

    @classmethod
    def poll(cls, context):
        s = getattr(context.scene, "fpc_capture", None)
        rig = getattr(context.scene, "fpc_rig", None)
        if s is None or not s.video or rig is None or rig.target is None:
            cls.poll_message_set("Set the Rig panel's target and a video")
            return False
        return cls.job_poll()

    def job_argv(self, context) -> list[str]:
        if not bpy.data.is_saved or bpy.data.is_dirty:
            raise ValueError("save the .blend first: the background job reads the saved file")
        return capture_argv(context.scene, bpy.data.filepath)

    @classmethod
    def job_finished(cls, scene, job) -> str:
        s = scene.fpc_capture
        path = _weights_path(scene, bpy.path.abspath(s.video))
        result = api.read_weights(path, Path(s.video).stem)
        target = scene.fpc_rig.target
        left, right = props_capture.eye_target_names(s)
        head = props_capture.head_target_name(s)
        action = api.apply(result, target, head or None, left or None, right or None)
        return f"action {action.name!r} on {target.name}: {result.frame_count} frames"


CLASSES = (FPC_OT_capture_video,)
