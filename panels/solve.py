"""The "Solve" sub-panel: solve inputs, keyframe list, the six proposals per half as
thumbnails, GP settings, preview, apply and export."""

from __future__ import annotations

import bpy

from ..fpc_addon.props import solve as props_solve
from .main import FPCSubPanel, draw_job


class FPC_UL_keyframes(bpy.types.UIList):
    bl_idname = "FPC_UL_keyframes"

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        inputs = props_solve.STATE.inputs
        names = inputs.library_names if inputs is not None else []

        def name(i: int) -> str:
            return names[i] if 0 <= i < len(names) else "-"

        row = layout.row(align=True)
        row.label(text=f"{item.frame}", icon="KEYFRAME")
        row.label(text=f"U: {name(item.upper_pose)}")
        row.label(text=f"L: {name(item.lower_pose)}")
        row.operator("fpc.jump_to_keyframe", text="", icon="FORWARD").index = index


class FPC_PT_solve(FPCSubPanel, bpy.types.Panel):
    bl_idname = "FPC_PT_solve"
    bl_label = "Solve"
    bl_options = {"DEFAULT_CLOSED"}
    settings_name = "fpc_solve"

    def draw(self, context):
        layout = self.layout
        s = context.scene.fpc_solve
        col = layout.column(align=True)
        row = col.row(align=True)
        row.prop(s, "encoder_path")
        if not draw_job(col, "train_expression"):
            row.operator("fpc.train_expression", text="", icon="PLAY")
        col.prop(s, "use_motion_model")
        sub = col.row()
        sub.active = s.use_motion_model
        sub.prop(s, "learn_take_actor")
        col.prop(s, "take_path")
        col.prop(s, "rest_frame")
        col.prop(s, "inputs_dir")
        row = layout.row(align=True)
        if not draw_job(layout, "solve_prepare"):
            row.operator("fpc.prepare_solve", icon="PLAY")
        row.operator("fpc.load_solve_inputs", text="", icon="FILE_REFRESH")
        inputs = props_solve.current_inputs(s)
        if inputs is None:
            layout.label(text="Encode the take (or Reload Cache) to get proposals", icon="INFO")
            return
        layout.label(
            text=f"{inputs.take_name}: {inputs.frame_count} frames, {len(inputs.library_names)} poses"
        )

        box = layout.box()
        box.label(text="Keyframes", icon="KEYFRAME_HLT")
        row = box.row()
        row.template_list("FPC_UL_keyframes", "", s, "keyframes", s, "active_keyframe", rows=4)
        side = row.column(align=True)
        side.operator("fpc.add_keyframe", text="", icon="ADD")
        side.operator("fpc.remove_keyframe", text="", icon="REMOVE")
        side.operator("fpc.save_keyframes", text="", icon="EXPORT")
        row = box.row(align=True)
        row.prop(s, "suggest_method", text="")
        if s.suggest_method == "UNIFORM":
            row.prop(s, "per_second")
        row.operator("fpc.suggest_keyframes", text="Auto", icon="AUTO")

        if s.keyframes:
            box = layout.box()
            box.row().prop(s, "proposal_half", expand=True)
            item = s.keyframes[min(s.active_keyframe, len(s.keyframes) - 1)]
            current = getattr(item, f"{s.proposal_half}_pose")
            grid = box.grid_flow(row_major=True, columns=3, even_columns=True, align=True)
            for j in props_solve.active_proposals(s, s.proposal_half):
                cell = grid.column(align=True)
                icon = props_solve.STATE.icons.get(j)
                if icon is not None:
                    cell.template_icon(icon_value=icon, scale=4.0)
                op = cell.operator(
                    "fpc.pick_proposal",
                    text=inputs.library_names[j],
                    depress=j == current,
                    icon="CHECKMARK" if j == current else "NONE",
                )
                op.half, op.pose = s.proposal_half, j

        layout.row().prop(s, "method", expand=True)
        if s.method == "GP":
            col = layout.column(align=True)
            col.prop(s, "sigma_upper")
            col.prop(s, "sigma_lower")
            col.prop(s, "smoothing")
        row = layout.row(align=True)
        row.operator("fpc.solve_take", icon="SHAPEKEY_DATA")
        row.prop(s, "live_preview", text="", icon="HIDE_OFF")
        if (
            props_solve.STATE.weights is not None
            and props_solve.solved_weights(context.scene) is None
        ):
            layout.label(text="Keyframes or settings changed: Solve again", icon="ERROR")
        row = layout.row(align=True)
        row.operator("fpc.apply_solve", icon="ACTION")
        row.operator("fpc.export_weights", text="", icon="EXPORT")


CLASSES = (FPC_UL_keyframes, FPC_PT_solve)
