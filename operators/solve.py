"""Solve the take from its keyframes (GP, Sec. 5.2), preview it, apply it as a new
shape-key action, export the weights."""

from __future__ import annotations

from pathlib import Path

import bpy

from ..core.pipeline import solving
from ..core.pipeline.errors import PipelineError
from ..core.rig.spec import RigError
from ..core.solve import export as wx
from ..fpc_addon.bpy_io.scene_time import apply_solve
from ..fpc_addon.polls import allowed_unless
from ..fpc_addon.props import solve as props_solve
from .keyframes import inputs_loaded, ready_to_solve


def has_current_solve(cls, context) -> bool:
    """The poll of Apply and Export: solved weights of the scene as it is now (an undo of
    a keyframe edit makes them stale), with the reason as the poll message if not."""
    scene = context.scene
    rig = getattr(scene, "fpc_rig", None)
    if rig is None or rig.target is None:
        cls.poll_message_set("Set the target rig in the Rig panel")
        return False
    return allowed_unless(
        cls, props_solve.solved_weights(scene) is None, props_solve.stale_reason(scene)
    )


class FPC_OT_solve_take(bpy.types.Operator):
    """Solve every frame of the take from the keyframes (upper and lower half separately)"""

    bl_idname = "fpc.solve_take"
    bl_label = "Solve"

    @classmethod
    def poll(cls, context):
        s = getattr(context.scene, "fpc_solve", None)
        if s is not None and s.method == "DENSE":
            return inputs_loaded(cls, context)
        return ready_to_solve(cls, context)

    def execute(self, context):
        s = context.scene.fpc_solve
        inputs = props_solve.current_inputs(s)
        keyframes = props_solve.keyframes_from_settings(s, inputs)
        try:
            if s.method == "DENSE":
                result = solving.solve_dense(inputs, keyframes)
            else:
                result = solving.solve(inputs, keyframes, s.sigma_upper, s.sigma_lower, s.smoothing)
        except PipelineError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        props_solve.set_solution(context.scene, inputs, result.weights)
        props_solve.apply_preview(context.scene)
        sigma = (
            f" (sigma upper {result.sigma['upper']:.3g}, lower {result.sigma['lower']:.3g})"
            if result.sigma
            else ""
        )
        self.report(
            {"INFO"}, f"solved {inputs.frame_count} frames, {len(keyframes)} keyframes{sigma}"
        )
        return {"FINISHED"}


class FPC_OT_apply_solve(bpy.types.Operator):
    """Write the solved weights as shape-key F-curves into a new action named after the take
    (the rig's current action is kept)"""

    bl_idname = "fpc.apply_solve"
    bl_label = "Apply Animation"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return has_current_solve(cls, context)

    def execute(self, context):
        inputs, weights = props_solve.STATE.inputs, props_solve.solved_weights(context.scene)
        target = context.scene.fpc_rig.target
        try:
            action = apply_solve(context.scene, target, inputs, weights)
        except (RigError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        context.scene.fpc_solve.live_preview = False  # the action drives the keys now
        self.report(
            {"INFO"},
            f"action {action.name!r} on {target.name} ({len(weights)} frames)",
        )
        return {"FINISHED"}


class FPC_OT_export_weights(bpy.types.Operator):
    """Export the solved per-frame weights as CSV or JSON (shape-key names kept)"""

    bl_idname = "fpc.export_weights"
    bl_label = "Export Weights"

    filepath: bpy.props.StringProperty(subtype="FILE_PATH")
    check_existing: bpy.props.BoolProperty(default=True, options={"HIDDEN"})  # warns
    filter_glob: bpy.props.StringProperty(default="*.csv;*.json", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return has_current_solve(cls, context)

    def invoke(self, context, event):
        self.filepath = f"{props_solve.STATE.inputs.take_name}_weights.csv"
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        inputs, weights = props_solve.STATE.inputs, props_solve.solved_weights(context.scene)
        path = Path(bpy.path.abspath(self.filepath))
        writer = wx.write_weights_json if path.suffix.lower() == ".json" else wx.write_weights_csv
        if path.suffix.lower() not in (".json", ".csv"):
            path = path.with_suffix(".csv")
        writer(path, inputs.key_names, weights, inputs.frame_start, inputs.fps)
        self.report({"INFO"}, f"{len(weights)} frames x {len(inputs.key_names)} keys -> {path}")
        return {"FINISHED"}


CLASSES = (FPC_OT_solve_take, FPC_OT_apply_solve, FPC_OT_export_weights)
