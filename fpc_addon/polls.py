"""The one shape of an operator's ``poll()``: allowed unless something blocks it, and then
the reason shown on the greyed-out button (``poll_message_set``)."""

from __future__ import annotations


def allowed_unless(cls, blocked: bool, message: str) -> bool:
    """False with ``message`` set as ``cls``'s poll message where ``blocked``, else True."""
    if blocked:
        cls.poll_message_set(message)
        return False
    return True
