"""Solved weights <-> shape-key F-curves on a rig's Key, on Blender 4.2 to 5.x.

Blender 4.4+ keeps F-curves in a channelbag per action slot (4.2: flat on the action);
a shape-key curve belongs to the Key datablock with data path ``key_blocks["name"].value``. Curves are written in
bulk (``keyframe_points.add(n)`` + ``foreach_set("co", float32)``), linear between
frames, into a *new* action: an action the Key already had keeps a fake user so it
survives, and the user can switch back to it.
"""

from __future__ import annotations

import bpy
import numpy as np
from bpy_extras import anim_utils

from ...core.rig.spec import RigError

_LINEAR = 1  # index of 'LINEAR' in the keyframe interpolation enum (CONSTANT, LINEAR, BEZIER...)


def shape_key_data_path(name: str) -> str:
    """``key_blocks["name"].value`` with the name escaped as Blender does."""
    return f'key_blocks["{bpy.utils.escape_identifier(name)}"].value'


def layered_actions() -> bool:
    """True on Blender 4.4+, where an Action keeps its F-curves per slot in channelbags.

    There the flat ``action.fcurves`` of 4.2 still exists on 4.4/4.5 but writes into a
    legacy slot that is not assigned to anything, so the curves animate nothing."""
    return bpy.app.version >= (4, 4, 0)


def channelbag_for(action: bpy.types.Action, slot):
    """The channelbag of ``slot`` in ``action``'s first layer and keyframe strip, made where
    missing (Blender 4.4+)."""
    ensure = getattr(anim_utils, "action_ensure_channelbag_for_slot", None)  # 4.5+
    if ensure is not None:
        return ensure(action, slot)
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def curve_factory(action: bpy.types.Action, anim, owner: bpy.types.ID, group: str):
    """A function ``new(data_path, index=0) -> FCurve`` adding curves of ``owner`` (a Key,
    an Object...) to ``action``, in group ``group``. ``action`` must already be assigned
    to ``anim`` (``owner``'s animation data).

    Blender 4.4+: into the channelbag of a new slot for the owner, assigned to it.
    Blender 4.2/4.3: the flat ``action.fcurves`` (group keyword ``action_group``).
    """
    if not layered_actions():
        return lambda path, index=0: action.fcurves.new(path, index=index, action_group=group)
    slot = action.slots.new(id_type=owner.id_type, name=owner.name)
    anim.action_slot = slot
    bag = channelbag_for(action, slot)
    curve_group = bag.groups.get(group) or bag.groups.new(group)

    def new(path: str, index: int = 0):
        curve = bag.fcurves.new(path, index=index)
        curve.group = curve_group
        return curve

    return new


def write_action(
    owner: bpy.types.ID,
    curves: list[tuple[str, int, np.ndarray]],
    frame_start: int = 1,
    action_name: str = "FPC",
) -> bpy.types.Action:
    """A new action on ``owner`` with one linear F-curve per ``(data_path, index, values
    (T,))``, row t at frame ``frame_start + t``, written in bulk. The owner's previous
    action gets ``use_fake_user`` and is kept."""
    anim = owner.animation_data or owner.animation_data_create()
    if anim.action is not None:
        anim.action.use_fake_user = True
    action = bpy.data.actions.new(action_name)
    anim.action = action
    new_curve = curve_factory(action, anim, owner, "FPC")
    for path, index, values in curves:
        values = np.asarray(values, np.float32)
        t = len(values)
        co = np.empty((t, 2), np.float32)
        co[:, 0] = frame_start + np.arange(t, dtype=np.float32)
        co[:, 1] = values
        curve = new_curve(path, index)
        curve.keyframe_points.add(t)
        curve.keyframe_points.foreach_set("co", co.ravel())
        curve.keyframe_points.foreach_set("interpolation", np.full(t, _LINEAR, np.int32))
        curve.update()
    return action


def action_curves(action: bpy.types.Action | None, anim) -> list:
    """Every F-curve of ``action`` that animates ``anim``'s slot (all curves before 4.4)."""
    if action is None:
        return []
    if not layered_actions():
        return list(action.fcurves)
    bag = anim_utils.action_get_channelbag_for_slot(action, getattr(anim, "action_slot", None))
    return list(bag.fcurves) if bag is not None else []


def every_curve(action: bpy.types.Action) -> list:
    """Every F-curve of ``action``, whatever it animates (all its slots from 4.4 on)."""
    if not layered_actions():
        return list(action.fcurves)
    return [
        curve
        for layer in action.layers
        for strip in layer.strips
        for bag in strip.channelbags
        for curve in bag.fcurves
    ]


def shape_key_curves(action: bpy.types.Action) -> dict[str, object]:
    """Shape-key name -> its F-curve in ``action`` (``key_blocks["name"].value``)."""
    prefix, suffix = 'key_blocks["', '"].value'
    return {
        c.data_path[len(prefix) : -len(suffix)]: c
        for c in every_curve(action)
        if c.data_path.startswith(prefix) and c.data_path.endswith(suffix)
    }


def _check_keys(key: bpy.types.Key, key_names: list[str]) -> None:
    missing = [n for n in key_names if n not in key.key_blocks]
    if missing:
        owner = getattr(key.user, "name", key.name)
        raise RigError(
            f"{owner}: shape keys {', '.join(missing[:8])} not found on the rig; solve for "
            "this rig's keys (the encoder/keyframes were made for another rig)"
        )


def write_shape_key_action(
    key: bpy.types.Key,
    key_names: list[str],
    weights: np.ndarray,
    frame_start: int = 1,
    action_name: str = "FPC",
) -> bpy.types.Action:
    """Write ``weights (T, m)`` as one linear F-curve per key into a new action on ``key``.

    Frame of row t is ``frame_start + t``. Returns the new action (assigned to the Key with
    its own slot). A previously assigned action gets ``use_fake_user`` and is kept.
    """
    weights = np.asarray(weights, np.float32)
    if weights.ndim != 2 or weights.shape[1] != len(key_names):
        raise ValueError(f"weights {weights.shape} do not match {len(key_names)} shape keys")
    _check_keys(key, key_names)
    curves = [(shape_key_data_path(n), 0, weights[:, j]) for j, n in enumerate(key_names)]
    return write_action(key, curves, frame_start, action_name)


def read_shape_key_action(
    key: bpy.types.Key, key_names: list[str], frames: np.ndarray | list[float]
) -> np.ndarray:
    """Evaluate the Key's assigned action at ``frames``: ``(T, m)`` float32.

    Keys without a curve read their current static value.
    """
    _check_keys(key, key_names)
    frames = np.asarray(frames, np.float64)
    out = np.empty((len(frames), len(key_names)), np.float32)
    anim = key.animation_data
    by_path = {c.data_path: c for c in action_curves(getattr(anim, "action", None), anim)}
    for j, name in enumerate(key_names):
        curve = by_path.get(shape_key_data_path(name))
        if curve is None:
            out[:, j] = key.key_blocks[name].value
        else:
            out[:, j] = [curve.evaluate(f) for f in frames]
    return out
