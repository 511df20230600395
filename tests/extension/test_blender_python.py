"""The extension inside a Blender whose Python has numpy but neither OpenCV nor torch.

Each test runs a script in a fresh subprocess of this venv's Python with an import
hook that makes ``cv2`` and ``torch`` unimportable (both ``import`` statements and
``importlib``), then drives the Blender-side paths through the bpy module: register,
the sample head, rendering a dataset (operator and CLI), applying a solve as F-curves
and drawing every panel.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("bpy")

REPO = Path(__file__).resolve().parents[2]

BLOCK_HEAVY = '''
import builtins, sys

BLOCKED = ("cv2", "torch")

class _Blocker:
    """A meta-path finder that refuses the packages Blender's Python lacks."""

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked: Blender Python)")
        return None

sys.meta_path.insert(0, _Blocker())
_real_import = builtins.__import__

def _guard(name, globals=None, locals=None, fromlist=(), level=0):
    if level == 0 and name.split(".")[0] in BLOCKED:
        raise ImportError(f"blocked {name}")
    return _real_import(name, globals, locals, fromlist, level)

builtins.__import__ = _guard

for _name in BLOCKED:  # the hook works for both ways of importing
    for _attempt in (lambda: __import__(_name), lambda: __import__("importlib").import_module(_name)):
        try:
            _attempt()
        except ImportError:
            continue
        raise AssertionError(f"{_name} is still importable")

def assert_not_loaded():
    loaded = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
    assert not loaded, f"heavy modules were imported: {loaded}"
