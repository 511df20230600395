"""Eye gaze from MediaPipe Face Mesh iris points, as ARKit eyeLook shape-key weights.

Input points are ``(T, 478, 3)`` MediaPipe points with the refined irises (468-472 the
subject's right iris, centre 468; 473-477 the left, centre 473), preferably frontalised
(``head_pose.frontalise``) so that a head turn is not read as a glance. Only x and y
are used (an orthographic view of the frontalised face).

Conventions. Eye 0 is the subject's right eye (image left in a frontal view), eye 1
the subject's left. An offset is ``(horizontal, vertical)`` of the iris centre from the
middle of the eye (halfway between its corners), in eye widths (corner-to-corner
distance): horizontal along the corner-to-corner axis, positive towards the subject's
left (image right); vertical perpendicular to it, positive up. ARKit "Left"/"Right" is
the subject's own side; "In" is towards the nose, so the right eye looks in when its
iris moves towards the subject's left, the left eye when it moves towards their right.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping

import numpy as np

from ..sample_head.keys import EYE_LOOK_HORIZONTAL, EYE_LOOK_VERTICAL
from ..take.head_pose import CANTHUS_INDICES

N_POINTS = 478
RIGHT, LEFT = 0, 1

# (subject's-right end, subject's-left end, iris centre) per eye.
_EYE_AXES = ((33, 133, 468), (362, 263, 473))
# Points around each eye that the head-pose fit holds still (its canthus anchors, which
# alternate right, left): where they move after frontalisation, the face mesh itself has
# tilted.
_CANTHUS = (CANTHUS_INDICES[0::2], CANTHUS_INDICES[1::2])
# Lid pairs (upper, lower) at the middle of each eye, for the lid gap.
_LID_PAIRS = (((159, 145), (158, 153), (160, 144)), ((386, 374), (385, 380), (387, 373)))

# Gains: the offset change (eye widths) at which a key reaches weight 1, measured by
# least squares on MediaPipe points of frontal sample-head renders (measure_renders.py,
# NOTES.md) with iris_offsets(frontalised, reference). The sample head's eyeLook keys
# turn the eye by EYE_LOOK_HORIZONTAL = 0.5 rad and EYE_LOOK_VERTICAL = 0.38 rad at 1,
# which moves the pupil by 0.24 (horizontal) and 0.19 (vertical) of the rig's own eye
# width; MediaPipe reads about 60% of the horizontal motion against its wider eye
# corners, 40% upwards and 25% downwards (the lowered upper lid covers the iris).
# For other faces, measure: offset at a known extreme look minus the rest offset. (Measured
# before the canthus drift was taken out of the vertical offset, which reads the sample
# head's vertical glances a little smaller: bench_head_pose, docs/benchmarks.md.)
GAIN_HORIZONTAL = 0.14
GAIN_UP = 0.08
GAIN_DOWN = 0.045
# An eye whose lid gap falls below this fraction of its rest-frame gap counts as closed:
# on real video MediaPipe reads blinks at 0.15-0.3 of the open gap; on the sample head a
# full blink reads 0.26-0.53 and looking fully down 0.76-0.88.
CLOSED_RATIO = 0.6
# Offsets within this many eye widths of straight ahead read as straight ahead. Measured
# (bench_talking, bench_head_pose): a rendered talking take with still eyes, weight MAE
# 0.054 -> 0.050; gaze r on rendered eye turns (h / v, all head poses) 0.975 / 0.921 ->
# 0.977 / 0.912. A zone of 0.01 gave MAE 0.047 but v 0.895.
DEAD_ZONE = 0.005

GAZE_KEYS: tuple[str, ...] = (
    "eyeLookInLeft",
    "eyeLookInRight",
    "eyeLookOutLeft",
    "eyeLookOutRight",
    "eyeLookUpLeft",
    "eyeLookUpRight",
    "eyeLookDownLeft",
    "eyeLookDownRight",
)


class GazeError(ValueError):
    """Points, offsets or parameters unusable for gaze estimation."""


def _check_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] not in (2, 3):
        raise GazeError(f"points must be (T, {N_POINTS}, 3), got shape {p.shape}")
    if p.shape[1] < N_POINTS:
        raise GazeError(
            f"points have {p.shape[1]} landmarks; iris points need {N_POINTS} "
            "(MediaPipe FaceMesh with refine_landmarks=True)"
        )
    return p[..., :2]


def _check_reference(reference: np.ndarray | None, n: int) -> np.ndarray | None:
    if reference is None:
        return None
    ref = np.asarray(reference, dtype=np.float64)
    if ref.ndim != 2 or ref.shape[0] < N_POINTS or ref.shape[1] not in (2, 3):
        raise GazeError(f"reference must be ({N_POINTS}, 3), got shape {ref.shape}")
    return np.broadcast_to(ref[None, :, :2], (n, *ref[:, :2].shape))


def _eye_frame(xy: np.ndarray, eye: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Middle ``(T, 2)``, unit axis towards the subject's left ``(T, 2)``, width ``(T,)``."""
    a, b, _ = _EYE_AXES[eye]
    span = xy[:, b] - xy[:, a]
    width = np.linalg.norm(span, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = span / width[:, None]
    return (xy[:, a] + xy[:, b]) / 2.0, u, width


def iris_offsets(points: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """``(T, 2, 2)`` iris offsets in eye widths: [eye (right, left), (horizontal, vertical)].

    Args:
        points: ``(T, 478, 3)`` MediaPipe points, frontalised (``head_pose.frontalise``).
        reference: ``(478, 3)`` shape in the same frame (``HeadPose.reference``) whose eye
            corners give every frame's eye middle, axis and width. Recommended with
            frontalised points: there the eye does not move, and a frame's own corners
            jitter with the iris (MediaPipe drags them along), which shrinks and
            blurs the offsets. With it, the vertical offset also discounts the drift of
            the eye's canthus points from the reference (the mesh tilting with an
            expression). Default: each frame's own corners.
    Returns:
        0 is the middle of the eye; horizontal positive towards the subject's left,
        vertical positive up (module docstring). Missing points give NaN.
    """
    xy = _check_points(points)
    corners = _check_reference(reference, len(xy))
    frame_xy = xy if corners is None else corners
    out = np.full((len(xy), 2, 2), np.nan)
    for eye in (RIGHT, LEFT):
        mid, u, width = _eye_frame(frame_xy, eye)
        up = np.stack([u[:, 1], -u[:, 0]], axis=-1)  # u turned a quarter towards image up
        d = xy[:, _EYE_AXES[eye][2]] - mid
        if corners is not None:
            # The face mesh tilts a little with expressions (a smile reads as a 2-3 degree
            # nod), which fixed reference corners would read as a glance; the eye's own
            # canthus points tilt with it. Vertically only: sideways the same shift cost the
            # horizontal gaze (docs/benchmarks.md, "Gaze that a smile does not move").
            canthus = list(_CANTHUS[eye])
            drift = (xy[:, canthus] - corners[:, canthus]).mean(axis=1)
            d = d - np.einsum("tc,tc->t", drift, up)[:, None] * up
        with np.errstate(invalid="ignore", divide="ignore"):
            out[:, eye, 0] = np.einsum("tc,tc->t", d, u) / width
            out[:, eye, 1] = np.einsum("tc,tc->t", d, up) / width
    return out


def eye_openness(points: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """``(T, 2)`` lid gap of each eye (right, left) in eye widths, mean of 3 lid pairs.

    ``reference``: as in :func:`iris_offsets`, the shape whose corners give the width.
    """
    xy = _check_points(points)
    corners = _check_reference(reference, len(xy))
    frame_xy = xy if corners is None else corners
    out = np.empty((len(xy), 2))
    for eye in (RIGHT, LEFT):
        _, _, width = _eye_frame(frame_xy, eye)
        gaps = [np.linalg.norm(xy[:, a] - xy[:, b], axis=-1) for a, b in _LID_PAIRS[eye]]
        with np.errstate(invalid="ignore", divide="ignore"):
            out[:, eye] = np.mean(gaps, axis=0) / width
    return out


def _hold(values: np.ndarray, bad: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """Replace ``values[t]`` where ``bad[t]`` by the last good value; ``(T, ...)`` values,
    ``(T,)`` mask. Before any good frame: ``start`` (a stream's last held value) when
    given, else the first good value (zeros when there is none)."""
    good = np.flatnonzero(~bad)
    if start is not None:
        padded = np.concatenate([np.asarray(start, values.dtype)[None], values])
        return _hold(padded, np.concatenate([[False], bad]))[1:]
    if len(good) == 0:
        return np.zeros_like(values)
    last = np.maximum.accumulate(np.where(~bad, np.arange(len(bad)), -1))
    last = np.where(last < 0, good[0], last)
    return values[last]


def gaze_angles(
    offsets: np.ndarray,
    straight_ahead: np.ndarray,
    openness: np.ndarray | None = None,
    rest_openness: np.ndarray | None = None,
    closed_ratio: float = CLOSED_RATIO,
    conjugate_vertical: bool = True,
    start: tuple[np.ndarray, np.ndarray] | None = None,
    conjugate_horizontal: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal and vertical gaze ``(T, 2)`` each (eye widths from ``straight_ahead
    (2, 2)``, + towards the subject's left and up) of :func:`iris_offsets` ``(T, 2, 2)``,
    held where an eye is closed (``openness (T, 2)`` below ``closed_ratio`` x
    ``rest_openness (2,)``) or its iris is missing, and by default the same for both eyes
    (:func:`gaze_weights` has the rules). ``start``: the ``(h (2,), v (2,))`` a stream
    held at its previous frame."""
    off = np.asarray(offsets, dtype=np.float64)
    zero = np.asarray(straight_ahead, np.float64)
    if zero.shape != (2, 2) or not np.isfinite(zero).all():
        raise GazeError(f"straight_ahead must be finite (2, 2) offsets, got {zero.shape}")
    rel = off - zero
    bad = ~np.isfinite(rel).all(axis=-1)  # (T, 2)
    if openness is not None:
        op = np.asarray(openness, dtype=np.float64)
        if op.shape != (len(off), 2):
            raise GazeError(f"openness must be ({len(off)}, 2), got shape {op.shape}")
        rest_open = np.asarray(rest_openness, np.float64)
        if not (rest_open.shape == (2,) and np.isfinite(rest_open).all() and (rest_open > 0).all()):
            raise GazeError("the rest face has closed or missing eyes")
        with np.errstate(invalid="ignore"):
            bad |= ~(op >= closed_ratio * rest_open)
    starts = (None, None) if start is None else start
    out = []  # h: + towards the subject's left; v: + up
    for axis, both in ((0, conjugate_horizontal), (1, conjugate_vertical)):
        first = starts[axis]
        angle = np.empty((len(off), 2))
        if both:
            angle[:] = _conjugate(rel[..., axis], bad, first)
        else:
            for eye in (RIGHT, LEFT):
                angle[:, eye] = _hold(
                    rel[:, eye, axis], bad[:, eye], None if first is None else first[eye]
                )
        out.append(angle)
    return out[0], out[1]


def _conjugate(rel: np.ndarray, bad: np.ndarray, start: np.ndarray | None) -> np.ndarray:
    """``(T, 1)``: the mean over the eyes of one axis of ``rel (T, 2)`` that are not
    ``bad (T, 2)`` (closed or missing), held where neither eye can be read (from
    ``start``'s mean, a stream's previous frame)."""
    none_open = bad.all(axis=1)
    fresh = np.where(bad, 0.0, rel).sum(axis=1) / np.maximum((~bad).sum(axis=1), 1)
    return _hold(fresh, none_open, None if start is None else float(np.mean(start)))[:, None]


def gaze_ramps(
    h: np.ndarray,
    v: np.ndarray,
    gain_horizontal: float = GAIN_HORIZONTAL,
    gain_up: float = GAIN_UP,
    gain_down: float = GAIN_DOWN,
    dead_zone: float = DEAD_ZONE,
) -> dict[str, np.ndarray]:
    """ARKit eyeLook weights ``{name: (T,)}`` in [0, 1] of :func:`gaze_angles`' ``h``, ``v``."""
    gains = {"gain_horizontal": gain_horizontal, "gain_up": gain_up, "gain_down": gain_down}
    for name, gain in gains.items():
        if not gain > 0:
            raise GazeError(f"{name} must be positive, got {gain}")

    def ramp(x: np.ndarray, gain: float) -> np.ndarray:
        return np.clip((x - dead_zone) / gain, 0.0, 1.0)

    return {
        "eyeLookInRight": ramp(h[:, RIGHT], gain_horizontal),
        "eyeLookOutRight": ramp(-h[:, RIGHT], gain_horizontal),
        "eyeLookInLeft": ramp(-h[:, LEFT], gain_horizontal),
        "eyeLookOutLeft": ramp(h[:, LEFT], gain_horizontal),
        "eyeLookUpRight": ramp(v[:, RIGHT], gain_up),
        "eyeLookDownRight": ramp(-v[:, RIGHT], gain_down),
        "eyeLookUpLeft": ramp(v[:, LEFT], gain_up),
        "eyeLookDownLeft": ramp(-v[:, LEFT], gain_down),
    }


def gaze_weights(
    offsets: np.ndarray,
    rest_frame: int = 0,
    gain_horizontal: float = GAIN_HORIZONTAL,
    gain_up: float = GAIN_UP,
    gain_down: float = GAIN_DOWN,
    openness: np.ndarray | None = None,
    closed_ratio: float = CLOSED_RATIO,
    conjugate_vertical: bool = True,
    straight_ahead: np.ndarray | None = None,
    dead_zone: float = DEAD_ZONE,
    conjugate_horizontal: bool = True,
) -> dict[str, np.ndarray]:
    """ARKit eyeLook weights ``{name: (T,)}`` in [0, 1] from :func:`iris_offsets`.

    Args:
        offsets: ``(T, 2, 2)`` iris offsets (eye widths).
        rest_frame: a frame looking straight ahead; its offsets are gaze zero, so every
            key is 0 there.
        gain_horizontal, gain_up, gain_down: offset change from the rest (eye widths)
            at which In/Out, Up and Down keys reach 1; weights are clamped to [0, 1].
        openness: ``(T, 2)`` :func:`eye_openness`; where an eye's lid gap is below
            ``closed_ratio`` times its rest-frame gap (a blink: the iris is covered), or
            its offsets are missing, that eye's gaze holds its last open-eye value
            (before the first open frame: the first open value).
        conjugate_vertical: give both eyes the mean of their vertical offsets (eyes
            move vertically together; one eye's vertical reading is noisy); an eye
            that is held or missing does not count towards the mean.
        conjugate_horizontal: the same for the horizontal offsets. The eyes of an actor
            facing a camera turn together; one eye's reading was noisy enough that the
            mean followed the dlib judge's gaze better on real clips (docs/benchmarks.md,
            "Both eyes read as one"). A change of vergence (a look at something near)
            is lost.
        straight_ahead: ``(2, 2)`` offsets taken as gaze zero instead of the rest frame's
            (e.g. the take's median over open-eye frames: one frame's reading is noisy).
        dead_zone: offset (eye widths) below which a key stays 0, so the detector's
            noise does not become eye darts.
    """
    off = np.asarray(offsets, dtype=np.float64)
    if off.ndim != 3 or off.shape[1:] != (2, 2):
        raise GazeError(f"offsets must be (T, 2, 2), got shape {off.shape}")
    n = len(off)
    if not -n <= rest_frame < n:
        raise GazeError(f"rest_frame {rest_frame} is outside the take's {n} frames")
    if not np.isfinite(off[rest_frame]).all():
        raise GazeError(f"rest frame {rest_frame} has no iris offsets (no face or no iris)")
    zero = off[rest_frame] if straight_ahead is None else straight_ahead
    rest_open = None
    if openness is not None:
        rest_open = np.asarray(openness, np.float64)[rest_frame]
        if not (np.isfinite(rest_open).all() and (rest_open > 0).all()):
            raise GazeError(f"rest frame {rest_frame} has closed or missing eyes")
    h, v = gaze_angles(
        off, zero, openness, rest_open, closed_ratio, conjugate_vertical,
        conjugate_horizontal=conjugate_horizontal,
    )  # fmt: skip
    return gaze_ramps(h, v, gain_horizontal, gain_up, gain_down, dead_zone)


# The eye rotation at weight 1 of an eyeLook key, in degrees: the sample head's, on which
# GAIN_HORIZONTAL, GAIN_UP and GAIN_DOWN were measured; so the weights map back to the
# actor's eye turn.
EYE_YAW_DEG = float(np.degrees(EYE_LOOK_HORIZONTAL))
EYE_PITCH_DEG = float(np.degrees(EYE_LOOK_VERTICAL))


def eye_euler(weights: Mapping[str, np.ndarray]) -> np.ndarray:
    """``(T, 2, 2)`` degrees: each eye's turn [eye (right, left), (yaw, pitch)] from ARKit
    eyeLook weights ``{name: (T,)}`` (:func:`gaze_weights`), in :mod:`core.take.head_pose`'s
    conventions: yaw + towards the subject's left, pitch + down. A key missing reads 0."""
    length = max((len(v) for v in weights.values()), default=0)

    def w(name: str) -> np.ndarray:
        return np.asarray(weights.get(name, np.zeros(length)), np.float64)

    out = np.zeros((length, 2, 2))
    for eye, side in ((RIGHT, "Right"), (LEFT, "Left")):
        inward, outward = w(f"eyeLookIn{side}"), w(f"eyeLookOut{side}")
        towards_left = inward - outward if eye == RIGHT else outward - inward
        out[:, eye, 0] = EYE_YAW_DEG * towards_left
        out[:, eye, 1] = EYE_PITCH_DEG * (w(f"eyeLookDown{side}") - w(f"eyeLookUp{side}"))
    return out


def eye_euler_rows(rows: np.ndarray) -> np.ndarray:
    """:func:`eye_euler` ``(T, 2, 2)`` degrees of ``rows (T, 8)`` eyeLook weights in
    :data:`GAZE_KEYS` order."""
    rows = np.asarray(rows, np.float64)
    if rows.ndim != 2 or rows.shape[1] != len(GAZE_KEYS):
        raise GazeError(f"gaze rows of shape {rows.shape}; expected (T, {len(GAZE_KEYS)})")
    return eye_euler({k: rows[:, j] for j, k in enumerate(GAZE_KEYS)})


# ---------------------------------------------------------------------------------------
# key names

_SIDE_WORDS = {"l": "L", "left": "L", "r": "R", "right": "R"}
_SUFFIX = re.compile(r"^(?P<base>.+?)[_.\- ]?(?P<side>Left|Right|L|R)$")
_SUFFIX_SEP = re.compile(r"^(?P<base>.+?)[_.\- ](?P<side>left|right|l|r)$", re.IGNORECASE)
_PREFIX = re.compile(r"^(?P<side>left|right|l|r)[_.\- ](?P<base>.+)$", re.IGNORECASE)


def split_side(name: str) -> tuple[str, str | None]:
    """``(base, side)`` of a shape-key name: side "L", "R" or None; base lower-cased
    without separators. ``eyeLookInLeft``, ``eyeLookIn_L``, ``eyeLookIn.L``, ``eyeLookInL``,
    ``L_eyeLookIn`` and ``eyeLookIn_left`` all give ``("eyelookin", "L")``.
    """
    for pattern in (_SUFFIX_SEP, _PREFIX, _SUFFIX):
        m = pattern.match(name)
        if m:
            base = re.sub(r"[_.\- ]", "", m["base"]).lower()
            return base, _SIDE_WORDS[m["side"].lower()]
    return re.sub(r"[_.\- ]", "", name).lower(), None


def match_key_names(
    names: Iterable[str], rig_names: Iterable[str], swap_sides: bool = False
) -> dict[str, str]:
    """Map each name in ``names`` (e.g. :data:`GAZE_KEYS`) to the rig key with the same
    base and side, whatever the rig's side style; names the rig lacks are left out.

    ``swap_sides``: the rig's Left/Right are the viewer's, not the subject's.
    """
    swap = {"L": "R", "R": "L", None: None}
    table: dict[tuple[str, str | None], str] = {}
    for rig_name in rig_names:
        key = split_side(rig_name)
        table.setdefault(key, rig_name)  # the first of duplicate spellings wins
    out = {}
    for name in names:
        base, side = split_side(name)
        found = table.get((base, swap[side] if swap_sides else side))
        if found is not None:
            out[name] = found
    return out


def weights_for_rig(
    weights: Mapping[str, np.ndarray],
    rig_names: Iterable[str],
    swap_sides: bool = False,
    strict: bool = False,
) -> dict[str, np.ndarray]:
    """Rename ``weights`` (ARKit names, as from :func:`gaze_weights`) to a rig's key names.

    Keys the rig lacks are dropped, or raise :class:`GazeError` when ``strict``.
    """
    rig_names = list(rig_names)
    mapping = match_key_names(weights, rig_names, swap_sides)
    missing = [k for k in weights if k not in mapping]
    if strict and missing:
        raise GazeError(f"rig has no shape key for {', '.join(missing)}")
    return {mapping[k]: np.asarray(v) for k, v in weights.items() if k in mapping}
