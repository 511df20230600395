"""State that belongs to the file: a file load forgets the solve, the live preview never
writes one file's (or scene's) solve onto another rig, undo of a keyframe edit leaves no
solved weights behind, and the panels read the disk once, not on every redraw."""

from __future__ import annotations

import builtins
import os
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from synthetic_solve import KEYS, make_rig, write_solve_cache

bpy = pytest.importorskip("bpy")

from strict_layout import draw_panel  # noqa: E402


def _solved_scene(cache: Path, name: str = "Face"):
    """The current scene with a rig, the solve cache loaded, keyframes and a GP solve."""
    scene = bpy.context.scene
    scene.fpc_rig.target = make_rig(bpy, name)
    s = scene.fpc_solve
    s.inputs_dir = str(cache)  # changing the folder loads its cache
    s.method = "GP"
    assert bpy.ops.fpc.suggest_keyframes() == {"FINISHED"}
    assert bpy.ops.fpc.solve_take() == {"FINISHED"}
    return scene


def _key_values(obj) -> list[float]:
    return [obj.data.shape_keys.key_blocks[k].value for k in KEYS]


def test_a_file_load_forgets_the_solve_and_reads_the_new_files_cache(registered, tmp_path):
    from fpc.fpc_addon.props import solve as props_solve

    cache = tmp_path / "cache"
    write_solve_cache(cache)
    scene = _solved_scene(cache)
    assert props_solve.solved_weights(scene) is not None and props_solve.STATE.icons
    blend = tmp_path / "a.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))

    bpy.ops.wm.read_homefile()
    state = props_solve.STATE
    assert state.inputs is None and state.weights is None and state.solved_for is None
    assert state.icons == {} and state.previews is None and state.proposals == []
    assert not bpy.ops.fpc.apply_solve.poll()

    bpy.ops.wm.open_mainfile(filepath=str(blend))
    s = bpy.context.scene.fpc_solve
    assert props_solve.current_inputs(s).take_name == "take_07"  # read by load_post
    assert props_solve.STATE.weights is None  # the solve itself was not saved
    assert len(s.keyframes) == 3  # the keyframes were


def test_the_live_preview_never_writes_a_solve_onto_another_rig(registered, tmp_path):
    from fpc.fpc_addon.props import solve as props_solve

    cache = tmp_path / "cache"
    write_solve_cache(cache)
    scene = _solved_scene(cache)
    rig = scene.fpc_rig.target
    weights = props_solve.STATE.weights
    scene.frame_set(1 + 40)
    np.testing.assert_allclose(_key_values(rig), weights[40], atol=1e-6)  # this rig: yes

    # Another scene of the same file, its own rig and the same cache: not its solve.
    other = bpy.data.scenes.new("Other")
    bpy.context.window.scene = other
    other.fpc_rig.target = make_rig(bpy, "Face2")
    other.fpc_solve.inputs_dir = str(cache)
    other.frame_set(1 + 40)
    assert _key_values(other.fpc_rig.target) == [0.0, 0.0, 0.0]
    assert props_solve.STATE.weights is weights  # scene 1 keeps its solve meanwhile

    # Another file with a rig of the same name and keys, the same cache folder.
    bpy.context.window.scene = scene
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "a.blend"))
    bpy.ops.wm.read_homefile()
    new = bpy.context.scene
    new.fpc_rig.target = make_rig(bpy, "Face")
    new.fpc_solve.inputs_dir = str(cache)
    new.frame_set(1 + 40)
    assert _key_values(new.fpc_rig.target) == [0.0, 0.0, 0.0]


def test_undo_of_a_keyframe_edit_leaves_no_solved_weights_behind(registered, tmp_path):
    from fpc.fpc_addon.props import solve as props_solve

    cache = tmp_path / "cache"
    write_solve_cache(cache)
    scene = _solved_scene(cache)
    bpy.ops.ed.undo_push(message="solved")
    scene.frame_set(1 + 12)
    assert bpy.ops.fpc.add_keyframe() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="Add Keyframe")  # what Blender does after an UNDO operator
    assert props_solve.solved_weights(bpy.context.scene) is None  # keyframes changed
    assert not bpy.ops.fpc.apply_solve.poll()
    assert bpy.ops.fpc.solve_take() == {"FINISHED"}
    with_key = props_solve.STATE.weights
    assert props_solve.solved_weights(bpy.context.scene) is with_key

    assert bpy.ops.ed.undo() == {"FINISHED"}  # back to the three suggested keyframes
    scene = bpy.context.scene  # undo rebuilt the data: fetch it again
    assert [k.frame for k in scene.fpc_solve.keyframes] == [10, 30, 45]
    assert props_solve.solved_weights(scene) is None  # the 4-keyframe solve is stale
    assert not bpy.ops.fpc.apply_solve.poll() and not bpy.ops.fpc.export_weights.poll()
    with pytest.raises(RuntimeError, match="keyframes or solve settings changed"):
        bpy.ops.fpc.apply_solve()
    from fpc.panels.solve import FPC_PT_solve

    drawn = draw_panel(FPC_PT_solve, SimpleNamespace(scene=scene))
    assert drawn.drew("label", text="Keyframes or settings changed: Solve again", icon="ERROR")
    rig = scene.fpc_rig.target
    for block in rig.data.shape_keys.key_blocks:
        block.value = 0.0
    scene.frame_set(1 + 20)
    assert _key_values(rig) == [0.0, 0.0, 0.0]  # the stale solve is not previewed

    assert bpy.ops.ed.redo() == {"FINISHED"}  # the keyframes of that solve are back
    scene = bpy.context.scene
    assert props_solve.solved_weights(scene) is with_key
    assert bpy.ops.fpc.apply_solve.poll()


