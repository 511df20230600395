"""Rig step: pick the target rig and its identities, fix halves/mirror twins, landmarks."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import bpy

from ..core.rig.poses import PoseLibraryError
from ..core.rig.spec import LOWER, UPPER, RigError, RigSpec
from ..fpc_addon.bpy_io import landmarks
from ..fpc_addon.bpy_io import rig as rig_io
from ..fpc_addon.bpy_io.poses import resolve_pose_library
from ..fpc_addon.jobs.job_operator import JobOperatorMixin
from ..fpc_addon.polls import allowed_unless
from ..fpc_addon.props import rig as props_rig
from ..fpc_addon.props.capture import work_folder


def _target(context) -> bpy.types.Object | None:
    props = getattr(context.scene, "fpc_rig", None)
    return props.target if props is not None else None


def _active_key_name(obj: bpy.types.Object | None) -> str | None:
    """The active shape key's name, unless it is the reference (Basis) key."""
    if not rig_io.has_shape_keys(obj):
        return None
    key = obj.active_shape_key
    if key is None or key.name == obj.data.shape_keys.reference_key.name:
        return None
    return key.name


def refresh_identities(context) -> int:
    """Rebuild the identities list from the scene, keeping existing include flags."""
    props = context.scene.fpc_rig
    keep = {item.object.name: item.include for item in props.identities if item.object}
    found = rig_io.find_identities(context.scene, props.target)
    props.identities.clear()
    for obj in found:
        item = props.identities.add()
        item.object = obj
        item.include = keep.get(obj.name, True)
    props.active_identity = min(props.active_identity, max(len(found) - 1, 0))
    return len(found)


def _change_overrides(
    obj: bpy.types.Object, change: Callable[[dict[str, str], dict[str, str]], None]
) -> RigSpec:
    """Apply ``change(halves, mirror)`` (edits in place) to the overrides stored on ``obj``.

    Validates and stores the result; returns the rig spec with the new overrides.
    """
    halves, mirror = rig_io.load_overrides(obj)
    change(halves, mirror)
    rig_io.store_overrides(obj, halves, mirror)
    return rig_io.rig_spec_from_object(obj)


def _identities_text(count: int) -> str:
    return f"{count} identit{'y' if count == 1 else 'ies'}"


class FPC_OT_set_target_rig(bpy.types.Operator):
    """Use the active mesh as the target rig and find identities with the same shape keys"""

    bl_idname = "fpc.set_target_rig"
    bl_label = "Set Target Rig"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return allowed_unless(
            cls,
            obj is None or obj.type != "MESH" or not hasattr(context.scene, "fpc_rig"),
            "Select a mesh with shape keys",
        )

    def execute(self, context):
        obj = context.active_object
        try:
            spec = rig_io.rig_spec_from_object(obj)
        except RigError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        context.scene.fpc_rig.target = obj
        count = refresh_identities(context)
        self.report(
            {"INFO"},
            f"{obj.name}: {spec.size} shape keys, {len(spec.mirror_pairs())} mirror pairs, "
            f"{_identities_text(count)}",
        )
        return {"FINISHED"}


class FPC_OT_refresh_identities(bpy.types.Operator):
    """Find every mesh whose shape keys match the target rig's exactly"""

    bl_idname = "fpc.refresh_identities"
    bl_label = "Refresh Identities"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return allowed_unless(cls, _target(context) is None, "Set the target rig first")

    def execute(self, context):
        try:
            count = refresh_identities(context)
        except RigError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"{_identities_text(count)} with matching keys")
        return {"FINISHED"}


