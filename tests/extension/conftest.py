"""The extension as Blender builds it: Blender's own builder from the installed bpy wheel,
the manifest's wheels fetched first (``make wheels``), one zip per platform."""

from __future__ import annotations

import platform
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def blender_ext() -> Path:
    """Blender's own extension tool, shipped inside the ``bpy`` wheel."""
    pytest.importorskip("bpy")
    site = Path(sysconfig.get_paths()["purelib"])  # where pip put the bpy wheel
    found = sorted(site.glob("bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        pytest.skip("this bpy wheel carries no blender_ext.py")
    return found[-1]


@pytest.fixture(scope="session")
def this_platform() -> str:
    """Blender's name of this machine's platform (the zip suffix of a split build)."""
    system = {"linux": "linux", "darwin": "macos", "win32": "windows"}[sys.platform]
    machine = {"x86_64": "x64", "amd64": "x64", "arm64": "arm64", "aarch64": "arm64"}
    return f"{system}_{machine[platform.machine().lower()]}"


@pytest.fixture(scope="session")
def extension_zips(tmp_path_factory, blender_ext) -> dict[str, Path]:
    """``{platform: zip}`` built as ``make extension`` does (wheels from pip's cache after
    the first download), from a checkout with a developer's caches in it."""
    tool = blender_ext
    (REPO / ".pytest_cache").mkdir(exist_ok=True)
    fetch = [sys.executable, str(REPO / "tools" / "extension_wheels.py")]
    fetched = subprocess.run(fetch, capture_output=True, text=True)
    assert fetched.returncode == 0, fetched.stdout + fetched.stderr
    out = tmp_path_factory.mktemp("dist")
    command = [sys.executable, str(tool), "build", "--split-platforms"]
    built = subprocess.run(
        [*command, "--source-dir", str(REPO), "--output-dir", str(out)],
        capture_output=True,
        text=True,
    )
    assert built.returncode == 0, built.stdout + built.stderr
    zips = {p.stem.split("-")[-1]: p for p in out.glob("*.zip")}
    assert zips, built.stdout
    return zips
