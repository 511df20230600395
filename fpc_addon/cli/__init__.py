"""The ``fpc`` command line: one module per workflow step, each a thin adapter that parses
arguments, calls core and fpc_addon, and prints (``main`` holds the parser)."""