class FPC_OT_set_key_half(bpy.types.Operator):
    """Put the target rig's active shape key in the upper or lower half (or back to the name rule)"""

    bl_idname = "fpc.set_key_half"
    bl_label = "Set Key Half"
    bl_options = {"REGISTER", "UNDO"}

    half: bpy.props.EnumProperty(
        name="Half",
        items=(
            (UPPER, "Upper", "Brows, eyes, upper cheeks and nose"),
            (LOWER, "Lower", "Jaw, mouth, lower cheeks"),
            ("RULE", "By Name", "Remove the override; the name rule decides"),
        ),
        default=UPPER,
    )

    @classmethod
    def poll(cls, context):
        return allowed_unless(
            cls,
            _active_key_name(_target(context)) is None,
            "Select a shape key of the target rig (not the Basis)",
        )

    def execute(self, context):
        obj = _target(context)
        name = _active_key_name(obj)

        def change(halves: dict[str, str], mirror: dict[str, str]) -> None:
            if self.half == "RULE":
                halves.pop(name, None)
            else:
                halves[name] = self.half

        try:
            spec = _change_overrides(obj, change)
        except RigError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        half = spec.halves[spec.key_names.index(name)]
        self.report({"INFO"}, f"{name}: {half} half{' (by name)' if self.half == 'RULE' else ''}")
        return {"FINISHED"}


class FPC_OT_set_key_mirror(bpy.types.Operator):
    """Set the mirror twin of the target rig's active shape key"""

    bl_idname = "fpc.set_key_mirror"
    bl_label = "Set Mirror Twin"
    bl_options = {"REGISTER", "UNDO"}

    twin: bpy.props.StringProperty(
        name="Twin", description="Shape key that mirrors the active one; empty: a centre key"
    )
    reset: bpy.props.BoolProperty(
        name="By Name", description="Remove the override; the naming convention decides"
    )

    @classmethod
    def poll(cls, context):
        return allowed_unless(
            cls,
            _active_key_name(_target(context)) is None,
            "Select a shape key of the target rig (not the Basis)",
        )

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "reset")
        row = layout.row()
        row.enabled = not self.reset
        row.prop_search(self, "twin", _target(context).data.shape_keys, "key_blocks")

    def execute(self, context):
        obj = _target(context)
        name = _active_key_name(obj)
        if not self.reset and self.twin == obj.data.shape_keys.reference_key.name:
            self.report({"ERROR"}, f"{self.twin} is the reference key; pick a shape key or none")
            return {"CANCELLED"}

        def change(halves: dict[str, str], mirror: dict[str, str]) -> None:
            # A pair is one relation: drop every override that touches either key.
            involved = {name} if self.reset else {name, self.twin}
            for key in [k for k, v in mirror.items() if k in involved or v in involved]:
                del mirror[key]
            if not self.reset:
                mirror[name] = "" if self.twin == name else self.twin

        try:
            spec = _change_overrides(obj, change)
        except RigError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        j = spec.mirror[spec.key_names.index(name)]
        twin = spec.key_names[j]
        self.report({"INFO"}, f"{name}: {'centre key' if twin == name else 'mirrors ' + twin}")
        return {"FINISHED"}


class FPC_OT_clear_rig_overrides(bpy.types.Operator):
    """Forget every half and mirror override of the target rig (name rules decide again)"""

    bl_idname = "fpc.clear_rig_overrides"
    bl_label = "Clear Rig Overrides"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = _target(context)
        return allowed_unless(
            cls,
            obj is None or rig_io.OVERRIDES_PROP not in obj,
            "The target rig has no half or mirror overrides",
        )

    def execute(self, context):
        obj = _target(context)
        del obj[rig_io.OVERRIDES_PROP]
        self.report({"INFO"}, f"{obj.name}: rig overrides cleared")
        return {"FINISHED"}


