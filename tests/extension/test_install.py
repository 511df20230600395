"""The built zip installs into a fresh user repository with Blender's own operator
(``bpy.ops.extensions.package_install_files``), enables, registers its panels and
operators, installs its OpenCV wheel, and Apply Animation animates the sample head.

Runs in a subprocess with its own ``HOME`` (so Blender's user folders are new) on whatever
bpy this environment has: 5.0 in ``make test``, 4.2 / 4.5 in its LTS runs.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("bpy")


def test_zip_installs_enables_and_animates(run_installed, extension_zips, this_platform, tmp_path):
    tests = Path(__file__).resolve().parents[1]  # strict_layout
    out = run_installed(
        f"\n        TESTS = {str(tests)!r}"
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

        # The preferences draw the worker's status line and Install Worker (checked
        # against UILayout's RNA); drawing never waits for the check.
        sys.path.insert(0, TESTS)
        from strict_layout import StrictLayout

        layout = StrictLayout()
        sys.modules[EXTENSION + ".fpc_addon.prefs"].draw_preferences(
            layout, prefs.addons[EXTENSION].preferences
        )
        assert any(t.startswith("Worker: ") for t in layout.labels()), layout.calls
        assert "fpc.install_worker" in layout.operators()

        # The manifest's OpenCV wheel went into Blender's extension site-packages.
        local = Path(bpy.utils.user_resource("EXTENSIONS", path=".local"))
        assert list(local.glob("lib/python3*/site-packages/cv2/__init__.py")), local

        # Apply Animation writes an action the rig plays (slots and channelbags on 4.4+).
        scene = bpy.context.scene
        assert bpy.ops.fpc.add_sample_rig(identities=1) == {"FINISHED"}
        target = scene.fpc_rig.target
        keys = [k.name for k in target.data.shape_keys.key_blocks[1:4]]
        import types

        props_solve = sys.modules[EXTENSION + ".fpc_addon.props.solve"]
        inputs = types.SimpleNamespace(
            key_names=keys, frame_start=3, take_name="take", fps=24.0, frame_count=3
        )
        weights = np.array([[0, 0.5, 1], [0.2, 0.4, 0.6], [1, 0, 0.3]], np.float32)
        if hasattr(props_solve, "set_solution"):  # the per-file solve state (issue 12)
            props_solve.set_solution(scene, inputs, weights)
        else:
            props_solve.STATE.inputs, props_solve.STATE.weights = inputs, weights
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
