"""Every module that imports a Blender-only module (``bmesh``, ``mathutils``...) imports in a
fresh Python too. Outside Blender those exist only once the ``bpy`` module has been
imported, so such a module must import bpy before them: the ``fpc`` command runs
commands in a fresh interpreter, where nothing has imported bpy yet (``fpc
find-landmarks`` once failed with "No module named 'bmesh'" there, while the tests, with
bpy already loaded, passed)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BLENDER_ONLY = {"bmesh", "mathutils", "bpy_extras", "gpu", "gpu_extras", "blf", "bl_math", "aud"}
SOURCE_DIRS = ("fpc_addon", "operators", "panels")


def _blender_only_imports(path: Path) -> set[str]:
    """The Blender-only modules ``path`` imports at module level."""
    found = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Import):
            found |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            found.add(node.module.split(".")[0])
    return found & BLENDER_ONLY


def _modules() -> list[str]:
    out = []
    for folder in SOURCE_DIRS:
        for path in sorted((REPO / folder).rglob("*.py")):
            if _blender_only_imports(path):
                parts = path.relative_to(REPO).with_suffix("").parts
                out.append(".".join(("fpc", *parts)))
    return out


def test_the_scan_finds_the_modules_it_guards():
    modules = _modules()
    assert "fpc.fpc_addon.bpy_io.landmarks" in modules  # import bmesh
    assert "fpc.fpc_addon.render.scene" in modules  # from mathutils import ...


@pytest.mark.parametrize("module", _modules())
def test_a_module_with_blender_only_imports_imports_in_a_fresh_python(module):
    # os._exit: bpy 4.x as a module may crash in its exit handlers (tests/conftest.py)
    code = f"import importlib, os; importlib.import_module({module!r}); os._exit(0)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
