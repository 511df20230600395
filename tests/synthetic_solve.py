"""A tiny rig and solve cache for Blender-side solve tests (no encoder, no rendering)."""

from __future__ import annotations

import numpy as np

KEYS = ["jawOpen", 'eye"Blink_L', "mouthSmile_L"]


def make_rig(bpy, name: str = "Face", keys: list[str] = KEYS):
    """A one-triangle mesh with a Basis and ``keys`` (all at 0) in the current scene."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.shape_key_add(name="Basis")
    for key in keys:
        obj.shape_key_add(name=key).value = 0.0
    return obj


def write_solve_cache(folder, keys: list[str] = KEYS, frames: int = 48):
    """A synthetic solve cache in ``folder``: a library of the neutral pose and one pose
    per key, a take sweeping through them; returns the :class:`SolveInputs`."""
    from fpc.core.common.images import write_png
    from fpc.core.rig.spec import RigSpec
    from fpc.core.solve.inputs import SolveInputs

    rig = RigSpec.from_names(keys)
    lib = np.vstack([np.zeros(len(keys)), np.eye(len(keys))]).astype(np.float32)
    lib_codes = np.eye(len(lib), 8)
    t = np.linspace(0, len(lib) - 1, frames)
    codes = np.stack([np.interp(t, np.arange(len(lib)), lib_codes[:, j]) for j in range(8)], 1)
    for j in range(len(lib)):
        write_png(folder / f"thumbnails/{j:05d}.png", np.full((16, 16, 3), 40 * j, np.uint8))
    inputs = SolveInputs(
        key_names=keys,
        halves=rig.halves,
        take_codes={"upper": codes, "lower": codes},
        library_codes={"upper": lib_codes, "lower": lib_codes},
        library_weights=lib,
        library_names=["neutral", *keys],
        fps=24.0,
        frame_start=1,
        take_name="take_07",
        thumbnails=[f"thumbnails/{j:05d}.png" for j in range(len(lib))],
    )
    inputs.save(folder)
    return inputs
