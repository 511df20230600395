"""The extension registers and unregisters cleanly, twice, and its manifest is valid."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def test_blenders_own_builder_accepts_the_manifest_and_builds_clean_zips(
    extension_zips, blender_ext
):
    """`blender --command extension validate` / `build --split-platforms`, as `make
    extension` runs them: the manifest passes Blender's checks (e.g. 64-character tagline
    and permission reasons), each platform's zip holds the extension and that platform's
    OpenCV wheel, without tests, benchmarks, caches, environments or backups."""
    import subprocess
    import sys
    import zipfile

    tool = [sys.executable, str(blender_ext)]
    check = subprocess.run([*tool, "validate", str(REPO)], capture_output=True, text=True)
    assert check.returncode == 0 and "Success" in check.stdout, check.stdout + check.stderr
    manifest = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    assert set(extension_zips) == {p.replace("-", "_") for p in manifest["platforms"]}
    for name, archive in extension_zips.items():
        names = zipfile.ZipFile(archive).namelist()
        assert "blender_manifest.toml" in names and "__init__.py" in names
        assert "worker-requirements.txt" in names  # what Install Worker installs
        assert any(n.startswith("core/take/") for n in names)
        wheels = [n for n in names if n.endswith(".whl")]
        assert len(wheels) == 1 and "opencv_contrib_python_headless" in wheels[0], wheels
        tag = {"linux_x64": "manylinux", "windows_x64": "win_amd64", "macos_arm64": "arm64"}
        assert tag.get(name, "x86_64") in wheels[0], (name, wheels)
        for unwanted in ("tests/", "bench/", ".pytest_cache/", ".ruff_cache/", ".venv", ".git"):
            assert not any(n.startswith(unwanted) for n in names), unwanted
        assert not any(n.endswith((".blend1", ".pyc")) for n in names)
    # The one download is the user's Install Worker (pip, with Blender's online access).
    assert manifest["permissions"]["network"].startswith("Install Worker ")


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
