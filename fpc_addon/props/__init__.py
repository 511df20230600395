"""Scene property groups of each workflow step (``bpy.types.Scene.fpc_*``), read by the
operators and drawn by the panels."""
