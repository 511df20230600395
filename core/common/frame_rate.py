"""A camera's frame rate as measured from when its frames came, not as its driver claims.

A webcam in dim light may claim 30 fps and deliver 15: a recording marked 30 would then
play twice as fast as the performance, and a filter set for 30 fps would smooth twice as
long as meant. No OpenCV here: Blender's side of the live capture uses it too.
"""

from __future__ import annotations

RATE_WINDOW_S = 1.0  # a camera's rate is measured over this much of its frames
RATE_TOLERANCE = 0.05  # a measured rate this close to the claimed one is the claimed one
MAX_RATE = 240.0


def measured_rate(frames: int, span_s: float, claimed: float) -> float:
    """Frames per second of ``frames`` frames read over ``span_s`` seconds (first read to
    last): the ``claimed`` rate when within :data:`RATE_TOLERANCE` of it, or when they
    span less than half of :data:`RATE_WINDOW_S` (too little to tell); at most
    :data:`MAX_RATE`."""
    if frames < 2 or span_s < RATE_WINDOW_S / 2:
        return float(claimed)
    rate = min((frames - 1) / span_s, MAX_RATE)
    return float(claimed) if abs(rate / claimed - 1.0) <= RATE_TOLERANCE else rate
