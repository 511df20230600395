"""A scene's time and animation from a take: frame rate, frame range, the solved action."""

from __future__ import annotations

import bpy


def match_scene_to_take(
    scene: bpy.types.Scene, fps: float, frame_count: int, frame_start: int = 1
) -> None:
    """Set ``scene``'s fps (as fps / fps_base, so 29.97 stays exact) and frame range to
    ``frame_count`` frames from ``frame_start``."""
    fps = float(fps) or 25.0
    scene.render.fps = max(int(round(fps)), 1)
    scene.render.fps_base = scene.render.fps / fps
    scene.frame_start = frame_start
    scene.frame_end = frame_start + max(int(frame_count), 1) - 1


def apply_solve(
    scene: bpy.types.Scene, target: bpy.types.Object, inputs, weights
) -> bpy.types.Action:
    """Write solved ``weights (T, m)`` onto ``target`` as a new shape-key action named after
    the take (its old action is kept) and match ``scene``'s time to the take, so the
    animation plays at the take's speed over exactly its frames. The one apply behind the
    CLI and the Solve panel. ``inputs``: the take's :class:`core.solve.proposals.SolveInputs`."""
    from ...core.rig.spec import RigError
    from .fcurves import write_shape_key_action

    if target.data is None or getattr(target.data, "shape_keys", None) is None:
        raise RigError(f"{target.name}: has no shape keys")
    action = write_shape_key_action(
        target.data.shape_keys, inputs.key_names, weights, inputs.frame_start, inputs.take_name
    )
    match_scene_to_take(scene, inputs.fps, inputs.frame_count, inputs.frame_start)
    return action
