"""Keyframe workflow of a take: encode take and library, add/remove/jump to keyframes,
suggest them (about one per second, or latent farthest-point, with automatic picks) and
pick one of the six proposals per half."""

from __future__ import annotations

from pathlib import Path

import bpy

from ..core.solve import keyframes as kf
from ..fpc_addon.jobs.job_operator import JobOperatorMixin
from ..fpc_addon.polls import allowed_unless
from ..fpc_addon.props import solve as props_solve


def _settings(context):
    return context.scene.fpc_solve


def _inputs(context):
    return props_solve.current_inputs(_settings(context))


def has_keyframes(cls, context) -> bool:
    """Poll: the scene has keyframes (else the poll message says so)."""
    s = getattr(context.scene, "fpc_solve", None)
    return allowed_unless(cls, not (s and s.keyframes), "Add or suggest keyframes first")


def inputs_loaded(cls, context) -> bool:
    """Poll: the take's solve inputs are loaded (no disk access)."""
    return allowed_unless(
        cls,
        getattr(context.scene, "fpc_solve", None) is None or _inputs(context) is None,
        "Encode the take first (or Reload Cache if it was encoded)",
    )


def ready_to_solve(cls, context) -> bool:
    """Poll of the keyframe-pick, save and solve operators: keyframes and loaded inputs."""
    return inputs_loaded(cls, context) and has_keyframes(cls, context)


class FPC_OT_prepare_solve(JobOperatorMixin, bpy.types.Operator):
    """Encode the take and the pose library (with thumbnails) in the background"""

    bl_idname = "fpc.prepare_solve"
    bl_label = "Encode Take"
    job_kind = "solve_prepare"
    job_label = "Encode take"

    @classmethod
    def poll(cls, context):
        s = getattr(context.scene, "fpc_solve", None)
        rig = getattr(context.scene, "fpc_rig", None)
        if not (s and s.encoder_path and s.take_path and rig and rig.target):
            cls.poll_message_set("Set the target rig, the encoder and the take first")
            return False
        return cls.job_poll()

    def job_argv(self, context) -> list[str]:
        if not bpy.data.is_saved or bpy.data.is_dirty:
            raise ValueError("save the .blend first: the background job reads the saved file")
        s = _settings(context)
        rig = context.scene.fpc_rig
        take = bpy.path.abspath(s.take_path).rstrip("/\\")
        return [
            "solve-prepare",
            "--blend",
            bpy.data.filepath,
            "--take",
            take,
            "--encoder",
            bpy.path.abspath(s.encoder_path),
            "--poses",
            rig.pose_library_spec(),
            "--target",
            rig.target.name,
            "--out",
            str(props_solve.inputs_folder(s)),
        ] + (["--rest-frame", str(s.rest_frame)] if s.rest_frame >= 0 else [])

    @classmethod
    def job_finished(cls, scene, job) -> str:
        inputs = props_solve.load_inputs(scene.fpc_solve)
        return f"take encoded: {inputs.frame_count} frames, {len(inputs.library_names)} poses"


