"""Which face is the actor when a frame shows several (numpy only).

The user's choice (``--face``) names the actor to start with: ``largest`` (the default),
``left``, ``right`` (in the image) or ``N``, the N-th face from the left (1-based). From
then on the chooser follows that actor: each frame's face is the one nearest to where the
followed face is predicted to be (its last centre moved by its last velocity) and of a
like size, so two actors who cross do not swap. A face lost for more than
:data:`REACQUIRE_FRAMES` frames is chosen again by the same rule.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

CHOICES = ("largest", "left", "right")
REACQUIRE_FRAMES = 12  # frames without the followed face before it is chosen anew
SMOOTH = 0.5  # share of the newest step in the velocity estimate


class FaceChoiceError(ValueError):
    """A ``--face`` value that is none of the choices."""


def parse_face(text: str | int) -> str | int:
    """``largest`` / ``left`` / ``right`` or a 1-based face number from ``text``."""
    value = str(text).strip().lower()
    if value in CHOICES:
        return value
    if value.isdigit() and int(value) >= 1:
        return int(value)
    raise FaceChoiceError(
        f"--face {text!r}: use largest, left, right or the face's number from the left (1, 2, ...)"
    )


def describe(choice: str | int) -> str:
    """``"the largest face"``, ``"face 2 from the left"``..."""
    if isinstance(choice, int):
        return f"face {choice} from the left"
    return {"largest": "the largest face", "left": "the leftmost face"}.get(
        choice, "the rightmost face"
    )


def _centre(box: np.ndarray) -> np.ndarray:
    return np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2], np.float64)


def _side(box: np.ndarray) -> float:
    return float(max(box[2] - box[0], box[3] - box[1], 1e-6))


@dataclass
class FaceChooser:
    """Picks the actor among each frame's face boxes (``(4,)`` x0, y0, x1, y1 px).

    ``follow``: track the chosen face from frame to frame (frames in order); off, every
    frame is chosen by the rule alone. :attr:`last` is how many faces the last frame had."""

    choice: str | int = "largest"
    follow: bool = True
    last: int = 0
    _centre: np.ndarray | None = None
    _velocity: np.ndarray | None = None
    _side: float = 0.0
    _lost: int = 0

    def __post_init__(self) -> None:
        self.choice = parse_face(self.choice)

    def by_rule(self, boxes: Sequence[np.ndarray]) -> int | None:
        """The index the rule alone gives (None when ``choice`` is a number past the count)."""
        if isinstance(self.choice, int):
            order = np.argsort([_centre(b)[0] for b in boxes], kind="stable")
            return int(order[self.choice - 1]) if self.choice <= len(boxes) else None
        if self.choice == "largest":
            return int(np.argmax([(b[2] - b[0]) * (b[3] - b[1]) for b in boxes]))
        xs = [_centre(b)[0] for b in boxes]
        return int(np.argmin(xs) if self.choice == "left" else np.argmax(xs))

    def pick(self, boxes: Sequence[np.ndarray]) -> int | None:
        """Index into ``boxes`` of the actor's face in this frame, or None (no face, or
        not the chosen one)."""
        boxes = [np.asarray(b, np.float64) for b in boxes]
        self.last = len(boxes)
        if not boxes:
            self._lose()
            return None
        if not self.follow or self._centre is None:
            index = self.by_rule(boxes)
        else:
            predicted = self._centre + (self._velocity if self._velocity is not None else 0.0)
            costs = [
                np.linalg.norm(_centre(b) - predicted) / self._side
                + abs(np.log(_side(b) / self._side))
                for b in boxes
            ]
            index = int(np.argmin(costs))
        if index is None:
            self._lose()
            return None
        if self.follow:
            self._follow(boxes[index])
        return index

    def _follow(self, box: np.ndarray) -> None:
        centre = _centre(box)
        if self._centre is not None:
            step = centre - self._centre
            self._velocity = (
                step if self._velocity is None else SMOOTH * step + (1 - SMOOTH) * self._velocity
            )
        self._centre, self._side, self._lost = centre, _side(box), 0

    def _lose(self) -> None:
        self._lost += 1
        if self._lost > REACQUIRE_FRAMES:
            self._centre = self._velocity = None

    def resume(self, box: np.ndarray) -> None:
        """Follow the face at ``box`` as if it had been picked last (a resumed run)."""
        if self.follow:
            self._follow(np.asarray(box, np.float64))


def crowd_note(counts: Sequence[int], choice: str | int) -> str:
    """A line for a take whose frames showed ``counts`` faces each, when some showed more
    than one, else ``""``."""
    counts = np.asarray(counts, int)
    if not len(counts) or counts.max() <= 1:
        return ""
    return (
        f"up to {counts.max()} faces in a frame, more than one on {int((counts > 1).sum())} of "
        f"{len(counts)} frames; following {describe(choice)} (--face largest|left|right|N, "
        "or the Take panel's Actor, picks another)"
    )
