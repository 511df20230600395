"""Finding and checking the worker, handing .blend commands to Blender, and the install's
failure paths (fast: fake interpreters; the real install is in test_worker.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from fpc.fpc_addon.jobs import worker_env as we
from fpc.fpc_addon.jobs.worker_install import WorkerInstall

REPO = Path(__file__).resolve().parents[2]


def fake_python(path: Path, stdout: str = "", stderr: str = "", code: int = 0) -> str:
    """An executable that prints ``stdout``/``stderr`` and exits with ``code``."""
    path.write_text(
        "#!/bin/sh\n"
        f"printf '%s\\n' {json.dumps(stdout)}\n"
        f"printf '%s\\n' {json.dumps(stderr)} >&2\n"
        f"exit {code}\n"
    )
    path.chmod(0o755)
    return str(path)


pytestmark = pytest.mark.skipif(os.name != "posix", reason="fake interpreters are sh scripts")


def test_commands_that_need_blender():
    assert we.needs_blender(["solve-prepare", "--blend", "a.blend"])
    assert we.needs_blender(["capture", "--video", "v.mp4"])
    assert not we.needs_blender(["preprocess", "--video", "v.mp4"])
    assert not we.needs_blender(["train-expression", "--data", "d"])
    assert not we.needs_blender(["train-motion", "--data", "d", "--sample-faces", "0"])
    assert we.needs_blender(["train-motion", "--data", "d", "--sample-faces", "15"])
    assert we.needs_blender(["train-motion", "--sample-faces=4"])
    assert not we.needs_blender([])


def test_status_lines():
    assert we.WorkerStatus(we.READY, "/w/python", torch="2.13.0").line() == (
        "Worker: ready (/w/python, torch 2.13.0)"
    )
    assert we.WorkerStatus(we.MISSING).line() == "Worker: not installed — press Install Worker"
    assert we.WorkerStatus(we.BROKEN, reason="x").line() == "Worker: broken: x"


def test_check_finds_ready_broken_and_missing(tmp_path):
    answer = {"python": list(sys.version_info[:2]), "torch": "2.13.0", "cv2": "4.11", "bpy": False}
    good = fake_python(tmp_path / "good", stdout=json.dumps(answer))
    bad = fake_python(
        tmp_path / "bad", stderr="ModuleNotFoundError: No module named 'torch'", code=1
    )
    env = dict(os.environ)
    status = we.check([(bad, "this"), (good, "venv")], env, in_blender=True)
    assert (status.state, status.python, status.torch) == (we.READY, good, "2.13.0")
    # A worker someone installed or chose that fails says why; it is not skipped.
    status = we.check([(bad, "installed"), (good, "venv")], env, in_blender=True)
    assert status.line() == f"Worker: broken: {bad}: ModuleNotFoundError: No module named 'torch'"
    status = we.check([(str(tmp_path / "nope"), "preference")], env, in_blender=False)
    assert status.reason == f"Worker Python {tmp_path / 'nope'}: no such file"
    missing = [(str(tmp_path / "a"), "installed"), (str(tmp_path / "b"), "this")]
    assert we.check(missing, env, in_blender=True).state == we.MISSING
    # Blender loads the worker's packages for .blend jobs: another Python version cannot.
    other = dict(answer, python=[3, sys.version_info[1] + 1])
    odd = fake_python(tmp_path / "odd", stdout=json.dumps(other))
    status = we.check([(odd, "preference")], env, in_blender=True)
    assert status.state == we.BROKEN and "press Install Worker" in status.reason
    assert we.check([(odd, "preference")], env, in_blender=False).state == we.READY


def test_status_is_checked_once_on_a_thread_and_cached(monkeypatch, tmp_path):
    answer = {"python": list(sys.version_info[:2]), "torch": "2.13.0", "cv2": "4", "bpy": True}
    good = fake_python(tmp_path / "good", stdout=json.dumps(answer))
    calls = []
    monkeypatch.setattr(we, "candidates", lambda preferred="": calls.append(1) or [(good, "this")])
    we.forget_worker()
    try:
        assert we.worker_status("x", wait=True).state == we.READY
        assert we.find_worker_python("x") == good
        assert len(calls) == 1  # cached
        we.forget_worker()
        first = we.worker_status("x")  # the UI's call: starts the check, does not wait
        assert first.state in (we.CHECKING, we.READY)
        assert we.worker_status("x", wait=True).python == good
    finally:
        we.forget_worker()


def test_blender_commands_are_handed_to_blender(tmp_path):
    """A worker without bpy re-runs a .blend command in "Blender" with its own packages on
    PYTHONPATH, and Blender's exit code is the job's."""
    (tmp_path / "path").mkdir()
    (tmp_path / "path" / "fpc").symlink_to(REPO, target_is_directory=True)
    echo = "import os, sys; print(sys.argv[1:]); print(os.environ['PYTHONPATH']); sys.exit(3)"
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "path"))
    env[we.BLENDER_ENV] = json.dumps([sys.executable, "-c", echo, "--"])
    code = textwrap.dedent(
        """
        import sys, sysconfig
        from fpc.fpc_addon.jobs.worker_env import relaunch_in_blender
        print(sysconfig.get_paths()["purelib"], flush=True)
        print("here:", relaunch_in_blender(sys.argv[1:]), flush=True)
        """
    )
    run = [sys.executable, "-S", "-c", code]  # -S: no site-packages, so no bpy
    result = subprocess.run(
        [*run, "preprocess", "--video", "v"], capture_output=True, text=True, env=env
    )
    assert result.stdout.splitlines()[1] == "here: None", result.stderr  # runs right here
    result = subprocess.run([*run, "solve-prepare", "--x"], capture_output=True, text=True, env=env)
    assert result.returncode == 3, result.stderr
    purelib, argv_line, path_line = result.stdout.splitlines()[:3]
    assert argv_line == "['--', 'solve-prepare', '--x']"
    assert path_line.split(os.pathsep) == [str(tmp_path / "path"), purelib]


def test_a_failed_or_cancelled_install_keeps_the_old_worker(tmp_path):
    venv = tmp_path / "worker" / "venv"
    venv.mkdir(parents=True)
    (venv / "marker").write_text("old")
    broken = fake_python(tmp_path / "py", stderr="Error: no venv module", code=1)
    install = WorkerInstall(venv, tmp_path / "worker" / "install.log", python=broken)
    install.start()
    install.wait()
    log = (tmp_path / "worker" / "install.log").read_text()
    assert install.result is None
    assert install.error == (
        f"creating the environment failed (exit code 1); see {tmp_path / 'worker' / 'install.log'}"
    )
    assert "Error: no venv module" in log and "FAILED" in log
    assert (venv / "marker").read_text() == "old" and not install.partial.exists()
    cancelled = WorkerInstall(venv, tmp_path / "worker" / "install.log", python=broken)
    cancelled.cancel()
    cancelled.run()
    assert cancelled.error == "cancelled" and (venv / "marker").exists()


def test_the_cli_parser_builds_without_bpy(tmp_path):
    """The worker (no bpy) parses every command; only the handlers of .blend commands need
    Blender."""
    (tmp_path / "fpc").symlink_to(REPO, target_is_directory=True)
    code = textwrap.dedent(
        """
        import sys

        class NoBpy:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] == "bpy":
                    raise ModuleNotFoundError("No module named 'bpy'")

        sys.meta_path.insert(0, NoBpy())
        from fpc.fpc_addon.cli.main import build_parser

        build_parser().parse_args(["preprocess", "--video", "v.mp4", "--out", "t.fpctake"])
        assert "bpy" not in sys.modules
        """
    )
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stderr[-2000:]


def test_the_package_alias_is_private_and_follows_the_extension(monkeypatch, tmp_path):
    """``import fpc`` in the worker goes through a link in the extension's user folder,
    not a shared temporary path; a stale link (a moved extension) is replaced."""
    monkeypatch.setattr(we, "PACKAGE", "bl_ext.user_default.fpc")
    monkeypatch.setattr(we, "_USER_ROOT", [tmp_path / "user"])
    folder = we.package_alias()
    assert folder == tmp_path / "user" / "worker-path"
    assert (folder / "fpc").resolve() == REPO
    (folder / "fpc").unlink()
    (folder / "fpc").symlink_to(tmp_path, target_is_directory=True)  # an old location
    assert (we.package_alias() / "fpc").resolve() == REPO
    env = we._worker_env()
    assert env["PYTHONPATH"].split(os.pathsep)[0] == str(folder)
    assert "fpc-worker-path" not in env["PYTHONPATH"]
    assert we.installed_worker() == tmp_path / "user" / "worker" / "venv"


def test_blender_runs_the_cli_in_the_background_with_the_worker_path(monkeypatch, tmp_path):
    import types

    app = types.SimpleNamespace(binary_path="", version=(5, 0, 1))
    monkeypatch.setitem(sys.modules, "bpy", types.SimpleNamespace(app=app))
    assert we.blender_command() == [sys.executable, str(we.CLI_MAIN), "--"]  # bpy module
    blender = fake_python(tmp_path / "blender")
    app.binary_path = blender
    command = we.blender_command()
    assert command[0] == blender and command[-3:] == ["--python", str(we.CLI_MAIN), "--"]
    # Blender ignores PYTHONPATH unless told; a user's startup file stays out of the job.
    assert {"--background", "--factory-startup", "--python-use-system-env"} <= set(command)


def test_install_worker_is_a_job_of_the_one_registry(registered, tmp_path):
    """The install runs under the registry's timer like every job: its failure is the
    panel's message, and the one Cancel (``fpc.cancel_job``) stops it."""
    import bpy

    from fpc.fpc_addon import prefs
    from fpc.fpc_addon.jobs import registry

    runtime = bpy.context.window_manager.fpc_runtime
    slow = tmp_path / "slow"
    slow.write_text("#!/bin/sh\nsleep 30\n")
    slow.chmod(0o755)
    venv = tmp_path / "worker" / "venv"
    install = WorkerInstall(venv, tmp_path / "worker" / "install.log", python=str(slow))
    install.start()
    registry.start(prefs.INSTALL_JOB, install, bpy.context.scene)
    try:
        assert prefs.install_running() and registry.poll_jobs() == pytest.approx(0.5)
        assert bpy.ops.fpc.cancel_job(kind=prefs.INSTALL_JOB) == {"FINISHED"}
        install.wait()
        assert registry.poll_jobs() is None and not prefs.install_running()
        assert runtime.job_message.startswith("Install Worker cancelled")
        broken = fake_python(tmp_path / "py", stderr="Error: no venv module", code=1)
        failing = WorkerInstall(venv, tmp_path / "worker" / "install.log", python=broken)
        failing.start()
        registry.start(prefs.INSTALL_JOB, failing, bpy.context.scene)
        failing.wait()
        assert registry.poll_jobs() is None
        assert runtime.job_message == (
            f"Install Worker failed: creating the environment failed (exit code 1); see "
            f"{tmp_path / 'worker' / 'install.log'}"
        )
        assert runtime.job_level == "ERROR"
    finally:
        registry.stop_all()