class FPC_OT_load_solve_inputs(bpy.types.Operator):
    """Reload the take's codes and the library thumbnails from the solve cache"""

    bl_idname = "fpc.load_solve_inputs"
    bl_label = "Reload Cache"

    @classmethod
    def poll(cls, context):
        return hasattr(context.scene, "fpc_solve")

    def execute(self, context):
        folder = props_solve.inputs_folder(_settings(context))
        if not (folder / "solve_inputs.json").is_file():
            self.report({"ERROR"}, f"{folder}: no solve cache; run Encode Take first")
            return {"CANCELLED"}
        try:
            inputs = props_solve.load_inputs(_settings(context))
        except (OSError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report(
            {"INFO"}, f"loaded {inputs.frame_count} frames, {len(inputs.library_names)} poses"
        )
        return {"FINISHED"}


def _auto_picks(inputs, frame: int) -> dict[str, int]:
    found = kf.take_auto_keyframes(inputs, [frame])[0]
    return {h: p.index for h, p in found.picks.items()}


class FPC_OT_add_keyframe(bpy.types.Operator):
    """Add a keyframe at the current frame, with the top proposal for each half"""

    bl_idname = "fpc.add_keyframe"
    bl_label = "Add Keyframe"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return inputs_loaded(cls, context)

    def execute(self, context):
        s, inputs = _settings(context), _inputs(context)
        frame = props_solve.take_frame(context.scene, inputs)
        for i, item in enumerate(s.keyframes):
            if item.frame == frame:
                s.active_keyframe = i
                self.report({"WARNING"}, f"take frame {frame} already is a keyframe")
                return {"CANCELLED"}
        picks = _auto_picks(inputs, frame)
        item = s.keyframes.add()
        item.frame = frame
        item.upper_pose = picks.get("upper", -1)
        item.lower_pose = picks.get("lower", -1)
        position = sum(1 for it in s.keyframes if it.frame < frame)
        s.keyframes.move(len(s.keyframes) - 1, position)  # keep the list sorted by frame
        s.active_keyframe = position
        self.report({"INFO"}, f"keyframe at take frame {frame}")
        return {"FINISHED"}


class FPC_OT_remove_keyframe(bpy.types.Operator):
    """Remove the active keyframe"""

    bl_idname = "fpc.remove_keyframe"
    bl_label = "Remove Keyframe"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return has_keyframes(cls, context)

    def execute(self, context):
        s = _settings(context)
        index = min(s.active_keyframe, len(s.keyframes) - 1)
        frame = s.keyframes[index].frame
        s.keyframes.remove(index)
        s.active_keyframe = max(0, min(index, len(s.keyframes) - 1))
        self.report({"INFO"}, f"removed the keyframe at take frame {frame}")
        return {"FINISHED"}


class FPC_OT_jump_to_keyframe(bpy.types.Operator):
    """Go to the active keyframe (or the given one) in the timeline"""

    bl_idname = "fpc.jump_to_keyframe"
    bl_label = "Jump to Keyframe"

    index: bpy.props.IntProperty(name="Keyframe", default=-1, min=-1)

    @classmethod
    def poll(cls, context):
        return has_keyframes(cls, context)

    def execute(self, context):
        s = _settings(context)
        index = s.active_keyframe if self.index < 0 else self.index
        if not 0 <= index < len(s.keyframes):
            self.report({"ERROR"}, f"no keyframe {index}")
            return {"CANCELLED"}
        s.active_keyframe = index
        inputs = _inputs(context)
        start = inputs.frame_start if inputs is not None else context.scene.frame_start
        context.scene.frame_set(start + s.keyframes[index].frame)
        self.report({"INFO"}, f"at take frame {s.keyframes[index].frame}")
        return {"FINISHED"}


class FPC_OT_suggest_keyframes(bpy.types.Operator):
    """Replace the keyframes with suggestions, each half given its top proposal (automatic mode)"""

    bl_idname = "fpc.suggest_keyframes"
    bl_label = "Suggest Keyframes"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return inputs_loaded(cls, context)

    def execute(self, context):
        s, inputs = _settings(context), _inputs(context)
        method = "uniform" if s.suggest_method == "UNIFORM" else "spread"
        found = kf.suggest_take_keyframes(inputs, method, s.per_second)
        props_solve.set_keyframes(s, found)
        self.report({"INFO"}, f"{len(found)} keyframes suggested with automatic picks")
        return {"FINISHED"}


class FPC_OT_pick_proposal(bpy.types.Operator):
    """Use this library pose for the half of the active keyframe"""

    bl_idname = "fpc.pick_proposal"
    bl_label = "Pick Pose"
    bl_options = {"REGISTER", "UNDO", "INTERNAL"}

    half: bpy.props.EnumProperty(items=(("upper", "Upper", ""), ("lower", "Lower", "")))
    pose: bpy.props.IntProperty(min=0)

    @classmethod
    def poll(cls, context):
        return ready_to_solve(cls, context)

    def execute(self, context):
        s, inputs = _settings(context), _inputs(context)
        if self.pose >= len(inputs.library_names):
            self.report({"ERROR"}, f"pose {self.pose} is not in the library")
            return {"CANCELLED"}
        item = s.keyframes[min(s.active_keyframe, len(s.keyframes) - 1)]
        setattr(item, f"{self.half}_pose", self.pose)
        self.report(
            {"INFO"},
            f"{self.half} half at take frame {item.frame}: {inputs.library_names[self.pose]}",
        )
        return {"FINISHED"}


class FPC_OT_save_keyframes(bpy.types.Operator):
    """Write the keyframes to a JSON file (for `fpc solve --keyframes FILE`)"""

    bl_idname = "fpc.save_keyframes"
    bl_label = "Save Keyframes"

    filepath: bpy.props.StringProperty(subtype="FILE_PATH")
    check_existing: bpy.props.BoolProperty(default=True, options={"HIDDEN"})  # warns
    filter_glob: bpy.props.StringProperty(default="*.json", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return ready_to_solve(cls, context)

    def invoke(self, context, event):
        self.filepath = "keyframes.json"
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        inputs = _inputs(context)
        keys = props_solve.keyframes_from_settings(_settings(context), inputs)
        path = kf.save_keyframes(Path(bpy.path.abspath(self.filepath)), inputs.key_names, keys)
        self.report({"INFO"}, f"{len(keys)} keyframes -> {path}")
        return {"FINISHED"}


CLASSES = (
    FPC_OT_prepare_solve,
    FPC_OT_load_solve_inputs,
    FPC_OT_add_keyframe,
    FPC_OT_remove_keyframe,
    FPC_OT_jump_to_keyframe,
    FPC_OT_suggest_keyframes,
    FPC_OT_pick_proposal,
    FPC_OT_save_keyframes,
)
