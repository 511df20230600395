"""The extension registers and unregisters cleanly, twice, and its manifest is valid."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _blender_ext() -> Path:
    """Blender's own extension tool, shipped inside the ``bpy`` wheel."""
    import sysconfig

    pytest.importorskip("bpy")
    site = Path(sysconfig.get_paths()["purelib"])  # where pip put the bpy wheel
    found = sorted(site.glob("bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        pytest.skip("this bpy wheel carries no blender_ext.py")
    return found[-1]


def test_blenders_own_builder_accepts_the_manifest_and_builds_a_clean_zip(tmp_path):
    """`blender --command extension validate` / `build`, as a user runs them: the manifest
    passes Blender's checks (e.g. 64-character tagline and permission reasons), and the
    zip holds the extension without tests, benchmarks, caches or backups."""
    import subprocess
    import sys
    import zipfile

    tool = [sys.executable, str(_blender_ext())]
    check = subprocess.run([*tool, "validate", str(REPO)], capture_output=True, text=True)
    assert check.returncode == 0 and "Success" in check.stdout, check.stdout + check.stderr
    (REPO / ".pytest_cache").mkdir(exist_ok=True)  # present in a developer's checkout
    built = subprocess.run(
        [*tool, "build", "--source-dir", str(REPO), "--output-dir", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert built.returncode == 0, built.stdout + built.stderr
    (archive,) = tmp_path.glob("*.zip")
    names = zipfile.ZipFile(archive).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert any(n.startswith("core/take/") for n in names)
    for unwanted in ("tests/", "bench/", ".pytest_cache/", ".ruff_cache/", ".venv/"):
        assert not any(n.startswith(unwanted) for n in names), unwanted
    assert not any(n.endswith(".blend1") for n in names)
    manifest = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    assert "network" not in manifest.get("permissions", {})  # nothing is fetched at run time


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
