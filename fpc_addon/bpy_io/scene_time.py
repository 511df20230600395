"""Match a scene's frame rate and frame range to a take."""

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
