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
