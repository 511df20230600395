"""bench/groundtruth_scores.py and bench/performance.py on hand-computed values (no bpy,
no shared data)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import groundtruth_scores as gs  # noqa: E402
import performance as pf  # noqa: E402


def test_split_side_and_matching():
    assert gs.split_side("eyeBlink_L") == ("eyeblink", "L")
    assert gs.split_side("eyeBlinkLeft") == ("eyeblink", "L")
    assert gs.split_side("mouthRollLower") == ("mouthrolllower", None)
    assert gs.split_side("mouthLeft") == ("mouthleft", None)  # a direction, not a side
    assert gs.split_side("jawRight") == ("jawright", None)
    truth = ["eyeBlink_L", "eyeBlink_R", "jawOpen", "mouthLeft", "cheekPuff_L"]
    target = ["eyeBlinkLeft", "eyeBlinkRight", "jawOpen", "mouthLeft", "cheekPuff"]
    assert gs.match_names(truth, target) == {
        "eyeBlink_L": "eyeBlinkLeft",
        "eyeBlink_R": "eyeBlinkRight",
        "jawOpen": "jawOpen",
        "mouthLeft": "mouthLeft",
    }


def test_groups():
    assert gs.group_of("browInnerUp_L") == "brows"
    assert gs.group_of("eyeSquintRight") == "lids"
    assert gs.group_of("eyeLookIn_L") == "gaze"
    assert gs.group_of("noseSneer_R") == "cheeks/nose"
    assert gs.group_of("cheekPuff") == "cheeks/nose"
    assert gs.group_of("jawLeft") == "jaw"
    assert gs.group_of("mouthLeft") == "lips"
    assert gs.group_of("tongueOut") is None


def test_pearson_and_jitter():
    assert gs.pearson([0, 1, 2], [0, 2, 4]) == pytest.approx(1.0)
    assert gs.pearson([0, 1, 2], [2, 1, 0]) == pytest.approx(-1.0)
    assert math.isnan(gs.pearson([1, 1, 1], [0, 1, 2]))
    # second difference of [0, 1, 0, 1] is [-2, 2]: RMS 2; a break at 2 leaves pieces of
    # two frames, which have none
    w = np.array([[0.0], [1.0], [0.0], [1.0]])
    assert gs.jitter(w) == pytest.approx(2.0)
    assert math.isnan(gs.jitter(w, breaks=[2]))
    w2 = np.array([[0.0], [1.0], [0.0], [0.0], [0.0], [3.0]])  # pieces [0,1,0] and [0,0,3]
    assert gs.jitter(w2, breaks=[3]) == pytest.approx(math.sqrt((4 + 9) / 2))


def test_head_pose_errors_remove_the_median_offset():
    truth = np.array([[0.0, 0, 0], [10, 0, 0], [20, 0, 0], [30, 0, 0]])
    solved = truth + [5.0, -1.0, 0.0]
    solved[3, 0] += 2.0  # one frame off by 2 degrees
    e = gs.head_pose_errors(truth, solved)
    # yaw diffs 5, 5, 5, 7: median 5 -> errors 0, 0, 0, 2 -> mean 0.5
    assert e["head_offset_yaw"] == pytest.approx(5.0)
    assert e["head_mae_yaw"] == pytest.approx(0.5)
    assert e["head_offset_pitch"] == pytest.approx(-1.0)
    assert e["head_mae_pitch"] == pytest.approx(0.0)
    assert e["head_mae_roll"] == pytest.approx(0.0)


def test_score_by_hand():
    names = ["jawOpen", "eyeBlink_L", "mouthSmile_L"]
    truth = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    solved = np.array([[0.1, 0.0, 0.0], [0.6, 0.2, 0.0], [0.9, 0.0, 0.0], [0.5, 0.0, 0.0]])
    sc = gs.score(truth, solved, names)
    assert sc["moving_keys"] == 1  # only jawOpen moves
    jaw = sc["per_key"]["jawOpen"]
    assert jaw["mae"] == pytest.approx((0.1 + 0.1 + 0.1 + 0.0) / 4)
    assert jaw["r"] == pytest.approx(np.corrcoef(truth[:, 0], solved[:, 0])[0, 1])
    assert math.isnan(sc["per_key"]["eyeBlink_L"]["r"])
    assert sc["median_r"] == pytest.approx(jaw["r"])
    assert sc["groups"]["jaw"]["median_r"] == pytest.approx(jaw["r"])
    assert math.isnan(sc["groups"]["lids"]["median_r"])  # nothing moves there
    assert sc["min_group_r"] == pytest.approx(jaw["r"])
    # all keys and frames: errors 0.1 0.1 0.1 (jaw) + 0.2 (blink) over 12 entries
    assert sc["mae"] == pytest.approx(0.5 / 12)
    assert sc["neutral_mae"] == pytest.approx(2.0 / 12)
    assert sc["mae_ratio"] == pytest.approx(0.25)
    # truth at 0: jaw frame 0 (solved 0.1) and all 8 blink/smile entries (0.2 in total)
    assert sc["zero_entries"] == pytest.approx(9 / 12)
    assert sc["false_activation"] == pytest.approx(0.3 / 9)


def test_a_moving_key_solved_constant_counts_as_r_0():
    truth = np.array([[0.0], [1.0], [0.0], [1.0]])
    sc = gs.score(truth, np.full((4, 1), 0.3), ["cheekSquint_L"])
    assert sc["per_key"]["cheekSquint_L"]["r"] == 0.0
    assert sc["median_r"] == 0.0 and sc["groups"]["cheeks/nose"]["median_r"] == 0.0


def test_bars():
    report = {"median_r": 0.9, "min_group_r": 0.6, "mae_ratio": 0.3, "false_activation": 0.01,
              "head_mae_yaw": 1.0, "head_mae_pitch": 2.5, "head_mae_roll": float("nan")}  # fmt: skip
    result = {b["field"]: b["pass"] for b in gs.bars(report)}
    assert result == {"median_r": True, "min_group_r": False, "mae_ratio": True,
                      "false_activation": True, "head_mae_yaw": True, "head_mae_pitch": False,
                      "head_mae_roll": False}  # fmt: skip


def test_score_refuses_mismatched_shapes():
    with pytest.raises(ValueError):
        gs.score(np.zeros((3, 2)), np.zeros((4, 2)), ["a", "b"])


# ---------------------------------------------------------------------------------------
# performance.py


def test_curves():
    np.testing.assert_allclose(pf.triangle(5), [0, 0.5, 1, 0.5, 0])
    np.testing.assert_allclose(pf.plateau(8, ramp=3), [0, 1 / 3, 2 / 3, 1, 1, 2 / 3, 1 / 3, 0])
    np.testing.assert_allclose(pf.dead_zone(np.array([0.01, 0.02, 0.51, 1.0])), [0, 0, 0.5, 1])
    head = pf.head_curve("pitch", 5)  # sin at 0, pi/2, pi, 3pi/2, 2pi
    np.testing.assert_allclose(head[:, 1], [0, 20, 0, -20, 0], atol=1e-9)
    assert not head[:, [0, 2]].any()


def test_resample_and_busiest_window():
    x = np.arange(31, dtype=np.float64)[:, None]  # 30 fps: value = frame
    y = pf.resample(x, 30.0, 25.0)
    assert len(y) == 26  # 0 .. 1 s
    np.testing.assert_allclose(y[:, 0], np.arange(26) * 30 / 25)
    w = np.zeros((40, 2))
    w[20:28, 1] = [0, 1, 0, 1, 0, 1, 0, 1]
    assert pf.busiest_window(w, 8, step=1) == 20


def test_build_performance_layout():
    names = ["jawOpen", "eyeBlink_L", "eyeBlink_R", "eyeLookUp_L", "eyeLookUp_R", "mouthSmile_L"]
    rng = np.random.default_rng(0)
    src = pf.Source("clip", names[::-1], rng.random((100, len(names))) * 0.5, 30.0,
                    rng.normal(0, 5, (100, 3)))  # fmt: skip
    plan = pf.Plan(replay_frames=20, head_axes=("yaw",), head_frames=12,
                   gaze_directions=("up",), gaze_frames=8, blinks=1, sweep_frames=5)  # fmt: skip
    perf = pf.build_performance(names, [src], plan, seed=0)
    labels = [s[0] for s in perf.segments]
    swept = [k for k in names if not k.startswith("eyeLook")]
    assert labels == ["replay:clip", "head:yaw", "gaze:up", "blinks"] + [
        f"sweep:{k}" for k in swept
    ]
    assert len(perf) == 20 + 12 + 8 + (3 + 6 + 6) + 5 * len(swept)
    assert perf.weights.min() >= 0 and perf.weights.max() <= 1
    # the sweep of jawOpen moves jawOpen alone
    (a, b) = next((a, b) for lab, a, b in perf.segments if lab == "sweep:jawOpen")
    np.testing.assert_allclose(perf.weights[a:b, 0], [0, 0.5, 1, 0.5, 0])
    assert not np.delete(perf.weights[a:b], 0, axis=1).any()
    # gaze up moves both eyeLookUp keys, nothing else, and the head is still
    (a, b) = next((a, b) for lab, a, b in perf.segments if lab == "gaze:up")
    assert perf.weights[a:b, 3].max() == pytest.approx(pf.GAZE_PEAK)
    assert np.array_equal(perf.weights[a:b, 3], perf.weights[a:b, 4])
    assert not perf.euler[a:b].any()
    # replay: the source's head, relative to its median and within the limits
    assert np.all(np.abs(perf.euler[:20]) <= np.array(pf.HEAD_LIMITS))
    assert perf.labels()[0] == "replay" and perf.labels()[-1] == "sweep"


def test_performance_save_load(tmp_path):
    perf = pf.Performance(["a", "b"], np.eye(2, dtype=np.float32), np.ones((2, 3)),
                          [("sweep:a", 0, 1), ("sweep:b", 1, 2)])  # fmt: skip
    perf.save(tmp_path / "p.npz")
    back = pf.Performance.load(tmp_path / "p.npz")
    assert back.same_as(perf) and back.segments == perf.segments
    other = pf.Performance(["a", "b"], np.zeros((2, 2), np.float32), np.ones((2, 3)))
    assert not back.same_as(other)


def test_split_sweeps_cover_every_key_once():
    keys = [f"k{i}" for i in range(10)]
    parts = [pf.split_sweeps(keys, 3, i) for i in range(3)]
    assert sorted(sum(parts, [])) == sorted(keys)


def test_linear_read_recovers_a_linear_map_and_leaves_each_group_out():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(300, 6))
    mix = rng.normal(size=(6, 2))
    truth = 0.5 + 0.02 * x @ mix  # inside [0, 1]: the read clips
    groups = np.repeat(["a", "b", "c"], 100)
    read = gs.linear_read(x, truth, groups, ridge=1e-9)
    assert read.shape == truth.shape
    assert np.abs(read - truth).max() < 1e-3  # the map holds for every actor
    # a group whose truth no other group shares is not learned: it is left out
    shifted = truth.copy()
    shifted[groups == "c"] = 0.9
    read = gs.linear_read(x, shifted, groups, ridge=1e-9)
    c = groups == "c"
    assert np.abs(read[c] - truth[c]).max() < 1e-3  # what a and b teach, not c's own 0.9


def test_linear_read_ridge_is_unit_free_and_bad_input_is_refused():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(120, 3))
    truth = np.clip(0.5 + 0.2 * x[:, :1], 0, 1)
    groups = np.repeat([0, 1], 60)
    a = gs.linear_read(x, truth, groups, ridge=0.1)
    b = gs.linear_read(1000.0 * x, truth, groups, ridge=0.1)
    np.testing.assert_allclose(a, b, atol=1e-9)
    assert np.abs(a - 0.5).max() < np.abs(truth - 0.5).max()  # a large ridge shrinks
    with pytest.raises(ValueError, match="two groups"):
        gs.linear_read(x, truth, np.zeros(120))
    with pytest.raises(ValueError, match="disagree"):
        gs.linear_read(x[:10], truth, groups)


def test_fast_events_measure_short_blinks_and_lip_closures():
    names = ["eyeBlink_L", "jawOpen", "mouthSmile_L"]
    t = np.zeros((40, 3))
    t[10:13, 0] = 1.0  # a 3-frame blink
    t[:, 1] = 0.6
    t[25, 1] = 0.0  # a 1-frame closure from 0.6
    t[30:40, 2] = np.linspace(0, 1, 10)  # a slow smile is no event
    s = t.copy()
    s[10:13, 0] = 0.5  # half the blink
    s[25, 1] = 0.3  # half the closure
    ev = gs.fast_events(t, s, names)
    assert ev["blinks"]["count"] == 1  # the plateau counts once
    assert ev["blinks"]["truth_depth"] == pytest.approx(1.0)
    assert ev["blinks"]["kept"] == pytest.approx(0.5)
    assert ev["closures"]["count"] == 1
    assert ev["closures"]["truth_depth"] == pytest.approx(0.6)
    assert ev["closures"]["solved_depth"] == pytest.approx(0.3)
    # a break between takes splits the series: an event needs its frames on both sides
    assert gs.fast_events(t, s, names, breaks=[12])["blinks"]["count"] == 0
    # a slow rise is not an event, and no event gives NaN
    still = gs.fast_events(t[:, 2:], s[:, 2:], ["eyeBlink_L"])
    assert still["blinks"]["count"] == 0 and math.isnan(still["blinks"]["kept"])
    assert gs.score(t, s, names)["fast_events"]["closures"]["kept"] == pytest.approx(0.5)
