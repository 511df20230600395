"""Blender glue shared by operators and panels: bpy I/O, rendering, background jobs,
property groups, preferences and the headless ``fpc`` command line."""
