"""The pipeline's user-facing error: the message names the file or option and the fix."""

from __future__ import annotations


class PipelineError(ValueError):
    """A step that cannot run on the given inputs; ``str()`` is the message for the user."""