'''


# bpy 4.2/4.5 as a module crash or hang in their own exit handlers (conftest.py:
# bpy_module_exits_badly); a script that got to its end leaves before them.
CLEAN_EXIT = """
import os as _os
if "bpy" in sys.modules and sys.modules["bpy"].app.version < (5, 0, 0):
    sys.stdout.flush()
    sys.stderr.flush()
    _os._exit(0)
"""


def _run(script: str, tmp_path: Path) -> str:
    path = tmp_path / "script.py"
    path.write_text(BLOCK_HEAVY + textwrap.dedent(script) + CLEAN_EXIT)
    pythonpath = os.pathsep.join([str(REPO.parent), str(REPO / "tests")])  # strict_layout
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=pythonpath)
    result = subprocess.run(
        [sys.executable, str(path), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env=env,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-4000:]
    return output


def _check_dataset(folder: Path, identities: int, samples: int, size: int) -> None:
    from fpc.core.common.images import read_png
    from fpc.core.rig.dataset import Dataset

    ds = Dataset.open(folder)
    assert ds.count_finished() == identities * samples
    for i in range(identities):
        for s in range(samples):
            image = read_png(ds.image_path(i, s))
            assert image.shape == (size, size, 3) and image.std() > 1.0  # a face, not blank
    landmarks = ds.landmarks()
    assert landmarks.shape == (identities, samples, 68, 2)
    assert np.isfinite(landmarks).all()
    assert (landmarks > 0).all() and (landmarks < size).all()


def test_register_sample_rig_render_apply_and_panels(tmp_path):
    out = _run(
        """
        import types
        from pathlib import Path

        import bpy
        import numpy as np

        import fpc

        tmp = Path(sys.argv[1])
        bpy.ops.wm.read_factory_settings(use_empty=True)
        fpc.register()
        fpc.register()  # a second register replaces the first
        scene = bpy.context.scene
        assert bpy.ops.fpc.add_sample_rig(identities=2) == {"FINISHED"}
        assert len(scene.fpc_rig.identities) == 2 and scene.fpc_rig.target is not None
        rig_setup = ("set_target_rig", "refresh_identities", "check_pose_library")
        for name in rig_setup:
            assert getattr(bpy.ops.fpc, name)() == {"FINISHED"}, name

        settings = scene.fpc_dataset
        settings.output_dir = str(tmp / "ds_op")
        settings.samples, settings.size, settings.engine = 2, 48, "workbench"
        assert bpy.ops.fpc.render_dataset() == {"FINISHED"}

        # F-curves from an existing solve (weights already computed).
        from fpc.fpc_addon.props import solve as props_solve

        target = scene.fpc_rig.target
        keys = [k.name for k in target.data.shape_keys.key_blocks[1:4]]
        inputs = types.SimpleNamespace(
            key_names=keys, frame_start=5, take_name="take1", fps=30.0, frame_count=4
        )
        weights = np.linspace(0, 1, 12, dtype=np.float32).reshape(4, 3)
        props_solve.set_solution(scene, inputs, weights)
        assert bpy.ops.fpc.apply_solve() == {"FINISHED"}
        action = target.data.shape_keys.animation_data.action
        assert "take1" in action.name
        target.data.shape_keys.key_blocks[keys[2]]  # exists
        scene.frame_set(8)  # frame_start 5 + 3: the last solved frame
        assert abs(target.data.shape_keys.key_blocks[keys[2]].value - 1.0) < 1e-5
        # The UI's apply matches scene time to the take, as the CLI does.
        assert (scene.frame_start, scene.frame_end, scene.render.fps) == (5, 8, 30)

        # The take preview needs OpenCV in Blender itself: its operator says so.
        assert not bpy.ops.fpc.refresh_take_preview.poll()
        scene.fpc_take.video = str(tmp / "clip.mp4")
        from fpc.fpc_addon.props import take as props_take

        assert props_take.update_preview(scene) == props_take.PREVIEW_NEEDS_OPENCV

        # Every panel's draw() runs, into a stand-in layout that checks each call against
        # UILayout's RNA; the UI lists draw their items likewise.
        from strict_layout import draw_list_items, draw_panel

        drawn = []
        for module in fpc._modules():
            for cls in getattr(module, "CLASSES", ()):
                poll = getattr(cls, "poll", None)
                if issubclass(cls, bpy.types.Panel) and (poll is None or poll(bpy.context)):
                    draw_panel(cls, bpy.context)
                    drawn.append(cls.__name__)
        assert {"FPC_PT_main", "FPC_PT_rig", "FPC_PT_dataset", "FPC_PT_take"} <= set(drawn), drawn
        from fpc.panels.rig import FPC_UL_identities

        rig = scene.fpc_rig
        items = draw_list_items(FPC_UL_identities, bpy.context, rig, "identities", "active_identity")
        assert len(items.find("label")) == 2

        fpc.unregister()
        assert not hasattr(bpy.types.Scene, "fpc_dataset")
        assert_not_loaded()
        print("DRAWN", ",".join(drawn))
        """,
        tmp_path,
    )
    assert "DRAWN" in out
    _check_dataset(tmp_path / "ds_op", identities=2, samples=2, size=48)


def test_cli_sample_rig_and_render_dataset(tmp_path):
    _run(
        """
        from pathlib import Path

        from fpc.fpc_addon.cli import main as cli

        tmp = Path(sys.argv[1])
        blend = tmp / "heads.blend"
        assert cli.main(["sample-rig", "--out", str(blend), "--identities", "2"]) == 0
        argv = ["render-dataset", "--blend", str(blend), "--out", str(tmp / "ds_cli")]
        assert cli.main(argv + ["--samples", "2", "--size", "48"]) == 0
        # A contact sheet of the renders, labelled with the built-in font.
        from fpc.core.rig.dataset import Dataset
        from fpc.core.common.images import contact_sheet, write_png

        ds = Dataset.open(tmp / "ds_cli")
        grid = [[ds.load_image(i, s) for s in range(2)] for i in range(2)]
        sheet = contact_sheet(grid, row_labels=["ID 0", "ID 1"], col_labels=["A", "B"])
        write_png(tmp / "sheet.png", sheet)
        assert_not_loaded()
        """,
        tmp_path,
    )
    assert (tmp_path / "heads.blend").is_file()
    _check_dataset(tmp_path / "ds_cli", identities=2, samples=2, size=48)
    from fpc.core.common.images import read_png

    sheet = read_png(tmp_path / "sheet.png")
    assert sheet[:20].max() > 150  # the column labels were drawn


def test_take_step_without_opencv(tmp_path):
    """Status and preview message draw; crop edits run in the worker Python."""
    from synthetic_media import preprocess_haar, write_take_video

    video = tmp_path / "actor.avi"
    write_take_video(video)
    preprocess_haar(video, tmp_path / "p.fpctake")  # made by the worker in real use
    _run(
        f"""
        from pathlib import Path

        import bpy

        import fpc
        from fpc.fpc_addon.props import take as props_take
        from fpc.panels.take import FPC_PT_take

        bpy.ops.wm.read_factory_settings(use_empty=True)
        fpc.register()
        scene = bpy.context.scene
        props = scene.fpc_take
        props.video = {str(video)!r}
        props.take_path = {str(tmp_path / "p.fpctake")!r}
        assert props_take.open_take(scene).frame_count > 0
        scene.frame_set(3)  # the frame handler leaves the preview alone
        assert bpy.data.images.get(props_take.PREVIEW_NAME) is None

        from strict_layout import draw_panel

        drawn = draw_panel(FPC_PT_take, bpy.context)
        assert props_take.PREVIEW_NEEDS_OPENCV in drawn.labels(), drawn.calls
        assert "fpc.set_take_crop" in drawn.operators()

        assert not bpy.ops.fpc.refresh_take_preview.poll()
        import time

        from fpc.fpc_addon.jobs import registry

        registry.IN_PLACE = False  # the timer path, as with Blender's UI

        def wait_for_jobs():  # the bpy module runs no timers: call the jobs' timer here
            deadline = time.monotonic() + 120
            while registry.JOBS and time.monotonic() < deadline:
                registry.poll_jobs()
                time.sleep(0.05)
            return bpy.context.window_manager.fpc_runtime.job_message

        assert bpy.ops.fpc.set_take_crop(box=(10, 10, 150, 150)) == {{"FINISHED"}}
        assert registry.is_running("take_override")  # edited in the worker Python
        assert wait_for_jobs() == "Edit take overrides finished: crop fixed to [10.0, 10.0, 150.0, 150.0]"
        assert props_take.open_take(scene).overrides["crop"] == [10.0, 10.0, 150.0, 150.0]
        assert bpy.ops.fpc.clear_take_overrides() == {{"FINISHED"}}
        assert wait_for_jobs().endswith("take overrides cleared")
        assert "crop" not in props_take.open_take(scene).overrides
        fpc.unregister()
        assert_not_loaded()
        """,
        tmp_path,
    )
