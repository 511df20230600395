"""The "Rig" sub-panel: target rig, identities, key halves/mirrors, landmarks, pose library."""

from __future__ import annotations

import bpy

from ..core.rig.spec import RigError
from ..fpc_addon.bpy_io import landmarks
from ..fpc_addon.bpy_io import rig as rig_io
from ..fpc_addon.props.rig import LANDMARKS_PREVIEW, landmark_count
from .main import FPCSubPanel


class FPC_UL_identities(bpy.types.UIList):
    """Identity meshes with an include toggle."""

    bl_idname = "FPC_UL_identities"

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        obj = item.object
        row = layout.row(align=True)
        row.prop(item, "include", text="")
        if obj is None:
            row.label(text="(deleted)", icon="ERROR")
            return
        target = data.target
        row.label(text=obj.name, icon="OUTLINER_OB_MESH" if obj != target else "SHAPEKEY_DATA")


class FPC_PT_rig(FPCSubPanel, bpy.types.Panel):
    bl_idname = "FPC_PT_rig"
    bl_label = "Rig"
    settings_name = "fpc_rig"

    def draw(self, context):
        layout = self.layout
        props = context.scene.fpc_rig
        row = layout.row(align=True)
        row.prop(props, "target", text="")
        row.operator("fpc.set_target_rig", text="", icon="EYEDROPPER")
        obj = props.target
        if obj is None:
            layout.label(text="Select a mesh with shape keys and set it as target", icon="INFO")
            layout.label(text="or start from FPC's sample head:")
            big = layout.row()
            big.scale_y = 1.5
            big.operator("fpc.add_sample_rig", text="Add Sample Head", icon="USER")
            self._draw_pose_source(layout, props)
            return
        row.operator("fpc.add_sample_rig", text="", icon="USER")
        try:
            spec = rig_io.rig_spec_from_object(obj)
        except RigError as exc:
            layout.label(text=str(exc), icon="ERROR")
            return
        self._draw_summary(layout, spec)
        self._draw_identities(layout, props)
        self._draw_active_key(layout, obj, spec)
        self._draw_landmarks(layout, context, obj)
        self._draw_pose_source(layout, props)

    def _draw_summary(self, layout, spec) -> None:
        upper = sum(h == "upper" for h in spec.halves)
        col = layout.column(align=True)
        col.label(text=f"{spec.size} keys: {upper} upper, {spec.size - upper} lower")
        col.label(text=f"{len(spec.mirror_pairs())} mirror pairs")
        if spec.unassigned:
            shown = ", ".join(spec.unassigned[:3]) + (" ..." if len(spec.unassigned) > 3 else "")
            col.label(text=f"{len(spec.unassigned)} keys without a half rule (lower): {shown}",
                      icon="ERROR")  # fmt: skip

    def _draw_identities(self, layout, props) -> None:
        box = layout.box()
        row = box.row()
        row.label(text="Identities", icon="COMMUNITY")
        row.operator("fpc.refresh_identities", text="", icon="FILE_REFRESH")
        box.template_list(
            "FPC_UL_identities", "", props, "identities", props, "active_identity", rows=3
        )

    def _draw_active_key(self, layout, obj, spec) -> None:
        box = layout.box()
        key = obj.active_shape_key
        reference = obj.data.shape_keys.reference_key.name
        if key is None or key.name == reference:
            box.label(text="Select a shape key to override its half or twin", icon="INFO")
            return
        i = spec.key_names.index(key.name)
        box.label(text=key.name, icon="SHAPEKEY_DATA")
        row = box.row(align=True)
        row.label(text=f"Half: {spec.halves[i]}")
        row.operator("fpc.set_key_half", text="Upper").half = "upper"
        row.operator("fpc.set_key_half", text="Lower").half = "lower"
        row.operator("fpc.set_key_half", text="", icon="LOOP_BACK").half = "RULE"
        twin = spec.key_names[spec.mirror[i]]
        row = box.row(align=True)
        row.label(text=f"Mirror: {'centre' if twin == key.name else twin}")
        row.operator("fpc.set_key_mirror", text="Set Twin", icon="MOD_MIRROR")
        row = box.row()
        row.operator("fpc.clear_rig_overrides", icon="X")

    def _draw_landmarks(self, layout, context, obj) -> None:
        box = layout.box()
        count = landmark_count(obj.data)
        box.label(
            text=f"Landmarks: {count} of {landmarks.COUNT} set",
            icon="CHECKMARK" if count == landmarks.COUNT else "VERTEXSEL",
        )
        row = box.row(align=True)
        if context.edit_object == obj:
            props = context.scene.fpc_rig
            row.prop(props, "landmark_index", text="")
            row.operator("fpc.assign_landmark", text="Assign").index = props.landmark_index
        else:
            row.label(text="Edit Mode: select a vertex to assign")
        row.operator("fpc.clear_landmarks", text="", icon="X")
        if context.edit_object != obj:
            box.operator("fpc.find_landmarks", icon="VIEWZOOM")
        image = bpy.data.images.get(LANDMARKS_PREVIEW)  # what Find Landmarks found, to check
        if image is not None and image.preview is not None and image.preview.icon_id:
            box.template_icon(icon_value=image.preview.icon_id, scale=8.0)

    def _draw_pose_source(self, layout, props) -> None:
        box = layout.box()
        row = box.row(align=True)
        row.prop(props, "pose_source")
        row.operator("fpc.check_pose_library", text="", icon="VIEWZOOM")
        if props.pose_source == "ACTION":
            box.prop_search(props, "pose_action", bpy.data, "actions")
        elif props.pose_source == "FILE":
            box.prop(props, "pose_file")


CLASSES = (FPC_UL_identities, FPC_PT_rig)
