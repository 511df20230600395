"""``python -m fpc.fpc_addon.cli COMMAND ...``: the ``fpc`` command line (used by background jobs).

In a worker without ``bpy``, a command that reads a .blend is re-run in Blender itself
(:func:`..jobs.worker_env.relaunch_in_blender`)."""

import sys

from ..jobs.worker_env import exit_without_teardown, relaunch_in_blender

code = relaunch_in_blender(sys.argv[1:])
if code is None:
    from .main import main

    code = main()
exit_without_teardown(code)
sys.exit(code)
