"""The worker: the Python that runs FPC's background jobs (torch, OpenCV, MediaPipe).

Blender's own Python has numpy but neither torch nor MediaPipe, so training and take
processing run as ``<worker python> -m fpc.fpc_addon.cli COMMAND ...``. The worker is the
first of these that imports torch, OpenCV and this package:

1. *Worker Python* in the preferences, when set (then that one only);
2. the environment *Install Worker* made: a venv of Blender's own Python under
   ``bpy.utils.extension_path_user(<package>, path="worker")``, which updates of the
   extension leave alone (:mod:`.worker_install`);
3. this process's interpreter (the ``bpy`` module in a development ``.venv``);
4. a ``.venv`` beside the extension (a linked clone after ``make venv``).

The worker needs no ``bpy``. The commands that read or render a .blend
(:func:`needs_blender`) are re-run by the worker in Blender itself (:func:`relaunch_in_blender`):
``blender --background --factory-startup --python-use-system-env --python <cli/main.py>
-- COMMAND``, with the worker's site-packages on ``PYTHONPATH`` (the same Python version,
since Install Worker builds the venv from Blender's Python); with the bpy module, that
"Blender" is the Python that runs the bpy module. ``import fpc`` works in the worker
through a private folder under the extension's user folder holding a link ``fpc`` to
the extension, first on ``PYTHONPATH`` (no shared temporary path).

Checking a candidate starts a Python that imports torch (seconds): :func:`worker_status`
checks once, on a thread, and caches the answer; nothing here blocks Blender's UI.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import sysconfig
import threading
from dataclasses import dataclass
from pathlib import Path

from ...core.common.progress import PROGRESS_ENV

EXTENSION_ROOT = Path(__file__).resolve().parents[2]
CLI_MAIN = EXTENSION_ROOT / "fpc_addon" / "cli" / "main.py"
REQUIREMENTS = EXTENSION_ROOT / "worker-requirements.txt"
REQUIREMENTS_NO_DEPS = EXTENSION_ROOT / "worker-requirements-nodeps.txt"
WHEELS = EXTENSION_ROOT / "wheels"  # the extension's own wheels: a local source for pip
# ``bl_ext.<repo>.fpc`` when Blender loaded the extension, ``fpc`` otherwise.
PACKAGE = __package__.rsplit(".", 2)[0]
BLENDER_ENV = "FPC_BLENDER_COMMAND"  # JSON list: how the worker runs main.py in Blender
# Commands whose handlers open, save or render a .blend (``train-motion`` only with
# ``--sample-faces`` above 0: see needs_blender).
BLENDER_COMMANDS = frozenset(
    {"capture", "demo", "live", "render-dataset", "sample-rig", "solve", "solve-prepare"}
)

READY, MISSING, BROKEN, CHECKING = "ready", "missing", "broken", "checking"

# Printed by a candidate Python: what it imports, as one JSON line.
_PROBE = (
    "import json, sys, importlib.util\n"
    "import numpy, cv2, torch\n"
    "import fpc.core\n"
    "print(json.dumps({'python': list(sys.version_info[:2]), 'torch': torch.__version__,"
    " 'cv2': cv2.__version__, 'bpy': importlib.util.find_spec('bpy') is not None}))\n"
)


def is_extension() -> bool:
    """Whether Blender loaded this package as an extension (so it has a user folder)."""
    return PACKAGE.startswith("bl_ext.")


_USER_ROOT: list[Path] = []  # the extension's user folder, asked of bpy once


def user_folder(name: str) -> Path | None:
    """``<extension user folder>/name``, made if missing (kept across updates of the
    extension); None when this package was not loaded as a Blender extension. The first
    call asks bpy (do it on the main thread: ``prefs`` does at register); later calls
    from any thread only use the path."""
    if not is_extension():
        return None
    if not _USER_ROOT:
        import bpy

        _USER_ROOT.append(Path(bpy.utils.extension_path_user(PACKAGE, create=True)))
    folder = _USER_ROOT[0] / name
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def venv_python(venv: Path) -> Path:
    """The interpreter of virtual environment ``venv`` (POSIX or Windows layout)."""
    windows = venv / "Scripts" / "python.exe"
    return windows if os.name == "nt" else venv / "bin" / "python"


def installed_worker() -> Path | None:
    """The venv Install Worker makes (it may not exist yet); None outside an extension."""
    folder = user_folder("worker")
    return folder / "venv" if folder is not None else None


def package_alias() -> Path | None:
    """A private folder with a link ``fpc`` -> this extension, so ``import fpc`` works in
    the worker whatever the extension's folder is called; None when not an extension."""
    folder = user_folder("worker-path")
    if folder is None:
        return None
    link = folder / "fpc"
    if link.is_symlink() or link.exists():
        if link.resolve() == EXTENSION_ROOT:
            return folder
        if link.is_symlink() or link.is_file():
            link.unlink()
        else:
            os.rmdir(link)  # a stale Windows junction
    if os.name == "nt":
        import _winapi

        _winapi.CreateJunction(str(EXTENSION_ROOT), str(link))  # needs no privilege
    else:
        link.symlink_to(EXTENSION_ROOT, target_is_directory=True)
    return folder


