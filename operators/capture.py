"""Capture Video: ``fpc capture`` in the background, then the solved weights (and the
head rotation) applied to the rig as new actions in this file, with undo."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import bpy

from ..core.rig.spec import RigError
from ..core.solve import export as wx
from ..fpc_addon.bpy_io.scene_time import apply_solve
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
        names, frame_start, fps, weights = wx.read_weights_json(path)
        take = SimpleNamespace(
            key_names=names,
            frame_start=frame_start,
            fps=fps,
            frame_count=len(weights),
            take_name=Path(s.video).stem,
        )
        target = scene.fpc_rig.target
        try:
            action = apply_solve(scene, target, take, weights)
            head = props_capture.head_target_name(s)
            if head:
                from ..fpc_addon.bpy_io.head import write_head_rotation

                euler = wx.read_head_euler(path)
                if euler is not None:
                    write_head_rotation(head, euler, frame_start, f"{take.take_name} head")
        except RigError as exc:
            raise ValueError(str(exc)) from exc
        return f"action {action.name!r} on {target.name}: {len(weights)} frames"


CLASSES = (FPC_OT_capture_video,)
