"""A fresh zip install, Install Worker, then a take, an encoder and a solve end to end.

In one background session of the bpy module whose own Python cannot import torch or
OpenCV (an import blocker, as in a stock Blender): Install Worker builds the worker venv
from pip's cache (torch from the local wheel, no network when cached); Preprocess Take
runs as its button does (a job of the registry, in that worker); Train Expression
Encoder runs its button's command there with a short schedule; Encode Take
(``solve-prepare``, which reads the .blend) runs in the worker, which hands it back to
"Blender" (here: the bpy module's Python) with the worker's packages; Solve and Apply
Animation run through ``bpy.ops``. About a minute (the install), so it has its own
marker, ``worker``: ``make test-worker``, which ``make test`` runs after the suite.
"""

from __future__ import annotations

import pytest

pytest.importorskip("bpy")

pytestmark = pytest.mark.worker

SESSION = """
import importlib.abc
import subprocess
import types

import numpy as np


class _Blocker(importlib.abc.MetaPathFinder):
    # Blender's own Python: numpy, but no torch, OpenCV or MediaPipe.
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "cv2", "mediapipe"):
            raise ModuleNotFoundError(f"No module named {name!r} (blocked: Blender's Python)")
        return None


sys.meta_path.insert(0, _Blocker())
tmp = repo_dir.parent
mods = lambda name: sys.modules[EXTENSION + name]
worker_env = mods(".fpc_addon.jobs.worker_env")


def run_worker(argv):
    # A job's command line, as the job runner starts it: the worker, its environment.
    command = [worker_env.find_worker_python(), "-m", "fpc.fpc_addon.cli", *argv]
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=900, env=worker_env._worker_env()
    )
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    return done.stdout[-300:]


# Install Worker: a venv under the extension's user folder, found and checked.
# (before the install, a stock Blender says "not installed"; this test's Python has torch)
(first, kind), *_ = worker_env.candidates()
assert kind == "installed" and not Path(first).exists(), (first, kind)
assert not bpy.ops.fpc.install_worker.poll()  # Blender's online access is off
prefs.system.use_online_access = True
assert bpy.ops.fpc.install_worker() == {"FINISHED"}
status = worker_env.worker_status(wait=True)
user = bpy.utils.extension_path_user(EXTENSION, path="worker")
assert status.state == "ready" and status.python.startswith(user), status.line()
assert worker_env.find_worker_python() == status.python
assert status.torch.startswith("2.13"), status.line()
answer = worker_env.probe(status.python, worker_env._worker_env())
assert answer["bpy"] is False  # .blend commands go back to Blender
assert (Path(user) / "install.log").read_text().count("Successfully installed") >= 2

# The rig, a small dataset and the take's frames, made in this session.
scene = bpy.context.scene
assert bpy.ops.fpc.add_sample_rig(identities=3) == {"FINISHED"}
target = scene.fpc_rig.target
ds = scene.fpc_dataset
ds.output_dir, ds.samples, ds.size, ds.engine = str(tmp / "data"), 40, 32, "workbench"
assert bpy.ops.fpc.render_dataset() == {"FINISHED"}
keys = mods(".fpc_addon.bpy_io.rig").shape_key_names(target)
weights = np.zeros((12, len(keys)), np.float32)
weights[:, keys.index("jawOpen")] = np.linspace(0.0, 0.8, 12)
render = mods(".fpc_addon.render.scene")
frames = tmp / "take_frames"
render.render_poses(
    [target], weights, keys, frames, size=256, camera=render.frame_camera(target),
    name_pattern="{:05d}.png",
)

# Preprocess Take: the button, a job of the registry running in the worker (MediaPipe,
# OpenCV). Without a UI (the bpy module, blender --background) no timer runs: the
# operator runs the job to its end before it returns.
take = scene.fpc_take
take.video = str(frames)
registry = mods(".fpc_addon.jobs.registry")
assert registry.runs_in_place()
assert bpy.ops.fpc.preprocess_take() == {"FINISHED"}
assert not registry.is_running("take")
message = bpy.context.window_manager.fpc_runtime.job_message
assert message.startswith("Preprocess take finished"), message
take_path = take.resolved_take()
assert (take_path / "take.json").is_file(), take_path

# Train Expression Encoder (torch) on exact landmarks; a short schedule.
solve = scene.fpc_solve
solve.encoder_path = str(tmp / "encoder.pt")
solve.take_path = str(take_path)
argv = mods(".operators.encoder").train_expression_argv(scene)
print(run_worker(argv + ["--schedule-scale", "0.01"]))
assert (tmp / "encoder.pt").is_file()

# Encode Take reads the saved .blend: the worker runs it in Blender.
bpy.ops.wm.save_as_mainfile(filepath=str(tmp / "rig.blend"))

# The Python API in Blender's own Python: the extension is `fpc` too, and a capture runs
# in the worker on the saved file, its weights applied here as a new action.
from fpc import api

assert api.__name__ == EXTENSION + ".api", api.__name__
captured = api.capture(
    frames, take=tmp / "api.fpctake", cache=tmp / "api_cache", schedule_scale=0.02
)
assert captured.inputs is None and captured.frame_count == 12, captured
assert captured.action.name in bpy.data.actions
keyframes = mods(".operators.keyframes")


class _Saved:  # the bpy module keeps is_dirty True after a save (no window manager)
    def __getattr__(self, name):
        return False if name == "is_dirty" else getattr(bpy.data, name)


module_dict = dict(vars(bpy))
module_dict["data"] = _Saved()
keyframes.bpy = types.SimpleNamespace(**module_dict)
try:
    argv = keyframes.FPC_OT_prepare_solve.job_argv(None, bpy.context)
finally:
    keyframes.bpy = bpy
print(run_worker(argv))
assert bpy.ops.fpc.load_solve_inputs() == {"FINISHED"}

# Solve and Apply Animation in Blender: the jaw follows the take.
solve.method = "DENSE"
assert bpy.ops.fpc.solve_take() == {"FINISHED"}
assert bpy.ops.fpc.apply_solve() == {"FINISHED"}
key = target.data.shape_keys
jaw = []
for frame in (scene.frame_start, scene.frame_end):
    scene.frame_set(frame)
    jaw.append(key.key_blocks["jawOpen"].value)
assert jaw[1] > jaw[0] + 0.1, jaw
assert not [m for m in sys.modules if m.split(".")[0] in ("torch", "cv2")]
print("WORKER END TO END", status.line(), jaw)
"""


def test_install_worker_then_take_encoder_and_solve(
    run_installed, extension_zips, this_platform, tmp_path
):
    out = run_installed(SESSION, extension_zips[this_platform], tmp_path, timeout=1800)
    assert "WORKER END TO END" in out
