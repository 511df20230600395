"""The extension registers and unregisters cleanly, twice, and its manifest is valid."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def test_manifest_is_a_valid_extension_manifest():
    manifest = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    assert manifest["schema_version"] == "1.0.0"
    assert manifest["id"] == "fpc"
    assert manifest["type"] == "add-on"
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert set(manifest["permissions"]) <= {"files", "network", "clipboard", "camera", "microphone"}
    assert "network" not in manifest["permissions"]
    excluded = manifest["build"]["paths_exclude_pattern"]
    assert "/tests/" in excluded and "/bench/" in excluded


def test_core_never_imports_bpy():
    """Importing the package and every core module must not pull in bpy."""
    import subprocess
    import sys

    code = (
        "import importlib, pkgutil, sys, fpc, fpc.core\n"
        "for m in pkgutil.walk_packages(fpc.core.__path__, 'fpc.core.'):\n"
        "    importlib.import_module(m.name)\n"
        "assert 'bpy' not in sys.modules, 'bpy was imported'\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_register_unregister_twice(clean_scene):
    bpy = pytest.importorskip("bpy")
    import fpc

    for _ in range(2):
        fpc.register()
        assert hasattr(bpy.types, "FPC_PT_main")
        assert hasattr(bpy.ops.fpc, "cancel_job")
        fpc.unregister()
        assert not hasattr(bpy.types, "FPC_PT_main")
    fpc.register()
    fpc.register()  # a repeated register replaces the first one
    fpc.unregister()
    assert not hasattr(bpy.types, "FPC_PT_main")
