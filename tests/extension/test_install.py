"""The built zip installs into a fresh user repository with Blender's own operator
(``bpy.ops.extensions.package_install_files``), enables, registers its panels and
operators, installs its OpenCV wheel, and Apply Animation animates the sample head.

Runs in a subprocess with its own ``HOME`` (so Blender's user folders are new) on whatever
bpy this environment has: 5.0 in ``make test``, 4.2 / 4.5 in ``make test-blender``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("bpy")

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


def run_installed(body: str, archive: Path, tmp_path: Path, timeout: float = 600) -> str:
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


def test_zip_installs_enables_and_animates(extension_zips, this_platform, tmp_path):
    out = run_installed(
        """
        import numpy as np

        # Every class of every module is registered by the enabled extension.
        classes = [c for m in fpc._modules() for c in getattr(m, "CLASSES", ())]
        assert classes and all(c.is_registered for c in classes), [
            c.__name__ for c in classes if not c.is_registered
        ]
        for name in ("FPC_PT_main", "FPC_PT_rig", "FPC_PT_take", "FPC_PT_solve"):
            assert hasattr(bpy.types, name), name
        for op in ("add_sample_rig", "apply_solve", "preprocess_take", "install_worker"):
            assert hasattr(bpy.ops.fpc, op), op
        assert prefs.addons[EXTENSION].preferences.worker_python == ""

        # The manifest's OpenCV wheel went into Blender's extension site-packages.
        local = Path(bpy.utils.user_resource("EXTENSIONS", path=".local"))
        assert list(local.glob("lib/python3*/site-packages/cv2/__init__.py")), local

        # Apply Animation writes an action the rig plays (slots and channelbags on 4.4+).
        scene = bpy.context.scene
        assert bpy.ops.fpc.add_sample_rig(identities=1) == {"FINISHED"}
        target = scene.fpc_rig.target
        keys = [k.name for k in target.data.shape_keys.key_blocks[1:4]]
        import types

        state = sys.modules[EXTENSION + ".fpc_addon.props.solve"].STATE
        state.inputs = types.SimpleNamespace(
            key_names=keys, frame_start=3, take_name="take", fps=24.0, frame_count=3
        )
        state.weights = np.array([[0, 0.5, 1], [0.2, 0.4, 0.6], [1, 0, 0.3]], np.float32)
        assert bpy.ops.fpc.apply_solve() == {"FINISHED"}
        anim = target.data.shape_keys.animation_data
        if bpy.app.version >= (4, 4, 0):
            assert anim.action_slot is not None and anim.action_slot.target_id_type == "KEY"
        scene.frame_set(4)
        values = [target.data.shape_keys.key_blocks[k].value for k in keys]
        assert np.allclose(values, [0.2, 0.4, 0.6], atol=1e-5), values
        bpy.ops.preferences.addon_disable(module=EXTENSION)
        assert not hasattr(bpy.types, "FPC_PT_main")
        print("INSTALLED", bpy.app.version_string)
        """,
        extension_zips[this_platform],
        tmp_path,
    )
    assert "INSTALLED" in out