def blender_command() -> list[str] | None:
    """The command prefix that runs ``cli/main.py`` in this Blender (append ``COMMAND
    ...``): the Blender program in the background or, with the bpy module, its Python.
    None when this process is not Blender."""
    bpy = sys.modules.get("bpy")
    if bpy is None:
        return None
    if not blender_command_is_module(bpy):
        return [
            bpy.app.binary_path,
            "--background",
            "--factory-startup",
            "--python-use-system-env",  # Blender ignores PYTHONPATH without it
            "--python-exit-code",
            "2",
            "--python",
            str(CLI_MAIN),
            "--",
        ]
    return [sys.executable, str(CLI_MAIN), "--"]


def _worker_env() -> dict[str, str]:
    """The environment of a worker process: progress as JSON lines, unbuffered output,
    this package importable and the way back into Blender for .blend commands.
    Call it on Blender's main thread (it reads bpy paths)."""
    env = dict(os.environ)
    env[PROGRESS_ENV] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    alias = package_alias()
    paths = [str(alias)] if alias is not None else []
    env["PYTHONPATH"] = os.pathsep.join([*paths, *filter(None, [env.get("PYTHONPATH", "")])])
    blender = blender_command()
    if blender is not None:
        env[BLENDER_ENV] = json.dumps(blender)
    return env


def needs_blender(argv: list[str]) -> bool:
    """Whether ``fpc argv...`` opens or renders a .blend (needs Blender's ``bpy``)."""
    if not argv:
        return False
    if argv[0] in BLENDER_COMMANDS:
        return True
    if argv[0] == "train-motion":
        for i, arg in enumerate(argv):
            value = arg.partition("=")[2] if arg.startswith("--sample-faces=") else None
            if arg == "--sample-faces" and i + 1 < len(argv):
                value = argv[i + 1]
            if value is not None:
                return value.strip() not in ("", "0")
    return False


def relaunch_in_blender(argv: list[str]) -> int | None:
    """Run ``fpc argv...`` in Blender when it needs bpy and this Python has none.

    Returns the exit code (on POSIX the process becomes Blender and does not return, so
    a cancel stops Blender itself); None when the command runs here."""
    if not needs_blender(argv) or importlib.util.find_spec("bpy") is not None:
        return None
    prefix = json.loads(os.environ.get(BLENDER_ENV) or "null")
    if not prefix:
        return None  # the command's own error says that bpy is missing
    env = dict(os.environ)
    env.pop(BLENDER_ENV)
    own = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    env["PYTHONPATH"] = os.pathsep.join([*filter(None, [env.get("PYTHONPATH", "")]), *own])
    env["PYTHONNOUSERSITE"] = "1"
    command = [*prefix, *argv]
    sys.stdout.flush()
    sys.stderr.flush()
    if os.name == "posix":
        os.execve(command[0], command, env)
    return subprocess.call(command, env=env)


def exit_without_teardown(code: int) -> None:
    """Leave the process now when it runs the bpy 4.x module: its C++ exit handlers crash
    (4.2) or hang (4.5) after a render; Blender 5 and the Blender program exit cleanly."""
    bpy = sys.modules.get("bpy")
    if bpy is not None and bpy.app.version < (5, 0, 0) and blender_command_is_module(bpy):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def blender_command_is_module(bpy) -> bool:
    """True when ``bpy`` is the PyPI module rather than the Blender program's Python."""
    return (
        not bpy.app.binary_path
        or Path(bpy.app.binary_path).resolve() == Path(sys.executable).resolve()
    )


# ---------------------------------------------------------------- finding and checking


@dataclass(frozen=True)
class WorkerStatus:
    """What the worker check found: ``state`` is ready, missing, broken or checking."""

    state: str
    python: str = ""
    torch: str = ""
    reason: str = ""

    def line(self) -> str:
        """The preferences' status line."""
        if self.state == READY:
            return f"Worker: ready ({self.python}, torch {self.torch})"
        if self.state == MISSING:
            return "Worker: not installed — press Install Worker"
        if self.state == BROKEN:
            return f"Worker: broken: {self.reason}"
        return "Worker: checking…"


def candidates(preferred: str = "") -> list[tuple[str, str]]:
    """``(python, kind)`` in the order they are tried; kind is preference, installed,
    this or venv. A set preference is the only candidate."""
    if preferred:
        return [(preferred, "preference")]
    out = []
    installed = installed_worker()
    if installed is not None:
        out.append((str(venv_python(installed)), "installed"))
    out.append((sys.executable, "this"))
    out.append((str(venv_python(EXTENSION_ROOT / ".venv")), "venv"))
    return out