@contextmanager
def _disk_watch():
    """Inside the block, record every file-system query (calls go through unchanged)."""
    asked: list[str] = []
    patched = [(Path, n) for n in ("is_file", "is_dir", "exists", "iterdir", "stat", "glob")]
    patched += [(os.path, n) for n in ("isfile", "isdir", "exists")]
    patched += [(os, "listdir"), (os, "scandir"), (builtins, "open")]
    originals = [(owner, name, getattr(owner, name)) for owner, name in patched]

    def watch(owner, name, original):
        def call(*args, **kwargs):
            asked.append(f"{name}({args[0]})" if args else name)
            return original(*args, **kwargs)

        return call

    try:
        for owner, name, original in originals:
            setattr(owner, name, watch(owner, name, original))
        yield asked
    finally:
        for owner, name, original in originals:
            setattr(owner, name, original)


def _draw_and_poll_everything(context) -> None:
    import fpc

    for module in fpc._modules():
        for cls in getattr(module, "CLASSES", ()):
            poll = getattr(cls, "poll", None)
            if issubclass(cls, bpy.types.Panel) and (poll is None or poll(context)):
                draw_panel(cls, context)
    for name in dir(bpy.ops.fpc):
        getattr(bpy.ops.fpc, name).poll()


def test_panels_and_polls_read_the_disk_once_not_on_every_redraw(registered, tmp_path, monkeypatch):
    from fpc.fpc_addon.bpy_io import landmarks
    from fpc.fpc_addon.props import ui_cache
    from fpc.panels.motion import FPC_PT_motion

    scene = registered
    assert bpy.ops.fpc.add_sample_rig(identities=1) == {"FINISHED"}
    for name in ("a", "b"):
        (tmp_path / f"{name}.fpctake").mkdir()
    scene.fpc_motion.takes_dir = str(tmp_path)
    scene.fpc_motion.model_path = str(tmp_path / "motion.pt")
    scene.fpc_take.video = str(tmp_path / "actor.mp4")
    scene.fpc_dataset.output_dir = str(tmp_path / "ds")
    scene.fpc_solve.inputs_dir = str(tmp_path / "no_cache")
    walks = []
    count = landmarks.marked_count
    monkeypatch.setattr(landmarks, "marked_count", lambda mesh: walks.append(1) or count(mesh))
    context = SimpleNamespace(scene=scene, edit_object=None)

    _draw_and_poll_everything(context)  # the first redraw reads what it shows
    assert len(walks) == 1  # the rig's landmarks: one walk over its vertices
    with _disk_watch() as asked:
        _draw_and_poll_everything(context)  # later redraws only read the cache
        _draw_and_poll_everything(context)
    assert asked == [] and len(walks) == 1

    drawn = draw_panel(FPC_PT_motion, context)
    assert "2 takes found" in drawn.labels()
    (tmp_path / "c.fpctake").mkdir()
    ui_cache.clear()  # what a finished job, an undo or a file load does
    drawn = draw_panel(FPC_PT_motion, context)
    assert "3 takes found" in drawn.labels()


def test_a_solve_is_current_only_for_the_settings_it_read(registered, tmp_path):
    from fpc.fpc_addon.props import solve as props_solve

    cache = tmp_path / "cache"
    write_solve_cache(cache)
    scene = _solved_scene(cache)  # a GP solve
    s = scene.fpc_solve
    s.sigma_upper = 0.5
    assert props_solve.solved_weights(scene) is None  # the GP reads sigma
    s.sigma_upper = 0.0
    assert props_solve.solved_weights(scene) is not None
    s.method = "DENSE"
    assert bpy.ops.fpc.solve_take() == {"FINISHED"}
    s.smoothing = 2.0  # the dense solve does not read it
    assert props_solve.solved_weights(scene) is not None
    scene.fpc_rig.target = make_rig(bpy, "Other")
    assert props_solve.solved_weights(scene) is None  # solved for the other rig
