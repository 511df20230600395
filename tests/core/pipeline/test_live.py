"""The live solve: the offline capture's steps frame by frame, with a causal filter; the
face lost; the stream's One-Euro filter and gaze hold."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.common.regions import HALVES, REGIONS
from fpc.core.expression import features as ft
from fpc.core.pipeline import calibration, live, solving
from fpc.core.solve import blinks, dense, gaze


def test_one_euro_stream_is_the_whole_take_filter_and_resets_to_a_value():
    x = np.cumsum(np.random.default_rng(0).normal(size=(40, 3)), 0)
    stream = dense.OneEuro(25.0)
    np.testing.assert_array_equal(np.array([stream.step(v) for v in x]), dense.one_euro(x, 25.0))
    stream.reset(np.zeros(3))  # from what was shown: the first new frame moves only part way
    y = stream.step(np.ones(3))
    assert (0 < y).all() and (y < 1).all()
    stream.reset()
    np.testing.assert_array_equal(stream.step(np.ones(3)), np.ones(3))


def test_gaze_stream_holds_its_last_frame_over_a_closed_eye():
    zero = np.zeros((2, 2))
    iris = np.array([[[0.02, 0.01], [0.02, 0.01]]])
    shut = np.array([[0.01, 0.01]])  # both lids closed: nothing fresh to read
    h, v = gaze.gaze_angles(
        iris, zero, shut, np.array([0.3, 0.3]), start=(np.array([0.05, 0.04]), np.array([0.1, 0.1]))
    )
    np.testing.assert_allclose(h[0], [0.045, 0.045])  # both eyes turn together
    np.testing.assert_allclose(v[0], [0.1, 0.1])
    h, v = gaze.gaze_angles(
        iris, zero, np.array([[0.3, 0.3]]), np.array([0.3, 0.3]), start=(h[0], v[0])
    )
    np.testing.assert_allclose(h[0], [0.02, 0.02])  # open again: read afresh


class _FlatEncoder:
    """Stands in for an EncoderBundle: the flat features themselves are the code."""

    def encode(self, features, half):
        return ft.flatten_features(features, REGIONS)


@pytest.fixture(scope="module")
def clip_mesh() -> np.ndarray:
    """Face-mesh points of the shipped clip's first 50 frames."""
    from synthetic_media import shipped_clip_frames

    from fpc.core.take import face_mesh

    if not face_mesh.available():
        pytest.skip("MediaPipe face mesh not available")
    with face_mesh.FaceMeshDetector(video_mode=True) as detector:
        faces = [detector.detect(f) for f in shipped_clip_frames(50)]
    assert all(f is not None for f in faces)
    return np.stack([f.points for f in faces]).astype(np.float32)


