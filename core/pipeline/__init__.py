"""The steps every entry point calls (CLI, operators, demo, benchmarks): feature sets of
takes and datasets, take codes, encoder training and the solve. Pure: no bpy, no print;
failures raise :class:`PipelineError` (or the typed error of the format at fault) and
progress goes through one callback. The Blender side (library rendering, landmark
projection, applying a solve) is :mod:`fpc_addon.render.library`."""
