"""Scene settings of the rig step: target rig, identities, pose-library source.

Stored as ``bpy.types.Scene.fpc_rig``. Halves/mirror overrides live on the rig object
itself (custom property, see :mod:`.rig_io`) so they travel with the rig.
"""

from __future__ import annotations

import bpy

from ..bpy_io import landmarks
from ..bpy_io.poses import BUILTIN
from . import ui_cache

_LANDMARKS = "landmarks"
LANDMARKS_PREVIEW = "FPC Landmarks Preview"  # the image Find Landmarks leaves to check


def _is_mesh(self, obj: bpy.types.Object) -> bool:
    return obj.type == "MESH"


class FPC_PG_identity(bpy.types.PropertyGroup):
    """One identity mesh (same shape keys as the target) and whether to use it."""

    object: bpy.props.PointerProperty(name="Object", type=bpy.types.Object, poll=_is_mesh)
    include: bpy.props.BoolProperty(
        name="Include",
        description="Render this identity into the training dataset",
        default=True,
    )


class FPC_PG_rig(bpy.types.PropertyGroup):
    """The target rig and what goes with it."""

    target: bpy.props.PointerProperty(
        name="Target Rig",
        description="Mesh whose shape keys FPC solves for (the animated character)",
        type=bpy.types.Object,
        poll=_is_mesh,
    )
    identities: bpy.props.CollectionProperty(type=FPC_PG_identity)
    active_identity: bpy.props.IntProperty(name="Active Identity", default=0, min=0)
    pose_source: bpy.props.EnumProperty(
        name="Pose Library",
        description="Where the library of expressions comes from",
        items=(
            ("BUILTIN", "Built-in", "FPC's built-in ARKit expression library"),
            ("ACTION", "Action", "Every keyed frame of a shape-key Action is a pose"),
            ("FILE", "File", "A pose library .json file"),
        ),
        default="BUILTIN",
    )
    pose_action: bpy.props.StringProperty(
        name="Action", description="Action whose keyed frames are the library's poses"
    )
    pose_file: bpy.props.StringProperty(
        name="File", description="Pose library .json file", subtype="FILE_PATH"
    )
    landmark_index: bpy.props.IntProperty(
        name="Landmark",
        description="iBUG-68 index the next Assign Landmark writes (advances after each)",
        min=0,
        max=67,
    )

    def pose_library_spec(self) -> str:
        """The ``spec`` argument of :func:`.pose_io.resolve_pose_library`."""
        if self.pose_source == "ACTION":
            return self.pose_action
        if self.pose_source == "FILE":
            return self.pose_file
        return BUILTIN

    def included_identities(self) -> list[bpy.types.Object]:
        """The target followed by every other included identity object."""
        out = [self.target] if self.target is not None else []
        for item in self.identities:
            if item.include and item.object is not None and item.object not in out:
                out.append(item.object)
        return out


def landmark_count(mesh: bpy.types.Mesh) -> int:
    """How many landmarks ``mesh`` has marked, for the panel: read once (a walk over every
    vertex) and kept until :func:`forget_landmarks`, an undo or a file load."""
    return ui_cache.cached(_LANDMARKS, mesh.session_uid, lambda: landmarks.marked_count(mesh))


def forget_landmarks() -> None:
    """The landmarks of some mesh changed (the landmark operators call this)."""
    ui_cache.invalidate(_LANDMARKS)


CLASSES = (FPC_PG_identity, FPC_PG_rig)


def register_properties() -> None:
    bpy.types.Scene.fpc_rig = bpy.props.PointerProperty(type=FPC_PG_rig)


def unregister_properties() -> None:
    del bpy.types.Scene.fpc_rig
