"""Shared fixtures: a fresh Blender scene per bpy test and the optional shared data."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "2")

REPO = Path(__file__).resolve().parent.parent


def bpy_version() -> tuple[int, int, int] | None:
    """The loaded bpy module's version, None when bpy is not imported (nor importable)."""
    try:
        import bpy
    except ImportError:
        return None
    return tuple(bpy.app.version)


def bpy_module_exits_badly() -> bool:
    """True for bpy 4.2/4.5 as a Python module: at process exit its C++ exit handlers crash
    (4.2.0: a segfault once classes with properties were registered) or hang (4.5.17:
    after a render, a GPU worker thread's condition variable). Blender 5.0 exits cleanly,
    and so does the Blender program; only the module's teardown is affected."""
    return "bpy" in sys.modules and sys.modules["bpy"].app.version < (5, 0, 0)


@pytest.hookimpl(trylast=True)
def pytest_sessionfinish(session, exitstatus):
    session.config._fpc_exitstatus = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """End the test process before bpy 4.x's exit handlers (see bpy_module_exits_badly),
    after pytest's summary and with its exit status."""
    if bpy_module_exits_badly():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(getattr(config, "_fpc_exitstatus", 1))


def shared_data_dir() -> Path | None:
    """``$FPC_BENCH_DATA`` or ``../shared/data`` beside the repo, if present."""
    env = os.environ.get("FPC_BENCH_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "data")
    for path in candidates:
        if path.is_dir():
            return path
    return None


@pytest.fixture
def shared_data() -> Path:
    """The shared evaluation data folder; skips the test when it is absent."""
    path = shared_data_dir()
    if path is None:
        pytest.skip("shared data not found (set FPC_BENCH_DATA)")
    return path


@pytest.fixture
def one_torch_thread():
    """One torch thread (the test machine's cores are shared); restored afterwards.

    Use with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def clean_scene():
    """An empty factory-settings scene (bpy module), reset before the test."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy.context.scene
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.fixture
def registered(clean_scene):
    """The extension registered for the duration of a test. Jobs follow Blender's timer path
    (the tests call ``registry.poll_jobs`` themselves), not the in-place run that the bpy
    module would otherwise get (tests/operators/test_jobs.py tests that one)."""
    import fpc
    from fpc.fpc_addon.jobs import registry

    fpc.register()
    registry.IN_PLACE = False
    yield clean_scene
    registry.IN_PLACE = None
    fpc.unregister()


PERFORMANCE_FRAMES = 24


@pytest.fixture(scope="module")
def rendered_performance(tmp_path_factory):
    """A 3-identity sample-rig .blend and 24 rendered frames of identity 2 opening its jaw
    twice and blinking: ``(root, blend, frames folder, key names, true weights)``."""
    import numpy as np

    bpy = pytest.importorskip("bpy")
    pytest.importorskip("mediapipe")
    from fpc.fpc_addon.bpy_io.rig import shape_key_names
    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig
    from fpc.fpc_addon.render.scene import frame_camera, render_poses

    root = tmp_path_factory.mktemp("capture")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    blend = root / "rig.blend"
    objects = save_sample_rig(blend, identities=3, seed=2)
    keys = shape_key_names(objects[0])
    n = PERFORMANCE_FRAMES
    jaw = (0.5 - 0.5 * np.cos(np.linspace(0, 4 * np.pi, n))).astype(np.float32)
    weights = np.zeros((n, len(keys)), np.float32)
    weights[:, keys.index("jawOpen")] = 0.8 * jaw
    weights[n // 2 : n // 2 + 3, keys.index("eyeBlink_L")] = 1.0
    weights[n // 2 : n // 2 + 3, keys.index("eyeBlink_R")] = 1.0
    frames = root / "frames"
    render_poses(
        [objects[2]], weights, keys, frames, size=256, camera=frame_camera(objects[2]),
        name_pattern="{:05d}.png",
    )  # fmt: skip
    yield root, blend, frames, keys, weights
    bpy.ops.wm.read_factory_settings(use_empty=True)
