"""The ``fpc`` command line, also runnable as a headless Blender script.

Two ways in, one code path:

* ``fpc COMMAND ...`` (console script installed by ``pip install -e .``; uses the
  ``bpy`` module from PyPI where a command needs Blender);
* ``blender --background [FILE.blend] --python <extension>/fpc_addon/cli/main.py -- COMMAND ...``
  inside a Blender that has the extension (the open .blend is used when a command's
  ``--blend`` is left out).

Each command lives in a module listed in ``COMMAND_MODULES`` that defines
``add_commands(subparsers)``; a command's handler returns an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

COMMAND_MODULES: tuple[str, ...] = (
    ".dataset",
    ".take",
    ".motion",
    ".solve",
    ".rig",
    ".capture",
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
    )


def _loaded_error(module: str, name: str) -> tuple[type[Exception], ...]:
    """``(module.name,)`` if ``module`` is already imported (it can only raise then), else
    ``()``: keeps torch out of commands that never load a motion model."""
    full = importlib.util.resolve_name(module, __package__)
    loaded = sys.modules.get(full)
    return (getattr(loaded, name),) if loaded is not None else ()


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every registered command."""
    parser = argparse.ArgumentParser(
        prog="fpc", description="FPC facial performance capture (Blender extension CLI)"
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name, __package__).add_commands(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]`` or what follows ``--`` in Blender) and run."""
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(
            "fpc: interrupted; finished work is kept and the job resumes on the next run",
            file=sys.stderr,
        )
        return 130
    except user_errors() as exc:  # evaluated when raised: sees modules loaded by then
        print(f"fpc: error: {exc}", file=sys.stderr)
        return 2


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
