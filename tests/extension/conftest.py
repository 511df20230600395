"""The extension as Blender builds it: Blender's own builder from the installed bpy wheel,
the manifest's wheels fetched first (``make wheels``), one zip per platform."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import sysconfig
import textwrap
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


REPO_MODULE = "fpc_test"  # the test's user repository
EXTENSION = f"bl_ext.{REPO_MODULE}.fpc"

# Fresh user folders: the repository, its enabled extension and the installed wheels.
INSTALL = """
import sys
from pathlib import Path

import bpy

zip_path, repo_dir = sys.argv[1], Path(sys.argv[2])
EXTENSION = "{extension}"
prefs = bpy.context.preferences
prefs.extensions.repos.new(
    name="FPC Test", module="{repo}", custom_directory=str(repo_dir), source="USER"
)
result = bpy.ops.extensions.package_install_files(
    filepath=zip_path, repo="{repo}", enable_on_install=True
)
assert result == {{"FINISHED"}}, result
assert "{extension}" in prefs.addons, sorted(prefs.addons.keys())
assert (repo_dir / "fpc" / "blender_manifest.toml").is_file()
fpc = sys.modules["{extension}"]
"""


def _run_installed(body: str, archive: Path, tmp_path: Path, timeout: float = 600) -> str:
    """Install ``archive`` in a fresh Blender user folder, then run ``body`` (``fpc`` is
    the enabled extension's module); returns the output, asserting exit code 0."""
    script = tmp_path / "install.py"
    install = INSTALL.format(repo=REPO_MODULE, extension=EXTENSION)
    exit_early = (
        "\nif bpy.app.version < (5, 0, 0):  # bpy 4.x module exit handlers: conftest.py\n"
        "    import os\n    sys.stdout.flush()\n    sys.stderr.flush()\n    os._exit(0)\n"
    )
    script.write_text(install + textwrap.dedent(body) + exit_early)
    home = tmp_path / "home"
    home.mkdir()
    env = dict(os.environ, HOME=str(home), XDG_CONFIG_HOME=str(home / ".config"))
    env.setdefault("PIP_CACHE_DIR", str(Path.home() / ".cache" / "pip"))  # the real cache
    env["OMP_NUM_THREADS"] = "1"
    env.pop("PYTHONPATH", None)
    result = subprocess.run(
        [sys.executable, str(script), str(archive), str(tmp_path / "repo")],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=tmp_path,
        env=env,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-6000:]
    return output


@pytest.fixture
def run_installed():
    """``run(body, zip, tmp_path)``: a fresh Blender user folder, the zip installed with
    ``package_install_files`` and enabled, then ``body`` (``fpc`` is the extension's
    module, ``EXTENSION`` its name); returns the output (exit code 0 asserted)."""
    return _run_installed
