"""The capture as a stream: one camera frame in, the rig's weights, head and gaze out.

The steps are the offline capture's own (:mod:`core.pipeline.calibration` reads each
frame, :func:`core.pipeline.solving.blend_weights` solves it); only two things differ:

- the actor's rest face comes from a second of their neutral face (:meth:`LiveSolver.calibrate`)
  instead of the whole take, and
- the weights are One-Euro filtered causally, frame by frame (:class:`core.solve.dense.OneEuro`),
  instead of forward and back over the take.

Each tracked frame also carries its weights before the filters (:attr:`LiveFrame.raw`),
so a recording can be filtered forward and back once it ends (:func:`lag_free_weights`):
the same weights as the offline capture with the same rest face, without the causal
filter's lag (docs/benchmarks.md, "Recorded keys without the filter's lag").

Where the face is lost, the last pose holds for ``hold_s`` seconds, then eases to rest
over ``ease_s``. Numpy and the encoder only: no camera, no Blender (those are the
caller's, :mod:`core.take.live_source` and ``fpc live``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..common.frame_rate import measured_rate
from ..common.regions import HALVES
from ..solve import blinks, dense, gaze
from ..solve.inputs import SolveInputs, key_columns
from .calibration import (
    Calibration,
    FrameReadings,
    calibrate,
    face_features,
    fit_offsets,
    read_frames,
    window_frames,
)
from .errors import PipelineError
from .solving import blend_weights, filter_settings, fit_rest_offsets

CALIBRATION_S = 1.0  # seconds of the actor's neutral face a calibration reads
HOLD_S = 0.5  # a lost face's last pose holds this long ...
EASE_S = 0.5  # ... then eases to rest over this long

CALIBRATING, TRACKING, HOLDING, EASING, RESTING = (
    "calibrating",
    "tracking",
    "holding",
    "easing",
    "resting",
)


@dataclass
class RigExamples:
    """What a rig brings to the solve, the same for every frame: its ``key_names`` and
    their ``halves``, the dense solve's examples (half -> codes ``(N, c)``, weights
    ``(N, m)``), the landmark fit's basis (half -> ``(m, D)``, or None) and the keys the
    solve holds at 0 (:attr:`SolveInputs.held_names`)."""

    key_names: list[str]
    halves: list[str]
    example_codes: dict[str, np.ndarray]
    example_weights: np.ndarray
    fit_basis: dict[str, np.ndarray] | None = None
    held_names: list[str] = field(default_factory=list)

    @classmethod
    def of_inputs(cls, inputs: SolveInputs) -> RigExamples:
        """The rig's part of a take's solve inputs."""
        codes, weights = inputs.examples()
        return cls(
            list(inputs.key_names),
            list(inputs.halves),
            codes,
            weights,
            inputs.fit_basis,
            list(inputs.held_names),
        )


@dataclass
class LiveFrame:
    """One solved frame: ``time`` (s, when it was read), ``weights`` ``(m,)`` in the rig's
    key order (as shown: causally filtered), ``head_euler`` ``(3,)`` degrees (yaw, pitch,
    roll) from the calibrated head, ``state`` (calibrating, tracking, holding, easing or
    resting), whether a face was ``found``, and whether its image went into a recording
    (``recorded``, set by the loop that reads the camera). ``raw`` ``(m,)``: the frame's
    weights before the temporal filters, on frames solved from a face (None on the
    others); ``segment``: the filter's run, counted up each time the filter starts again
    (a calibration ends, the face comes back), where a forward-and-back filter of the raw
    weights must start again too. ``gaze`` ``(8,)``: the eyes' ARKit eyeLook weights in
    :data:`core.solve.gaze.GAZE_KEYS` order, as shown (what eyes turned by bones follow,
    whatever keys the rig has: :func:`core.solve.gaze.eye_euler`), None while the irises
    give no gaze (gaze off, no iris at rest); ``raw_gaze`` before their filter, on frames
    solved from a face."""

    time: float
    weights: np.ndarray
    head_euler: np.ndarray
    state: str
    found: bool
    recorded: bool = False
    raw: np.ndarray | None = None
    segment: int = 0
    gaze: np.ndarray | None = None
    raw_gaze: np.ndarray | None = None


@dataclass
class _Collecting:
    meshes: list[np.ndarray] = field(default_factory=list)
    times: list[float] = field(default_factory=list)  # s, when each was read


class LiveSolver:
    """Frames of one actor in, :class:`LiveFrame` out; :meth:`step` once per camera frame.

    ``rig``: the rig's :class:`RigExamples`; ``encoder``: its expression encoder bundle
    (exact landmarks); ``fps``: the camera's rate, for the filter. The first
    ``calibration_s`` seconds' worth of frames with a face (``calibration_s * fps``, as
    the offline capture's window counts them) calibrate the actor's rest face (they should
    hold a neutral face); :meth:`calibrate` starts another calibration, during which the
    old one stays in use. ``gaze_keys``: eyeLook keys from the irises (as ``fpc capture``);
    ``temporal_filter``: the causal One-Euro filter on the weights (off: each frame's own
    solve, as ``fpc capture --no-filter``)."""

    def __init__(
        self,
        rig: RigExamples,
        encoder,
        fps: float,
        calibration_s: float = CALIBRATION_S,
        hold_s: float = HOLD_S,
        ease_s: float = EASE_S,
        gaze_keys: bool = True,
        neighbours: int = dense.DEFAULT_K,
        fit_share: float | None = None,
        temporal_filter: bool = True,
    ) -> None:
        if not fps > 0:
            raise PipelineError(f"the camera's frame rate must be positive, not {fps}")
        self.rig, self.encoder, self.fps = rig, encoder, float(fps)
        self.claimed_fps = self.fps  # the camera's own word; fps is measured at calibrations
        self.calibration_s, self.hold_s, self.ease_s = calibration_s, hold_s, ease_s
        self.gaze_keys, self.neighbours, self.fit_share = gaze_keys, neighbours, fit_share
        self.temporal_filter = temporal_filter
        self.calibration: Calibration | None = None
        self._collecting: _Collecting | None = _Collecting()
        self._make_filters()
        self._gaze_state: tuple[np.ndarray, np.ndarray] | None = None
        self._gaze_names: list[str] = []
        self._closures = np.zeros((0, 2))  # the lid closures of the frames before (blinks)
        self._shown = np.zeros(len(rig.key_names), np.float32)
        self._gaze_shown: np.ndarray | None = None  # (8,) GAZE_KEYS weights, as shown
        self._gaze_lost_from: np.ndarray | None = None
        self._head = np.zeros(3, np.float32)
        self._lost_since: float | None = None
        self._lost_from: tuple[np.ndarray, np.ndarray] | None = None
        self._segment = 0  # the filter's run (LiveFrame.segment)

    @property
    def calibrating(self) -> bool:
        """True while a calibration is collecting frames."""
        return self._collecting is not None

    @property
    def calibration_due(self) -> bool:
        """True when the next frame with a face completes a calibration: that frame's step
        measures the rest face (about 0.1 s on 2 cores, a few frames' time)."""
        c = self._collecting
        return c is not None and len(c.meshes) >= window_frames(self.calibration_s, self.fps)

    def calibrate(self) -> None:
        """Measure the rest face again from the next ``calibration_s`` seconds' worth of
        frames with a face."""
        self._collecting = _Collecting()

    def use_calibration(self, cal: Calibration) -> None:
        """Read frames against ``cal`` (e.g. an offline take's) instead of collecting one;
        ``cal.fit_zero`` must be set."""
        if cal.reference is None or cal.fit_zero is None:
            raise PipelineError("a live calibration needs a head reference and the fit's zero")
        self.calibration, self._collecting = cal, None

    def step(self, mesh: np.ndarray | None, time: float) -> LiveFrame:
        """Solve one frame: ``mesh`` ``(478, 3)`` face-mesh px of the actor, or None where
        no face was found; ``time`` in seconds (monotonic) when the frame was read."""
        found = bool(mesh is not None and np.isfinite(mesh).all())
        if found and self._collecting is not None:
            self._collect(np.asarray(mesh, np.float32), time)
        if self.calibration is None:
            return LiveFrame(time, self._shown.copy(), self._head.copy(), CALIBRATING, found)
        readings = (
            read_frames(np.asarray(mesh, np.float32)[None], self.calibration.reference)
            if found
            else None
        )
        if readings is None or not np.isfinite(readings.landmarks).all():
            return self._lost(time, found)
        if self._lost_since is not None:  # the face is back: go on from what is shown
            self._weights_filter.reset(self._shown)
            if self._gaze_shown is not None:
                self._gaze_filter.reset(self._gaze_shown)
            self._lost_since = self._lost_from = None
            self._segment += 1
        self._shown, raw, raw_gaze = self._solve(readings)
        self._head = readings.head_euler[0].astype(np.float32)
        state = CALIBRATING if self._collecting is not None else TRACKING
        return LiveFrame(
            time, self._shown.copy(), self._head.copy(), state, True, raw=raw,
            segment=self._segment, gaze=_copy(self._gaze_shown), raw_gaze=raw_gaze,
        )  # fmt: skip

    # ------------------------------------------------------------------ internals

    def _make_filters(self) -> None:
        self._weights_filter = dense.OneEuro(self.fps, *filter_settings(self.rig.key_names))
        self._gaze_filter = dense.OneEuro(self.fps)

    def _collect(self, mesh: np.ndarray, time: float) -> None:
        c = self._collecting
        # A count of frames, not a span of clock time: the offline capture's window
        # (`calibration_s`) is the take's first frames, and the neutral is chosen among
        # them; one frame more or less in a real-time second changed that choice.
        if len(c.meshes) < window_frames(self.calibration_s, self.fps):
            c.meshes.append(mesh)
            c.times.append(time)
            return
        # The first frame after them. The filters and blink windows count frames at the
        # rate the camera delivered them: a webcam in dim light may claim 30 fps and
        # deliver 15, and the filter's cutoffs in Hz would then be halved.
        self.fps = measured_rate(len(c.times), c.times[-1] - c.times[0], self.claimed_fps)
        self._make_filters()
        # calibrate on the frames before this one, then solve it
        self.use_calibration(self._calibration_of(np.stack(c.meshes)))
        self._gaze_state = None
        self._segment += 1

    def _calibration_of(self, meshes: np.ndarray) -> Calibration:
        cal, readings = calibrate(meshes)
        self._closures = np.zeros((0, 2))  # the blinks' history: the calibration's frames
        if cal.rest_openness is not None:
            closures = blinks.lid_closure(readings.openness, cal.rest_openness)
            self._closures = closures[-blinks.window_frames(self.fps) :]
        rest_gaze = self._gaze(readings, cal, stream=False)[0]
        inputs = self._inputs(readings, cal, gaze.weights_for_rig(rest_gaze, self.rig.key_names))
        if inputs.fit_basis is not None:
            cal.fit_zero = fit_rest_offsets(inputs)
        else:
            cal.fit_zero = {h: np.zeros(0) for h in HALVES}
        return cal

    def _gaze(
        self, readings: FrameReadings, cal: Calibration, stream: bool = True
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """ARKit eyeLook name (:data:`core.solve.gaze.GAZE_KEYS`) -> ``(T,)`` weights of
        ``readings``, as shown and before the filter: held over blinks from the stream's
        last frame, and the first causally filtered, when ``stream``; both empty without
        a gaze."""
        if not self.gaze_keys or cal.gaze_zero is None:
            return {}, {}
        try:
            h, v = gaze.gaze_angles(
                readings.iris,
                cal.gaze_zero,
                readings.openness,
                cal.rest_openness,
                start=self._gaze_state if stream else None,
            )
        except gaze.GazeError:
            return {}, {}
        ramps = gaze.gaze_ramps(h, v)
        if not stream:
            return ramps, ramps
        self._gaze_state = (h[-1], v[-1])
        smooth = self._gaze_filter.step(_gaze_row(ramps))
        shown = {k: np.clip(smooth[j : j + 1], 0.0, 1.0) for j, k in enumerate(gaze.GAZE_KEYS)}
        return shown, ramps

    def _blinks(self, readings: FrameReadings, cal: Calibration) -> dict[str, np.ndarray]:
        """Rig key -> ``(1,)`` blink floor of the frame (:mod:`core.solve.blinks`), against
        the closures of the frames before it, as the offline capture reads it."""
        if cal.rest_openness is None:
            return {}
        closure = blinks.lid_closure(readings.openness, cal.rest_openness)
        floor = blinks.blink_floor(closure, self.fps, self._closures)
        keep = blinks.window_frames(self.fps)
        self._closures = np.vstack([self._closures, closure])[-keep:]
        return gaze.weights_for_rig(blinks.named(floor), self.rig.key_names)

    def _inputs(
        self,
        readings: FrameReadings,
        cal: Calibration,
        direct: dict[str, np.ndarray],
        floor: dict[str, np.ndarray] | None = None,
    ) -> SolveInputs:
        feats = face_features(readings.landmarks, cal)
        codes = {h: self.encoder.encode(feats[h], h) for h in HALVES}
        rig = self.rig
        return SolveInputs(
            key_names=rig.key_names,
            halves=rig.halves,
            take_codes=codes,
            library_codes=rig.example_codes,
            library_weights=rig.example_weights,
            library_names=[],
            fps=self.fps,
            example_codes=rig.example_codes,
            example_weights=rig.example_weights,
            fit_offsets=fit_offsets(readings.landmarks, cal) if rig.fit_basis else None,
            fit_basis=rig.fit_basis,
            direct_names=list(direct),
            direct_weights=key_columns(direct),
            floor_names=list(floor or {}),
            floor_weights=key_columns(floor or {}),
            held_names=rig.held_names,
        )

    def _solve(self, readings: FrameReadings):
        """The frame's weights ``(m,)`` as shown (filtered) and before the filters, and its
        gaze ``(8,)`` before its filter (None without one); keeps the gaze as shown."""
        cal, keys = self.calibration, self.rig.key_names
        shown_gaze, raw_gaze = self._gaze(readings, cal)
        direct = gaze.weights_for_rig(shown_gaze, keys)
        inputs = self._inputs(readings, cal, direct, self._blinks(readings, cal))
        rest = cal.fit_zero if inputs.fit_basis is not None else None
        raw = blend_weights(inputs, self.neighbours, self.fit_share, rest_offsets=rest)
        smooth = self._weights_filter.step(raw[0]) if self.temporal_filter else raw[0]
        shown = inputs.with_direct(np.clip(smooth, 0.0, 1.0)[None])[0]
        raw_direct = gaze.weights_for_rig(raw_gaze, keys)  # in the columns' order:
        raw_direct = key_columns({k: raw_direct[k] for k in inputs.direct_names})
        unfiltered = replace(inputs, direct_weights=raw_direct)
        self._gaze_shown = _gaze_row(shown_gaze) if shown_gaze else None
        raw_row = _gaze_row(raw_gaze) if raw_gaze else None
        return shown, unfiltered.with_direct(np.clip(raw, 0.0, 1.0))[0], raw_row

    def _lost(self, time: float, found: bool) -> LiveFrame:
        """No usable face: hold the last pose, then ease it (and the head and eyes) to rest."""
        if self._lost_since is None:
            self._lost_since, self._lost_from = time, (self._shown.copy(), self._head.copy())
            self._gaze_lost_from = _copy(self._gaze_shown)
        gone = time - self._lost_since
        weights, head = self._lost_from
        if gone <= self.hold_s:
            state, left = HOLDING, 1.0
        elif gone < self.hold_s + self.ease_s:
            x = (gone - self.hold_s) / self.ease_s
            state, left = EASING, 1.0 - x * x * (3.0 - 2.0 * x)  # smoothstep down
        else:
            state, left = RESTING, 0.0
        self._shown = (weights * left).astype(np.float32)
        self._head = (head * left).astype(np.float32)
        if self._gaze_lost_from is not None:
            self._gaze_shown = (self._gaze_lost_from * left).astype(np.float32)
        return LiveFrame(
            time, self._shown.copy(), self._head.copy(), state, found,
            gaze=_copy(self._gaze_shown),
        )  # fmt: skip


def _gaze_row(weights: dict[str, np.ndarray]) -> np.ndarray:
    """The last frame of ``{name: (T,)}`` eyeLook weights as ``(8,)`` float32 in
    :data:`core.solve.gaze.GAZE_KEYS` order."""
    return np.array([weights[k][-1] for k in gaze.GAZE_KEYS], np.float32)


def _copy(row: np.ndarray | None) -> np.ndarray | None:
    return None if row is None else row.copy()


def lag_free_weights(
    shown: np.ndarray,
    raw: Sequence[np.ndarray | None],
    segments: np.ndarray,
    fps: float,
    key_names: list[str],
) -> np.ndarray:
    """A live run's weights ``(T, m)`` float32 filtered forward and back, as the offline
    capture filters a take (:func:`core.solve.dense.filter_weights` with each key's
    :func:`core.pipeline.solving.filter_settings`; the eyeLook keys' are the gaze
    filter's), from its frames' weights before the filters: ``raw``, a ``(m,)`` row a
    frame (:attr:`LiveFrame.raw`), None where no face was solved. Each run of solved
    frames of one ``segments (T,)`` value is filtered alone; the other frames, and runs
    too short to filter (fewer than 3 frames), keep ``shown (T, m)``, the weights as the
    live filter gave them."""
    shown = np.asarray(shown, np.float32)
    segments = np.asarray(segments)
    if shown.ndim != 2 or len(raw) != len(shown) or segments.shape != (len(shown),):
        raise PipelineError(
            f"{len(raw)} raw rows, shown {shown.shape} and segments {segments.shape} must "
            "be T rows, (T, m) and (T,)"
        )
    solved = np.array([row is not None for row in raw], bool)
    unsolved = np.full(shown.shape[1], np.nan)
    raw = np.array([unsolved if row is None else row for row in raw], np.float64)
    if raw.shape != shown.shape:
        raise PipelineError(f"raw rows of {raw.shape[1:]} keys, shown {shown.shape}")
    out = shown.copy()
    settings = filter_settings(list(key_names))
    # the runs: split wherever a frame is unsolved or the segment changes
    same = solved[1:] & solved[:-1] & (segments[1:] == segments[:-1])
    for run in np.split(np.arange(len(raw)), np.flatnonzero(~same) + 1):
        if len(run) >= 3 and solved[run[0]]:
            out[run] = np.clip(dense.filter_weights(raw[run], fps, *settings), 0.0, 1.0)
    return out


def eye_turns(
    index: np.ndarray,
    shown: Sequence[np.ndarray | None],
    raw: Sequence[np.ndarray | None],
    segments: np.ndarray,
    fps: float,
    span: tuple[int, int],
    lag_free: bool = True,
) -> np.ndarray | None:
    """A live run's eye turns ``(last - first + 1, 2, 2)`` degrees (right, left; yaw,
    pitch: :func:`core.solve.gaze.eye_euler`) for every source frame of ``span`` (first,
    last), from its frames' (source frames ``index (N,)``) gaze as shown and before the
    filter (:attr:`LiveFrame.gaze`, :attr:`LiveFrame.raw_gaze`), filtered forward and back
    as the weights are when ``lag_free`` (:func:`lag_free_weights`); frames without a gaze
    (the first calibration) look straight ahead. None when no frame had a gaze."""
    if all(row is None for row in shown):
        return None
    rest = np.zeros(len(gaze.GAZE_KEYS), np.float32)
    rows = np.array([rest if row is None else row for row in shown], np.float32)
    if lag_free:
        rows = lag_free_weights(rows, list(raw), segments, fps, list(gaze.GAZE_KEYS))
    return gaze.eye_euler_rows(on_every_frame(index, rows, *span))


def on_every_frame(index: np.ndarray, values: np.ndarray, first: int, last: int) -> np.ndarray:
    """Rows ``values (N, m)`` of the source frames ``index (N,)`` (increasing) as one row
    for every source frame ``first`` to ``last``: frames the solve dropped interpolated
    between their neighbours, frames beyond the ends holding the nearest -> ``(last -
    first + 1, m)`` float32."""
    index = np.asarray(index, np.float64)
    values = np.asarray(values, np.float64)
    if values.ndim != 2 or len(values) != len(index) or not len(index):
        raise PipelineError(f"{len(index)} frame indices for values of shape {values.shape}")
    rows = np.arange(int(first), int(last) + 1, dtype=np.float64)
    return np.stack(
        [np.interp(rows, index, values[:, j]) for j in range(values.shape[1])], 1
    ).astype(np.float32)
