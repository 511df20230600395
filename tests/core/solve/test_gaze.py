"""Unit tests of gaze.py on synthetic eyes (no renders, no videos)."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.solve import gaze

# Subject's right eye is image left (x < 0), left eye image right; y down.
EYES = {  # (outer corner, inner corner, iris, upper lids, lower lids, centre x)
    gaze.RIGHT: (33, 133, 468, (159, 158, 160), (145, 153, 144), -30.0),
    gaze.LEFT: (263, 362, 473, (386, 385, 387), (374, 380, 373), 30.0),
}
WIDTH = 20.0  # eye width, pixels
LID_GAP = 6.0


def synthetic(h: np.ndarray, v: np.ndarray, open_frac: np.ndarray | None = None) -> np.ndarray:
    """``(T, 478, 3)`` points: both irises at offset (h, v) eye widths (h + towards the
    subject's left, v + up), lids ``open_frac`` of the rest gap apart."""
    h, v = np.broadcast_arrays(np.asarray(h, float), np.asarray(v, float))
    n = len(h)
    frac = np.ones(n) if open_frac is None else np.asarray(open_frac, float)
    pts = np.zeros((n, gaze.N_POINTS, 3))
    for outer, inner, iris, uppers, lowers, cx in EYES.values():
        sign = -1.0 if cx < 0 else 1.0  # outer corner is away from the nose
        pts[:, outer, 0] = cx + sign * WIDTH / 2
        pts[:, inner, 0] = cx - sign * WIDTH / 2
        pts[:, iris, 0] = cx + h * WIDTH
        pts[:, iris, 1] = -v * WIDTH  # image y is down
        for u, lo in zip(uppers, lowers, strict=True):
            pts[:, u, :2] = np.stack([np.full(n, cx), -frac * LID_GAP / 2], axis=1)
            pts[:, lo, :2] = np.stack([np.full(n, cx), frac * LID_GAP / 2], axis=1)
    return pts


def test_offsets_zero_at_eye_middle() -> None:
    off = gaze.iris_offsets(synthetic(np.zeros(3), np.zeros(3)))
    np.testing.assert_allclose(off, 0.0, atol=1e-12)


def test_offsets_sign_conventions_and_units() -> None:
    off = gaze.iris_offsets(synthetic(np.array([0.2, -0.1, 0.0]), np.array([0.0, 0.0, 0.15])))
    np.testing.assert_allclose(off[0], [[0.2, 0.0], [0.2, 0.0]], atol=1e-12)
    np.testing.assert_allclose(off[1], [[-0.1, 0.0], [-0.1, 0.0]], atol=1e-12)
    np.testing.assert_allclose(off[2], [[0.0, 0.15], [0.0, 0.15]], atol=1e-12)


def test_offsets_follow_a_tilted_eye_axis() -> None:
    pts = synthetic(np.array([0.2]), np.array([0.1]))
    a = np.radians(30)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    pts[..., :2] = pts[..., :2] @ rot.T
    np.testing.assert_allclose(gaze.iris_offsets(pts)[0], [[0.2, 0.1], [0.2, 0.1]], atol=1e-12)


def test_reference_corners() -> None:
    pts = synthetic(np.array([0.2, 0.0]), np.array([0.0, 0.0]))
    jittered = pts.copy()
    jittered[0, [33, 133]] += 3.0  # the frame's own corners dragged along
    off = gaze.iris_offsets(jittered, reference=pts[1])
    np.testing.assert_allclose(off[0, 0], [0.2, 0.0], atol=1e-12)


def test_reference_offsets_follow_the_mesh_tilting_around_the_eye() -> None:
    """A face mesh that tilts with an expression moves the iris and the eye's canthus
    points together: no glance. The iris moving alone is one; the canthus points moving
    sideways leave the horizontal gaze as it was."""
    rest = synthetic(np.zeros(1), np.zeros(1))[0]
    pts = synthetic(np.array([0.1, 0.1, 0.1]), np.array([0.0, 0.05, 0.0]))
    right, left = (130, 243, 244, 226, 112), (359, 463, 464, 446, 341)
    for eye, iris in ((right, 468), (left, 473)):
        pts[0, [*eye, iris], 1] -= 0.05 * WIDTH  # frame 0: the whole eye region up
        pts[2, list(eye), 0] += 0.05 * WIDTH  # frame 2: the canthus points sideways
    off = gaze.iris_offsets(pts, reference=rest)
    np.testing.assert_allclose(off[0], [[0.1, 0.0], [0.1, 0.0]], atol=1e-12)
    np.testing.assert_allclose(off[1], [[0.1, 0.05], [0.1, 0.05]], atol=1e-12)
    np.testing.assert_allclose(off[2], [[0.1, 0.0], [0.1, 0.0]], atol=1e-12)
    # without a reference the frame's own corners measure, as before
    np.testing.assert_allclose(gaze.iris_offsets(pts)[0], [[0.1, 0.05], [0.1, 0.05]], atol=1e-12)


def test_in_out_up_down_keys() -> None:
    h = np.array([0.0, 0.1, -0.1, 0.0, 0.0])
    v = np.array([0.0, 0.0, 0.0, 0.06, -0.04])
    w = gaze.gaze_weights(gaze.iris_offsets(synthetic(h, v)), rest_frame=0)
    assert set(w) == set(gaze.GAZE_KEYS)
    # Looking to the subject's left: the right eye looks in (to the nose), the left out.
    assert w["eyeLookInRight"][1] > 0.5 and w["eyeLookOutLeft"][1] > 0.5
    assert w["eyeLookOutRight"][1] == 0 and w["eyeLookInLeft"][1] == 0
    assert w["eyeLookOutRight"][2] > 0.5 and w["eyeLookInLeft"][2] > 0.5
    assert w["eyeLookUpLeft"][3] > 0.5 and w["eyeLookUpRight"][3] > 0.5
    assert w["eyeLookDownLeft"][4] > 0.5 and w["eyeLookDownRight"][4] > 0.5
    assert w["eyeLookUpLeft"][4] == 0 and w["eyeLookDownLeft"][3] == 0
    expected = (0.1 - gaze.DEAD_ZONE) / gaze.GAIN_HORIZONTAL
    assert w["eyeLookInRight"][1] == pytest.approx(min(expected, 1.0))


def test_weights_zero_at_rest_and_clamped() -> None:
    rng = np.random.default_rng(0)
    h, v = rng.uniform(-0.6, 0.6, (2, 50))
    h += 0.05  # the rest frame is not at the eye middle
    v += 0.02
    w = gaze.gaze_weights(gaze.iris_offsets(synthetic(h, v)), rest_frame=7)
    for name, values in w.items():
        assert values.shape == (50,)
        assert values[7] == 0.0, name
        assert values.min() >= 0.0 and values.max() <= 1.0
        assert np.any(values == 1.0), name  # the large offsets saturate


def test_gain_sets_weight_one() -> None:
    off = gaze.iris_offsets(synthetic(np.array([0.0, 0.3]), np.zeros(2)))
    w = gaze.gaze_weights(off, rest_frame=0, gain_horizontal=0.3, dead_zone=0.0)
    assert w["eyeLookOutLeft"][1] == pytest.approx(1.0)
    w = gaze.gaze_weights(off, rest_frame=0, gain_horizontal=0.6, dead_zone=0.0)
    assert w["eyeLookOutLeft"][1] == pytest.approx(0.5)
    # past the dead zone the key ramps from 0: (0.3 - 0.1) / 0.4 = 0.5
    w = gaze.gaze_weights(off, rest_frame=0, gain_horizontal=0.4, dead_zone=0.1)
    assert w["eyeLookOutLeft"][1] == pytest.approx(0.5)


def test_offsets_inside_the_dead_zone_read_as_straight_ahead() -> None:
    noise = np.random.default_rng(3).uniform(-0.0045, 0.0045, (40, 2, 2))
    w = gaze.gaze_weights(noise, rest_frame=0, straight_ahead=np.zeros((2, 2)))
    assert all(np.all(v == 0.0) for v in w.values())  # detector noise: no eye darts
    w = gaze.gaze_weights(noise, rest_frame=0, straight_ahead=np.zeros((2, 2)), dead_zone=0)
    assert any(np.any(v > 0.02) for v in w.values())


def test_blink_holds_last_open_gaze() -> None:
    h = np.array([0.0, 0.1, 0.1, 0.0, 0.0, 0.0, -0.1])
    v = np.array([0.0, 0.0, 0.0, -0.2, -0.2, 0.0, 0.0])  # a covered iris reads as down
    frac = np.array([1.0, 1.0, 0.9, 0.2, 0.1, 0.95, 1.0])
    pts = synthetic(h, v, frac)
    off = gaze.iris_offsets(pts)
    w = gaze.gaze_weights(off, rest_frame=0, openness=gaze.eye_openness(pts))
    np.testing.assert_allclose(w["eyeLookOutLeft"][2:5], w["eyeLookOutLeft"][2])
    assert w["eyeLookOutLeft"][3] > 0.5  # held, not the iris under the lid
    assert np.all(w["eyeLookDownLeft"][3:5] == 0.0)
    assert w["eyeLookInLeft"][6] > 0.5  # open again: follows the iris
    unheld = gaze.gaze_weights(off, rest_frame=0)
    assert unheld["eyeLookDownLeft"][3] > 0.5


def test_blink_at_start_and_missing_frames() -> None:
    h = np.array([0.0, 0.1, 0.1, 0.1])
    frac = np.array([1.0, 0.1, 1.0, 1.0])
    pts = synthetic(h, np.zeros(4), frac)
    pts[3] = np.nan  # no face found
    off = gaze.iris_offsets(pts)
    assert np.isnan(off[3]).all()
    w = gaze.gaze_weights(off, rest_frame=2, openness=gaze.eye_openness(pts))
    for values in w.values():
        assert np.isfinite(values).all()
    # Frame 1 blinks: held at... the first open value before it (frame 0).
    assert w["eyeLookInLeft"][1] == w["eyeLookInLeft"][0] > 0.5
    assert w["eyeLookOutLeft"][3] == w["eyeLookOutLeft"][2] == 0.0
    # A take that starts closed takes its first open value.
    w2 = gaze.gaze_weights(off[1:], rest_frame=1, openness=gaze.eye_openness(pts[1:]))
    assert w2["eyeLookOutLeft"][0] == w2["eyeLookOutLeft"][1]


def test_conjugate_vertical_averages_eyes() -> None:
    off = np.zeros((2, 2, 2))
    off[1, gaze.RIGHT, 1] = 0.02
    off[1, gaze.LEFT, 1] = 0.06
    w = gaze.gaze_weights(off, rest_frame=0, gain_up=0.08, dead_zone=0.0)
    assert w["eyeLookUpRight"][1] == pytest.approx(0.5) == w["eyeLookUpLeft"][1]
    w = gaze.gaze_weights(off, rest_frame=0, gain_up=0.08, conjugate_vertical=False, dead_zone=0.0)
    assert w["eyeLookUpRight"][1] == pytest.approx(0.25)
    assert w["eyeLookUpLeft"][1] == pytest.approx(0.75)


def test_conjugate_horizontal_averages_the_open_eyes() -> None:
    off = np.zeros((3, 2, 2))
    off[1:, gaze.RIGHT, 0] = 0.07  # both look towards the subject's left, one eye more
    off[1:, gaze.LEFT, 0] = 0.21
    openness = np.full((3, 2), 0.3)
    openness[2, gaze.LEFT] = 0.01  # the left eye shuts: the right one is read alone
    w = gaze.gaze_weights(off, 0, gain_horizontal=0.28, openness=openness, dead_zone=0.0)
    assert w["eyeLookInRight"][1] == pytest.approx(0.5) == w["eyeLookOutLeft"][1]
    assert w["eyeLookInRight"][2] == pytest.approx(0.25) == w["eyeLookOutLeft"][2]
    w = gaze.gaze_weights(off, 0, gain_horizontal=0.28, dead_zone=0.0, conjugate_horizontal=False)
    assert w["eyeLookInRight"][1] == pytest.approx(0.25)
    assert w["eyeLookOutLeft"][1] == pytest.approx(0.75)


def test_name_mapping_for_rig_styles() -> None:
    arkit = list(gaze.GAZE_KEYS)
    assert gaze.match_key_names(arkit, arkit) == {k: k for k in arkit}
    underscore = [k.replace("Left", "_L").replace("Right", "_R") for k in arkit]
    m = gaze.match_key_names(arkit, ["jawOpen", *underscore])
    assert m["eyeLookInLeft"] == "eyeLookIn_L" and m["eyeLookDownRight"] == "eyeLookDown_R"
    assert len(m) == 8
    for style in ("eyeLookIn.L", "eyeLookInL", "L_eyeLookIn", "eyeLookIn_left", "EyeLookIn_L"):
        assert gaze.match_key_names(["eyeLookInLeft"], [style]) == {"eyeLookInLeft": style}
    assert gaze.match_key_names(["eyeLookInLeft"], ["eyeLookIn_R"]) == {}
    swapped = gaze.match_key_names(["eyeLookInLeft"], ["eyeLookIn_R"], swap_sides=True)
    assert swapped == {"eyeLookInLeft": "eyeLookIn_R"}
    assert gaze.split_side("mouthClose") == ("mouthclose", None)


def test_weights_for_rig() -> None:
    w = {k: np.full(3, 0.5) for k in gaze.GAZE_KEYS}
    rig = [k.replace("Left", "_L").replace("Right", "_R") for k in gaze.GAZE_KEYS][:6]
    out = gaze.weights_for_rig(w, rig)
    assert sorted(out) == sorted(rig)
    with pytest.raises(gaze.GazeError, match="no shape key"):
        gaze.weights_for_rig(w, rig, strict=True)


def test_typed_errors() -> None:
    with pytest.raises(gaze.GazeError, match="refine_landmarks"):
        gaze.iris_offsets(np.zeros((2, 468, 3)))
    off = gaze.iris_offsets(synthetic(np.zeros(2), np.zeros(2)))
    with pytest.raises(gaze.GazeError, match="rest_frame"):
        gaze.gaze_weights(off, rest_frame=5)
    with pytest.raises(gaze.GazeError, match="gain_up"):
        gaze.gaze_weights(off, gain_up=0.0)
    with pytest.raises(gaze.GazeError, match="offsets must be"):
        gaze.gaze_weights(off[:, 0])
    bad = off.copy()
    bad[0] = np.nan
    with pytest.raises(gaze.GazeError, match="rest frame 0"):
        gaze.gaze_weights(bad, rest_frame=0)
    with pytest.raises(gaze.GazeError, match="openness"):
        gaze.gaze_weights(off, openness=np.ones((3, 2)))


def test_eye_euler_turns_each_eye_by_the_weights_at_the_sample_heads_angles():
    weights = {
        "eyeLookOutLeft": np.array([0.0, 1.0, 0.0]),  # both look to the subject's left
        "eyeLookInRight": np.array([0.0, 1.0, 0.0]),
        "eyeLookInLeft": np.array([0.5, 0.0, 0.0]),  # both to their right, half way
        "eyeLookOutRight": np.array([0.5, 0.0, 0.0]),
        "eyeLookDownLeft": np.array([0.0, 0.0, 1.0]),
        "eyeLookUpRight": np.array([0.0, 0.0, 0.25]),
    }
    e = gaze.eye_euler(weights)
    assert e.shape == (3, 2, 2)
    yaw, pitch = np.degrees(0.5), np.degrees(0.38)  # the sample head's eyeLook turns at 1
    np.testing.assert_allclose(e[0, :, 0], [-0.5 * yaw, -0.5 * yaw])  # yaw + : their left
    np.testing.assert_allclose(e[1, :, 0], [yaw, yaw])
    np.testing.assert_allclose(e[2, gaze.LEFT], [0.0, pitch])  # pitch + : down
    np.testing.assert_allclose(e[2, gaze.RIGHT], [0.0, -0.25 * pitch])
    assert gaze.eye_euler({}).shape == (0, 2, 2)