def probe(python: str, env: dict[str, str], timeout: float = 180.0) -> dict | str:
    """Run ``python`` on the import check: its JSON answer, or the reason it failed."""
    try:
        result = subprocess.run(
            [python, "-c", _PROBE], capture_output=True, text=True, timeout=timeout, env=env
        )
    except subprocess.TimeoutExpired:
        return f"{python} took over {timeout:.0f} s to import torch"
    except OSError as exc:
        return f"{python}: {exc.strerror or exc}"
    if result.returncode != 0:
        lines = [ln for ln in result.stderr.strip().splitlines() if ln.strip()]
        return f"{python}: {lines[-1] if lines else f'exit code {result.returncode}'}"
    try:
        return json.loads(result.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        return f"{python}: unexpected answer to the import check"


def _judge(python: str, answer: dict, in_blender: bool) -> WorkerStatus:
    """A ready status, or broken when Blender could not load the worker's packages for
    the .blend commands (another Python version and no bpy of its own)."""
    version = tuple(answer["python"])
    if in_blender and not answer["bpy"] and version != tuple(sys.version_info[:2]):
        return WorkerStatus(
            BROKEN,
            python,
            reason=(
                f"{python} is Python {version[0]}.{version[1]} but Blender's is "
                f"{sys.version_info[0]}.{sys.version_info[1]} (jobs that read the .blend "
                "load the worker's packages into Blender); press Install Worker"
            ),
        )
    return WorkerStatus(READY, python, torch=str(answer["torch"]))


def check(found: list[tuple[str, str]], env: dict[str, str], in_blender: bool) -> WorkerStatus:
    """Try ``found`` in order; the first that imports everything is the worker."""
    failure = ""
    for python, kind in found:
        if not Path(python).is_file():
            if kind == "preference":
                failure = f"Worker Python {python}: no such file"
            continue
        answer = probe(python, env)
        if isinstance(answer, dict):
            status = _judge(python, answer, in_blender)
            if status.state == READY or kind in ("preference", "installed"):
                return status
        elif kind in ("preference", "installed"):
            return WorkerStatus(BROKEN, python, reason=answer)  # one set up says why it fails
    return WorkerStatus(BROKEN, reason=failure) if failure else WorkerStatus(MISSING)


_LOCK = threading.Lock()
_STATUS: dict[str, WorkerStatus] = {}  # preference -> the last answer
_CHECKS: dict[str, threading.Thread] = {}


def _may_block() -> bool:
    """Whether a caller may wait for the check: a job's own thread, a background session,
    the CLI; not Blender's UI thread."""
    if threading.current_thread() is not threading.main_thread():
        return True
    bpy = sys.modules.get("bpy")
    return bpy is None or bool(bpy.app.background)


def worker_status(preferred: str = "", wait: bool = False) -> WorkerStatus:
    """The cached worker status for ``preferred``; the first call starts the check on a
    thread (answer: checking) or, with ``wait``, waits for it."""
    with _LOCK:
        status = _STATUS.get(preferred)
        thread = _CHECKS.get(preferred)
        if status is None:
            found, env = candidates(preferred), _worker_env()  # bpy paths: main thread
            in_blender = "bpy" in sys.modules
            status = _STATUS[preferred] = WorkerStatus(CHECKING)

            def run() -> None:
                answer = check(found, env, in_blender)
                with _LOCK:
                    if _CHECKS.get(preferred) is threading.current_thread():
                        _STATUS[preferred] = answer

            thread = _CHECKS[preferred] = threading.Thread(target=run, daemon=True)
            thread.start()
    if wait and status.state == CHECKING and thread is not None:
        thread.join()
        return _STATUS.get(preferred, status)
    return status


def forget_worker() -> None:
    """Drop every cached answer (after Install Worker, or a new Worker Python)."""
    with _LOCK:
        _STATUS.clear()
        _CHECKS.clear()


def find_worker_python(preferred: str = "") -> str:
    """The worker's interpreter; RuntimeError with the status line when there is none.

    In Blender's UI this never waits: while the first check runs it says so (try again in
    a moment); headless (background Blender, the bpy module, the CLI) it waits."""
    status = worker_status(preferred, wait=_may_block())
    if status.state == READY:
        return status.python
    if status.state == CHECKING:
        raise RuntimeError(
            "FPC is checking the worker Python (Preferences > Add-ons > FPC shows it); "
            "try again in a moment"
        )
    if status.state == MISSING:
        raise RuntimeError(
            "no worker Python with torch and OpenCV: press Install Worker in the FPC "
            f"preferences, or run `make venv` in {EXTENSION_ROOT}, or set Worker Python"
        )
    raise RuntimeError(f"the worker Python is broken: {status.reason}")


def _can_run_worker(python: str) -> bool:
    """Whether ``python`` passes the worker's import check (blocking)."""
    return isinstance(probe(python, _worker_env()), dict)