class FPC_OT_check_pose_library(bpy.types.Operator):
    """Load the chosen pose library for the target rig and report its poses and unmatched keys"""

    bl_idname = "fpc.check_pose_library"
    bl_label = "Check Pose Library"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        return allowed_unless(
            cls,
            not rig_io.has_shape_keys(_target(context)),
            "Set a target rig with shape keys first",
        )

    def execute(self, context):
        props = context.scene.fpc_rig
        try:
            keys = rig_io.shape_key_names(props.target)
            library, unknown = resolve_pose_library(props.pose_library_spec(), keys)
        except (RigError, PoseLibraryError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        moved = set(library.moved_keys())
        text = f"{library.source}: {len(library)} poses moving {len(moved)} of {len(keys)} rig keys"
        still = [k for k in keys if k not in moved]
        if still:  # core.rig.poses.solved_keys: a capture leaves them as they are
            shown = ", ".join(still[:6]) + (" ..." if len(still) > 6 else "")
            text += f"; captures leave the other {len(still)} as they are ({shown})"
        if unknown:
            shown = ", ".join(unknown[:6]) + (" ..." if len(unknown) > 6 else "")
            self.report({"WARNING"}, f"{text}; {len(unknown)} library keys not on the rig: {shown}")
        else:
            self.report({"INFO"}, text)
        return {"FINISHED"}


class FPC_OT_assign_landmark(bpy.types.Operator):
    """Mark the selected vertex as an iBUG-68 landmark (Edit Mode, one vertex selected)"""

    bl_idname = "fpc.assign_landmark"
    bl_label = "Assign Landmark"
    bl_options = {"REGISTER", "UNDO"}

    index: bpy.props.IntProperty(
        name="Landmark",
        description="iBUG 68-point index: 0-16 jaw, 17-26 brows, 27-35 nose, 36-47 eyes, "
        "48-67 lips",
        min=0,
        max=landmarks.COUNT - 1,
    )

    @classmethod
    def poll(cls, context):
        obj = context.edit_object
        return allowed_unless(
            cls, obj is None or obj.type != "MESH", "Edit the rig's mesh and select one vertex"
        )

    def execute(self, context):
        obj = context.edit_object
        selected = landmarks.selected_vertices(obj.data)
        if len(selected) != 1:
            self.report(
                {"ERROR"},
                f"{obj.name}: select exactly one vertex to assign landmark {self.index} "
                f"({len(selected)} selected)",
            )
            return {"CANCELLED"}
        vertex = selected[0]
        previous = landmarks.assign_vertex(obj.data, vertex, self.index)
        props_rig.forget_landmarks()
        props = getattr(context.scene, "fpc_rig", None)
        if props is not None and props.landmark_index == self.index:
            props.landmark_index = min(self.index + 1, landmarks.COUNT - 1)
        moved = f" (was vertex {previous})" if previous is not None else ""
        count = landmarks.marked_count(obj.data)
        self.report(
            {"INFO"},
            f"{obj.name}: landmark {self.index} = vertex {vertex}{moved}; "
            f"{count} of {landmarks.COUNT} set",
        )
        return {"FINISHED"}


class FPC_OT_clear_landmarks(bpy.types.Operator):
    """Remove every landmark assignment from the mesh"""

    bl_idname = "fpc.clear_landmarks"
    bl_label = "Clear Landmarks"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = context.edit_object or _target(context)
        return allowed_unless(
            cls, obj is None or obj.type != "MESH", "Set the target rig or edit a mesh"
        )

    def execute(self, context):
        obj = context.edit_object or _target(context)
        cleared = landmarks.clear_landmarks(obj.data)
        props_rig.forget_landmarks()
        if cleared:
            self.report({"INFO"}, f"{obj.name}: landmarks cleared")
        else:
            self.report({"INFO"}, f"{obj.name}: had no landmarks")
        return {"FINISHED"}


def landmark_job_files(target) -> tuple[Path, Path]:
    """Where *Find Landmarks*' worker writes the vertices (JSON) and the preview (PNG) of
    ``target``: the rig's cache folder beside the saved file (``<blend>_fpc``)."""
    if not bpy.data.filepath:
        raise ValueError("save the .blend first: the worker reads the rig from the saved file")
    folder = work_folder(bpy.context.scene)
    stem = bpy.path.clean_name(target.name)
    return folder / f"landmarks-{stem}.json", folder / f"landmarks-{stem}.png"


class FPC_OT_find_landmarks(JobOperatorMixin, bpy.types.Operator):
    """Find the rig's 68 landmark vertices: the face mesh reads a front render of the rig and each point takes the skin's vertex under it (every identity of the same topology too). Check the picture and fix points with Assign"""

    bl_idname = "fpc.find_landmarks"
    bl_label = "Find Landmarks"
    bl_options = {"REGISTER", "UNDO"}

    job_kind = "find_landmarks"
    job_label = "Find landmarks"

    @classmethod
    def poll(cls, context):
        obj = _target(context)
        if not allowed_unless(
            cls, obj is None or obj.type != "MESH", "Set a mesh as the target rig first"
        ):
            return False
        if not allowed_unless(cls, context.mode != "OBJECT", "Leave Edit Mode first"):
            return False
        return cls.job_poll()

    def invoke(self, context, event):
        count = landmarks.marked_count(_target(context).data)
        if count:
            return context.window_manager.invoke_confirm(
                self,
                event,
                title="Replace the rig's landmarks?",
                message=f"{count} of {landmarks.COUNT} are set; Undo brings them back",
                icon="WARNING",
            )
        return self.execute(context)

    def job_argv(self, context) -> list[str]:
        target = _target(context)
        vertices, preview = landmark_job_files(target)
        argv = ["find-landmarks", "--blend", bpy.data.filepath, "--target", target.name]
        return argv + [
            "--json",
            str(vertices),
            "--preview",
            str(preview),
            "--replace",
            "--overwrite",
        ]

    @classmethod
    def job_finished(cls, scene, job) -> str:
        from ..fpc_addon.render.landmark_finder import apply_landmarks, load_vertices

        target = scene.fpc_rig.target
        vertices_path, preview_path = landmark_job_files(target)
        vertices = load_vertices(vertices_path, target)
        meshes = rig_io.find_identities(scene, target)
        skipped = apply_landmarks(meshes, vertices)
        props_rig.forget_landmarks()
        image = bpy.data.images.get(props_rig.LANDMARKS_PREVIEW)
        if image is None:
            image = bpy.data.images.load(str(preview_path))
            image.name = props_rig.LANDMARKS_PREVIEW
        else:
            image.filepath = str(preview_path)
            image.reload()
        image.preview_ensure()  # the Rig panel shows it
        note = f"; {', '.join(skipped)} left (another topology)" if skipped else ""
        return (
            f"{target.name}: 68 landmarks found on {len(meshes) - len(skipped)} objects{note}; "
            f"check them in the Rig panel or the image '{props_rig.LANDMARKS_PREVIEW}' and "
            "fix any with Assign"
        )


class FPC_OT_add_sample_rig(bpy.types.Operator):
    """Build the sample head (identities sharing ARKit shape keys) and make it the target rig"""

    bl_idname = "fpc.add_sample_rig"
    bl_label = "Add Sample Head"
    bl_options = {"REGISTER", "UNDO"}

    identities: bpy.props.IntProperty(
        name="Identities",
        description="Number of heads (identities) to build; the first is the target rig",
        default=8,
        min=1,
        soft_max=16,
    )
    seed: bpy.props.IntProperty(
        name="Seed", description="Random seed of the identities' proportions and colours", min=0
    )

    @classmethod
    def poll(cls, context):
        return allowed_unless(
            cls,
            context.mode != "OBJECT" or not hasattr(context.scene, "fpc_rig"),
            "Go to Object Mode to add the sample head",
        )

    def execute(self, context):
        from ..fpc_addon.bpy_io import sample_rig  # builds the head geometry: load only when used

        origin = tuple(context.scene.cursor.location)
        objects = sample_rig.build_sample_rig(self.identities, self.seed, origin=origin)
        target = objects[0]
        context.scene.fpc_rig.target = target
        count = refresh_identities(context)
        context.view_layer.update()  # bases of the new collection's objects appear here
        if target.name in context.view_layer.objects:
            context.view_layer.objects.active = target
        collection = target.users_collection[0].name
        self.report(
            {"INFO"},
            f"{collection}: {len(objects)} heads at the 3D cursor; target rig {target.name}, "
            f"{_identities_text(count)} with matching keys",
        )
        return {"FINISHED"}


CLASSES = (
    FPC_OT_set_target_rig,
    FPC_OT_refresh_identities,
    FPC_OT_set_key_half,
    FPC_OT_set_key_mirror,
    FPC_OT_clear_rig_overrides,
    FPC_OT_check_pose_library,
    FPC_OT_assign_landmark,
    FPC_OT_clear_landmarks,
    FPC_OT_find_landmarks,
    FPC_OT_add_sample_rig,
)
