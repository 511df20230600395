"""The ``fpc`` command line, also runnable as a headless Blender script.

Two ways in, one code path:

* ``fpc COMMAND ...`` (console script installed by ``pip install -e .``; uses the
  ``bpy`` module from PyPI where a command needs Blender);
* ``blender --background [FILE.blend] --python <extension>/fpc_addon/cli/main.py -- COMMAND ...``
  inside a Blender that has the extension (the open .blend is used when a command's
  ``--blend`` is left out).

Each command lives in a module listed in ``COMMAND_MODULES`` that defines
``add_commands(subparsers)``; a command's handler returns an exit code.

Errors: every failure a user can cause ends in one line ``fpc: error: ...`` naming the
file or option and the fix, exit status 2, no traceback (:func:`main`); ``--debug`` (before
or after the command) shows the traceback instead. Operating-system errors (read-only
folder, full disk, a folder where a file is expected...) are worded by :func:`os_error_message`.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import importlib.util
import sys
import traceback

# No relative import at module level: Blender runs this file as a script too (then it is
# no package until :func:`_load_as_package`).
COMMAND_MODULES: tuple[str, ...] = (
    ".dataset",
    ".take",
    ".motion",
    ".solve",
    ".rig",
    ".capture",
    ".live",
    ".demo",
)


class CommandError(Exception):
    """A user-facing failure of argument handling: printed as ``fpc: error: ...``, exit 2."""


def user_errors() -> tuple[type[Exception], ...]:
    """The library's typed errors whose message is meant for the user (each names the file
    or option and the fix): the CLI prints them as ``fpc: error: ...`` with exit code 2."""
    from ...core.common.fileio import FormatError
    from ...core.common.images import ImageError
    from ...core.common.optional import MissingDependency
    from ...core.common.outputs import OutputError
    from ...core.expression.features import FeatureError
    from ...core.pipeline.errors import PipelineError
    from ...core.rig.dataset import DatasetError
    from ...core.rig.poses import PoseLibraryError
    from ...core.rig.spec import RigError
    from ...core.solve.keyframes import KeyframeError
    from ...core.take.face_detect import FaceModelError
    from ...core.take.store import TakeError
    from ...core.take.video import VideoError

    return (
        CommandError,
        OutputError,
        PipelineError,
        FormatError,
        ImageError,
        MissingDependency,
        FeatureError,
        DatasetError,
        PoseLibraryError,
        RigError,
        KeyframeError,
        FaceModelError,
        TakeError,
        VideoError,
        FileNotFoundError,
        *_loaded_error("...core.motion.checkpoint", "MotionModelError"),
        *_loaded_error("...core.take.live_source", "LiveSourceError"),  # OpenCV's
    )


def _loaded_error(module: str, name: str) -> tuple[type[Exception], ...]:
    """``(module.name,)`` if ``module`` is already imported (it can only raise then), else
    ``()``: keeps torch out of commands that never load a motion model."""
    full = importlib.util.resolve_name(module, __package__)
    loaded = sys.modules.get(full)
    return (getattr(loaded, name),) if loaded is not None else ()


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every registered command."""
    from .arguments import FpcArgumentParser

    parser = FpcArgumentParser(
        prog="fpc", description="FPC facial performance capture (Blender extension CLI)"
    )
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name, __package__).add_commands(subparsers)
    for command in subparsers.choices.values():  # `fpc CMD ... --debug` works too
        command.add_argument(
            "--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP
        )
    return parser


DEBUG_HELP = "on an error, show the Python traceback (for a bug report) instead of one line"


def os_error_message(exc: OSError) -> str:
    """One line for an operating-system error, naming the path (when the error has one)
    and the fix."""
    where = f"{exc.filename}: " if exc.filename is not None else ""
    if getattr(exc, "filename2", None) is not None:
        where = f"{exc.filename} -> {exc.filename2}: "
    reasons = {
        errno.ENOSPC: "no space left on the disk; free some space or choose another folder",
        errno.EACCES: "permission denied; choose a folder you can write to, or fix its "
        "permissions",
        errno.EPERM: "operation not permitted; choose a folder you can write to, or fix its "
        "permissions",
        errno.EROFS: "the folder is read-only; choose a writable folder",
        errno.EISDIR: "is a folder where a file is expected; pass a file name",
        errno.ENOTDIR: "a part of this path is a file, not a folder; check the path",
        errno.ENOENT: "not found; check the path",
        errno.EEXIST: "already exists; choose another name",
        errno.ENAMETOOLONG: "the name is too long; choose a shorter path",
    }
    if hasattr(errno, "EDQUOT"):
        reasons[errno.EDQUOT] = "disk quota exceeded; free some space or choose another folder"
    reason = reasons.get(exc.errno)
    if reason is None:
        reason = f"{exc.strerror or exc}; check the path, the permissions and the free space"
    return where + reason


def _message(exc: Exception) -> str:
    """The user's line for ``exc``: an OS error (with an errno) worded by
    :func:`os_error_message`, FPC's own errors by their message."""
    if isinstance(exc, OSError) and exc.errno is not None:
        return os_error_message(exc)
    return str(exc)


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]`` or what follows ``--`` in Blender) and run."""
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # a usage error (printed, status 2) or --help (status 0)
        return int(exc.code or 0)
    debug = bool(getattr(args, "debug", False))
    from ...core.common.integrity import show_damaged_file_warnings_as_lines

    show_damaged_file_warnings_as_lines()  # a set-aside file is one `fpc: warning:` line
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(
            "fpc: interrupted; finished work is kept and the job resumes on the next run",
            file=sys.stderr,
        )
        return 130
    except user_errors() as exc:  # evaluated when raised: sees modules loaded by then
        return _fail(_message(exc), debug)
    except BrokenPipeError:  # the reader of our output went away (`fpc ... | head`)
        return 141  # as a shell reports SIGPIPE; nothing to say to a closed pipe
    except OSError as exc:
        return _fail(_message(exc), debug)
    except MemoryError:
        return _fail(
            "out of memory; use smaller sizes or counts, or a machine with more memory", debug
        )
    except Exception as exc:  # a bug, not the user's doing: still one line unless --debug
        return _fail(
            f"unexpected {type(exc).__name__}: {exc}; re-run with --debug for the traceback "
            "and report it",
            debug,
        )


def _fail(message: str, debug: bool) -> int:
    """Print the error line (and with ``--debug`` the traceback first); exit status 2."""
    if debug:
        traceback.print_exc()
    print(f"fpc: error: {_one_line(message)}", file=sys.stderr)
    return 2


def _one_line(message: str) -> str:
    return " ".join(message.split()) or "failed (no message); re-run with --debug"


def _load_as_package() -> None:
    """Import this extension as package ``fpc`` when Blender runs the file as a script."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    if "fpc" not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            "fpc", root / "__init__.py", submodule_search_locations=[str(root)]
        )
        module = importlib.util.module_from_spec(spec)
        sys.modules["fpc"] = module
        spec.loader.exec_module(module)


if __name__ == "__main__":
    _load_as_package()
    from fpc.fpc_addon.cli import main as _cli
    from fpc.fpc_addon.jobs.worker_env import exit_without_teardown

    code = _cli.main()
    exit_without_teardown(code)  # the bpy 4.x module's exit handlers crash or hang
    if code:
        sys.exit(code)