def _rig(mesh: np.ndarray, keys: int = 6) -> live.RigExamples:
    cal, readings = calibration.calibrate(mesh)
    dim = (
        _FlatEncoder()
        .encode(calibration.face_features(readings.landmarks, cal)["upper"], "upper")
        .shape[1]
    )
    rng = np.random.default_rng(1)
    codes = rng.normal(scale=0.05, size=(40, dim)).astype(np.float32)
    basis_dim = calibration.fit_offsets(readings.landmarks, cal)
    basis = {h: rng.normal(scale=0.02, size=(keys, o.shape[1])) for h, o in basis_dim.items()}
    halves = ["upper"] * (keys // 2) + ["lower"] * (keys - keys // 2)
    for h in HALVES:  # each half's keys move only its own points
        basis[h][[i for i, x in enumerate(halves) if x != h]] = 0.0
    weights = rng.uniform(0, 1, (40, keys)).astype(np.float32)
    return live.RigExamples(
        [f"key{i}" for i in range(keys)], halves, {h: codes for h in HALVES}, weights, basis
    )


def test_live_frames_are_the_offline_solve_through_a_causal_filter(clip_mesh):
    rig = _rig(clip_mesh)
    solver = live.LiveSolver(rig, _FlatEncoder(), 25.0, gaze_keys=False)
    got = [solver.step(m, i / 25.0) for i, m in enumerate(clip_mesh)]
    first = next(i for i, f in enumerate(got) if f.state == live.TRACKING)
    assert all(f.state == live.CALIBRATING for f in got[:first]) and first <= 26
    cal = solver.calibration
    # offline: the same calibration, every frame at once, then the filter over the take
    readings = calibration.read_frames(clip_mesh[first:], cal.reference)
    inputs = solver._inputs(readings, cal, {})
    raw = solving.blend_weights(inputs, rest_offsets=cal.fit_zero)
    offline = np.clip(dense.one_euro(raw, 25.0), 0, 1)
    online = np.array([f.weights for f in got[first:]])
    np.testing.assert_allclose(online, offline, atol=1e-5)
    np.testing.assert_allclose(got[-1].head_euler, readings.head_euler[-1], atol=1e-4)


def test_raw_frames_filtered_forward_and_back_are_the_offline_weights(clip_mesh):
    """Each tracked frame's weights before the filter, filtered forward and back over the
    run (a recording's keys): the offline solve of the same frames, with no lag."""
    rig = _rig(clip_mesh)
    solver = live.LiveSolver(rig, _FlatEncoder(), 25.0, gaze_keys=False)
    got = [solver.step(m, i / 25.0) for i, m in enumerate(clip_mesh)]
    first = next(i for i, f in enumerate(got) if f.state == live.TRACKING)
    assert all(f.raw is None for f in got[:first]) and got[first].raw is not None
    assert {f.segment for f in got[first:]} == {got[first].segment}
    cal = solver.calibration
    inputs = solver._inputs(calibration.read_frames(clip_mesh[first:], cal.reference), cal, {})
    raw = solving.blend_weights(inputs, rest_offsets=cal.fit_zero)
    np.testing.assert_allclose([f.raw for f in got[first:]], np.clip(raw, 0, 1), atol=1e-5)
    offline = np.clip(
        dense.filter_weights(raw, 25.0, *solving.filter_settings(rig.key_names)), 0, 1
    )
    shown = np.array([f.weights for f in got])
    segments = np.array([f.segment for f in got])
    recorded = live.lag_free_weights(shown, [f.raw for f in got], segments, 25.0, rig.key_names)
    np.testing.assert_allclose(recorded[first:], offline, atol=1e-5)
    np.testing.assert_array_equal(recorded[:first], shown[:first])  # calibrating: as shown
    assert np.abs(recorded[first:] - shown[first:]).max() > 1e-3  # not the causal filter's


def test_lag_free_weights_restart_at_each_segment_and_keep_short_runs():
    """Runs of one segment are filtered alone; unsolved frames and runs under 3 frames keep
    the weights as shown."""
    rng = np.random.default_rng(0)
    raw = rng.uniform(0, 1, (20, 2))
    shown = np.full((20, 2), 0.5, np.float32)
    segments = np.array([0] * 6 + [1] * 2 + [1] * 12)  # a calibration ended at frame 6
    rows = [None if t == 8 else raw[t] for t in range(20)]  # the face lost for frame 8
    out = live.lag_free_weights(shown, rows, segments, 25.0, ["jawOpen", "mouthSmile_L"])
    settings = solving.filter_settings(["jawOpen", "mouthSmile_L"])
    for a, b in ((0, 6), (9, 20)):
        want = np.clip(dense.filter_weights(raw[a:b], 25.0, *settings), 0, 1)
        np.testing.assert_allclose(out[a:b], want, atol=1e-6)
    np.testing.assert_array_equal(out[6:9], shown[6:9])  # two frames, then the lost one
    with pytest.raises(live.PipelineError, match=r"must be T rows, \(T, m\) and \(T,\)"):
        live.lag_free_weights(shown, rows[:5], segments, 25.0, ["a", "b"])


def test_live_holds_the_keys_the_rig_holds(clip_mesh):
    rig = _rig(clip_mesh)
    rig.key_names[4] = "cheekPuff_L"  # a lower-half key
    rig.held_names = ["cheekPuff_L"]
    solver = live.LiveSolver(rig, _FlatEncoder(), 25.0, gaze_keys=False)
    got = [solver.step(m, i / 25.0) for i, m in enumerate(clip_mesh)]
    tracked = np.array([f.weights for f in got if f.state == live.TRACKING])
    assert len(tracked) and not tracked[:, 4].any()
    assert tracked[:, 3].std() > 0 and tracked[:, 5].std() > 0  # its neighbours still move
    inputs = solver._inputs(
        calibration.read_frames(clip_mesh[:3], solver.calibration.reference), solver.calibration, {}
    )
    assert inputs.held_names == ["cheekPuff_L"]
    assert live.RigExamples.of_inputs(inputs).held_names == ["cheekPuff_L"]


def test_live_blinks_are_the_offline_floor(clip_mesh):
    """A 3-frame blink of the right eye put in: the live eyeBlink reaches the lid gap's
    floor (:mod:`core.solve.blinks`), frame by frame as the offline take reads it."""
    mesh = clip_mesh.copy()
    upper, lower = zip(*gaze._LID_PAIRS[gaze.RIGHT], strict=True)
    mesh[40:43, list(upper)] = mesh[40:43, list(lower)]  # the right lids meet
    rig = _rig(clip_mesh)
    rig.key_names[:2] = ["eyeBlink_R", "eyeBlink_L"]
    solver = live.LiveSolver(rig, _FlatEncoder(), 25.0, gaze_keys=False)
    got = [solver.step(m, i / 25.0) for i, m in enumerate(mesh)]
    first = next(i for i, f in enumerate(got) if f.state == live.TRACKING)
    assert first < 40
    cal = solver.calibration
    # offline: the whole take's floor (its calibration frames come first), then the rest
    whole = calibration.read_frames(mesh, cal.reference)
    floor = blinks.blink_weights(whole.openness, cal.rest_openness, 25.0)
    floor = {
        "eyeBlink_R": floor["eyeBlinkRight"][first:],
        "eyeBlink_L": floor["eyeBlinkLeft"][first:],
    }
    readings = calibration.read_frames(mesh[first:], cal.reference)
    inputs = solver._inputs(readings, cal, {}, floor)
    raw = solving.blend_weights(inputs, rest_offsets=cal.fit_zero)
    offline = inputs.with_direct(np.clip(dense.one_euro(raw, 25.0), 0, 1))
    online = np.array([f.weights for f in got[first:]])
    np.testing.assert_allclose(online, offline, atol=1e-5)
    # the shut eye's floor, by hand: its rise over the median of the 10 frames before
    closure = 1.0 - readings.openness[:, 0] / cal.rest_openness[0]
    t = 40 - first
    assert closure[t] == pytest.approx(1.0)
    rise = 1.0 - np.median(closure[t - 10 : t])
    want = np.clip((rise - blinks.FLOOR) / (blinks.DEPTH - blinks.FLOOR), 0, 1)
    assert floor["eyeBlink_R"][t] == pytest.approx(want, abs=1e-6) and want > 0.4
    assert (raw[t : t + 3, 0] >= floor["eyeBlink_R"][t : t + 3] - 1e-6).all()  # the frame's solve
    # the causal filter follows a fast blink most of the way (0.52 of 0.60 here)
    assert online[t : t + 3, 0].max() > 0.8 * floor["eyeBlink_R"][t : t + 3].max()


def test_live_gaze_is_the_offline_gaze_on_a_rig_without_eye_keys(clip_mesh):
    """Eyes turned by bones need the gaze whatever keys the rig has: each tracked frame
    carries the eight eyeLook weights before the filter (the offline capture's ramps) and
    as shown (their causal One-Euro filter)."""
    solver = live.LiveSolver(_rig(clip_mesh), _FlatEncoder(), 25.0)
    got = [solver.step(m, i / 25.0) for i, m in enumerate(clip_mesh)]
    first = next(i for i, f in enumerate(got) if f.state == live.TRACKING)
    assert all(f.gaze is None and f.raw_gaze is None for f in got[:first])
    cal = solver.calibration
    readings = calibration.read_frames(clip_mesh[first:], cal.reference)
    h, v = gaze.gaze_angles(readings.iris, cal.gaze_zero, readings.openness, cal.rest_openness)
    ramps = gaze.gaze_ramps(h, v)
    offline = np.stack([ramps[k] for k in gaze.GAZE_KEYS], 1)
    raw = np.array([f.raw_gaze for f in got[first:]])
    assert raw.shape == (len(offline), 8) and offline.max() > 0.05  # the actor looks about
    np.testing.assert_allclose(raw, offline, atol=1e-5)
    shown = np.array([f.gaze for f in got[first:]])
    np.testing.assert_allclose(shown, np.clip(dense.one_euro(offline, 25.0), 0, 1), atol=1e-5)


def test_eye_turns_of_a_live_run_fill_the_dropped_frames_and_read_the_calibration_as_ahead():
    out_left = np.zeros(8, np.float32)
    out_left[gaze.GAZE_KEYS.index("eyeLookOutLeft")] = 1.0  # the left eye turns to its left
    down_right = np.zeros(8, np.float32)
    down_right[gaze.GAZE_KEYS.index("eyeLookDownRight")] = 0.5
    shown = [None, out_left, down_right]  # the first frame calibrating: no gaze yet
    turns = live.eye_turns(np.array([0, 1, 3]), shown, [None] * 3, np.zeros(3), 25.0, (0, 3),
                           lag_free=False)  # fmt: skip
    assert turns.shape == (4, 2, 2)
    np.testing.assert_allclose(turns[0], 0.0)
    np.testing.assert_allclose(turns[1], [[0.0, 0.0], [gaze.EYE_YAW_DEG, 0.0]], atol=1e-5)
    np.testing.assert_allclose(turns[3], [[0.0, gaze.EYE_PITCH_DEG / 2], [0.0, 0.0]], atol=1e-5)
    np.testing.assert_allclose(turns[2], (turns[1] + turns[3]) / 2, atol=1e-5)  # dropped
    assert live.eye_turns(np.arange(2), [None, None], [None] * 2, np.zeros(2), 25.0, (0, 1)) is None
    with pytest.raises(gaze.GazeError, match="expected"):
        gaze.eye_euler_rows(np.zeros((3, 4)))


def test_a_lost_face_holds_then_eases_to_rest(clip_mesh):
    solver = live.LiveSolver(_rig(clip_mesh), _FlatEncoder(), 25.0, hold_s=0.2, ease_s=0.4)
    for i, m in enumerate(clip_mesh[:40]):
        last = solver.step(m, i / 25.0)
    assert last.state == live.TRACKING and last.weights.max() > 0
    t0 = 40 / 25.0
    held = solver.step(None, t0)
    assert held.state == live.HOLDING and not held.found
    np.testing.assert_allclose(held.weights, last.weights)
    assert solver.step(None, t0 + 0.2).state == live.HOLDING
    easing = solver.step(None, t0 + 0.4)  # halfway through the ease: smoothstep 1/2
    assert easing.state == live.EASING
    np.testing.assert_allclose(easing.weights, last.weights * 0.5, atol=1e-6)
    np.testing.assert_allclose(easing.head_euler, last.head_euler * 0.5, atol=1e-5)
    np.testing.assert_allclose(easing.gaze, last.gaze * 0.5, atol=1e-6)  # the eyes too
    rest = solver.step(None, t0 + 0.7)
    assert rest.state == live.RESTING and not rest.weights.any() and not rest.head_euler.any()
    back = solver.step(clip_mesh[40], t0 + 0.74)  # the face is back: from rest, no jump
    assert back.state == live.TRACKING and back.weights.max() < last.weights.max() + 1e-6
    moved = back.raw_gaze > 0.05
    assert moved.any() and (back.gaze[moved] < 0.8 * back.raw_gaze[moved]).all()  # the eyes too


def test_calibrate_again_keeps_solving_with_the_old_one(clip_mesh):
    solver = live.LiveSolver(_rig(clip_mesh), _FlatEncoder(), 25.0, calibration_s=0.4)
    for i, m in enumerate(clip_mesh[:30]):
        solver.step(m, i / 25.0)
    old = solver.calibration
    solver.calibrate()
    frame = solver.step(clip_mesh[30], 30 / 25.0)
    assert frame.state == live.CALIBRATING and solver.calibration is old
    for i in range(31, 40):  # 10 frames in all: 0.4 s worth at 25 fps
        solver.step(clip_mesh[i], i / 25.0)
    assert solver.calibration is old and solver.calibrating
    solver.step(clip_mesh[40], 40 / 25.0)  # the frame after them calibrates
    assert solver.calibration is not old and not solver.calibrating


def test_the_calibration_counts_frames_as_the_offline_window_does(clip_mesh):
    """A real-time second holds 29-31 frames; the window is always fps * calibration_s,
    as the offline capture's ``calibration_s`` is, so both choose their neutral among
    the same frames."""
    solver = live.LiveSolver(_rig(clip_mesh), _FlatEncoder(), 25.0)
    times = np.arange(40) * 0.038  # frames come a little fast: 27 in the first second
    states = [solver.step(m, t).state for m, t in zip(clip_mesh[:40], times, strict=True)]
    assert states[:25] == [live.CALIBRATING] * 25 and states[25] == live.TRACKING
    assert calibration.window_frames(1.0, 25.0) == 25 and calibration.window_frames(0.01, 25) == 3


def test_the_filters_run_at_the_rate_the_camera_delivered_during_the_calibration(clip_mesh):
    """A camera that claims 30 fps and delivers 15 (dim light): from the calibration on,
    the filters count frames at 15 fps, as the recording is written; one at its claimed
    rate keeps it exactly."""
    for every_s, expected in ((1 / 15, 15.0), (1 / 30.4, 30.0)):
        solver = live.LiveSolver(_rig(clip_mesh), _FlatEncoder(), 30.0)
        for i, mesh in enumerate(clip_mesh[:35]):
            solver.step(mesh, 100.0 + i * every_s)
        assert solver.claimed_fps == 30.0 and solver.fps == pytest.approx(expected)
        assert solver._weights_filter.fps == solver.fps == solver._gaze_filter.fps


def test_a_calibration_from_another_source_needs_its_fit_zero(clip_mesh):
    solver = live.LiveSolver(_rig(clip_mesh), _FlatEncoder(), 25.0)
    cal, _ = calibration.calibrate(clip_mesh)
    with pytest.raises(Exception, match="fit's zero"):
        solver.use_calibration(cal)
    with pytest.raises(Exception, match="frame rate must be positive"):
        live.LiveSolver(_rig(clip_mesh), _FlatEncoder(), 0.0)


def test_the_offline_calibration_window_is_the_live_calibration(clip_mesh):
    solver = live.LiveSolver(_rig(clip_mesh), _FlatEncoder(), 25.0)
    for i, m in enumerate(clip_mesh[:26]):
        solver.step(m, i / 25.0)
    online = solver.calibration
    offline, readings = calibration.calibrate(clip_mesh, frames=25)  # the first second
    np.testing.assert_array_equal(online.reference, offline.reference)
    for h in HALVES:
        np.testing.assert_array_equal(online.rest_landmarks[h], offline.rest_landmarks[h])
    np.testing.assert_array_equal(online.crop_box, offline.crop_box)
    assert readings.landmarks.shape == (50, 68, 2)  # all frames, read against the window's head
    with pytest.raises(Exception, match="not both"):
        calibration.calibrate(clip_mesh, rest_frame=3, frames=25)


def test_on_every_frame_fills_the_frames_the_solve_dropped_and_holds_the_ends():
    index = np.array([1, 3, 4])
    values = np.array([[0.0, 10.0], [0.2, 30.0], [0.3, 40.0]])
    out = live.on_every_frame(index, values, 0, 6)
    assert out.dtype == np.float32 and out.shape == (7, 2)
    np.testing.assert_allclose(out[:, 0], [0.0, 0.0, 0.1, 0.2, 0.3, 0.3, 0.3], atol=1e-7)
    np.testing.assert_allclose(out[:, 1], [10, 10, 20, 30, 40, 40, 40])
    with pytest.raises(live.PipelineError, match=r"3 frame indices for values of shape \(2, 2\)"):
        live.on_every_frame(index, values[:2], 0, 6)
