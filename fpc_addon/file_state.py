"""State that belongs to the open file, and the handlers that keep it so.

FPC keeps some things in Python rather than in the .blend: the loaded solve inputs and
solved weights, the keyframe proposals, open takes, model summaries, the panels' cached
disk and mesh facts, and the running jobs. They describe the file that was open when
they were made, so:

* ``load_pre`` stops the jobs that hold the old file's data (the training-data render);
  workers keep running and are no longer loaded into any file;
* ``load_post`` forgets all per-file state and reads the new file's solve cache;
* ``undo_post`` / ``redo_post`` drop the cached mesh facts (an undo may change landmarks)
  and re-show the live preview, which shows only weights solved from the keyframes as
  they are after the undo.
"""

from __future__ import annotations

import bpy
from bpy.app.handlers import persistent

from .jobs import registry
from .props import solve as props_solve
from .props import take as props_take
from .props import ui_cache


def reset_file_state() -> None:
    """Forget everything FPC computed for the file that was open."""
    props_solve.reset()
    props_take.forget_takes()
    ui_cache.clear()


@persistent
def _on_load_pre(*_args) -> None:
    registry.stop_file_bound_jobs()


@persistent
def _on_load_post(*_args) -> None:
    reset_file_state()
    registry.file_loaded()
    scene = bpy.context.scene
    settings = getattr(scene, "fpc_solve", None) if scene is not None else None
    if settings is not None:
        props_solve.load_inputs_quietly(settings)


@persistent
def _on_undo_redo(*_args) -> None:
    ui_cache.clear()
    scene = bpy.context.scene
    if scene is not None:
        props_solve.apply_preview(scene)


HANDLERS = (
    ("load_pre", _on_load_pre),
    ("load_post", _on_load_post),
    ("undo_post", _on_undo_redo),
    ("redo_post", _on_undo_redo),
)


def register_handlers() -> None:
    for name, handler in HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if handler not in handlers:
            handlers.append(handler)


def unregister_handlers() -> None:
    for name, handler in HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        while handler in handlers:
            handlers.remove(handler)
