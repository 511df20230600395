"""bench/bench_real.py's bookkeeping: clip selection, the three scores of a clip, the
halves and the bars (no video, no dlib)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_real as B  # noqa: E402
from judge import REPORT_NAMES  # noqa: E402


def test_select_clips_by_name_part_or_glob():
    videos = [Path(f"/v/{n}.mp4") for n in ("grid_a", "grid_b", "liveportrait_d10", "cremad_x")]
    assert B.select_clips(videos, None) == videos
    assert [v.stem for v in B.select_clips(videos, "grid_*")] == ["grid_a", "grid_b"]
    assert [v.stem for v in B.select_clips(videos, "d10, cremad_x")] == [
        "liveportrait_d10",
        "cremad_x",
    ]
    assert B.select_clips(videos, "nothing") == []


def test_clip_scores_pairs_solve_own_and_judge():
    t = np.arange(10.0)
    judge = {"lip_gap": t, "brow": t}
    own = {"lip_gap": t**2, "brow": -t}
    solve = {"lip_gap": t}
    s = B.clip_scores(judge, own, solve)
    assert s["solve"]["jaw"] == pytest.approx(1.0)
    assert s["ceiling"]["brow"] == pytest.approx(-1.0)
    assert s["own"]["jaw"] == pytest.approx(np.corrcoef(t, t**2)[0, 1])
    assert np.isnan(s["solve"]["brow"]) and np.isnan(s["own"]["gaze"])


def _row(solve: float, ceiling: float, own: float) -> dict:
    cols = REPORT_NAMES.values()
    return {
        "solve": dict.fromkeys(cols, solve),
        "ceiling": dict.fromkeys(cols, ceiling),
        "own": dict.fromkeys(cols, own),
    }


def test_summary_halves_follow_the_folder_order_and_bars():
    rows = {"a": _row(0.9, 0.9, 0.9), "b": _row(0.5, 0.9, 0.7), "c": _row(0.9, 0.9, 0.9)}
    rows["x"] = {"error": 2}
    s = B.summarise(rows, ["a", "b", "c", "d"])
    assert s["halves"] == {"all": ["a", "b", "c"], "A": ["a", "c"], "B": ["b"]}
    assert s["means"]["all"]["solve"]["jaw"] == pytest.approx((0.9 + 0.5 + 0.9) / 3)
    bars = s["bars"]
    assert bars["A"]["jaw"] == {"ceiling": True, "own": True}
    assert bars["B"]["jaw"] == {"ceiling": False, "own": False}
    # 0.767 < 0.95 x 0.9; own 0.833 >= 0.8; blink has no own bar
    assert bars["all"]["jaw"] == {"ceiling": False, "own": True}
    assert bars["all"]["blink"]["own"] is None
    # a filtered run keeps each clip in its half
    only_b = B.summarise({"b": rows["b"]}, ["a", "b", "c", "d"])
    assert only_b["halves"]["B"] == ["b"] and only_b["halves"]["A"] == []


def test_print_tables_prints_every_measure_and_the_bars(capsys):
    rows = {"a": _row(0.9, 0.9, 0.9) | {"capture_s": 1.0}, "b": {"error": 2}}
    B.print_tables(rows, B.summarise(rows))
    out = capsys.readouterr().out
    for title in B.MEASURE_TITLES.values():
        assert title in out
    assert "b                        failed (exit 2)" in out
    assert "PASS" in out


def test_a_scaled_clip_is_shrunk_by_area_at_its_rate_once(tmp_path):
    cv2 = pytest.importorskip("cv2")
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (101, 80))
    for i in range(6):
        frame = np.zeros((80, 101, 3), np.uint8)
        frame[:, : 10 * (i + 1)] = 200  # a bar that grows frame by frame
        writer.write(frame)
    writer.release()
    small = B.scaled_video(video, 0.5, tmp_path / "x0.5")
    cap = cv2.VideoCapture(str(small))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    assert (cap.get(cv2.CAP_PROP_FPS), len(frames)) == (30.0, 6)
    cap.release()
    assert frames[0].shape == (40, 50, 3)  # even sizes
    widths = [int((f[20, :, 1] > 100).sum()) for f in frames]
    assert widths == sorted(widths) and widths[-1] > widths[0] + 20  # frame order kept
    stamp = small.stat().st_mtime_ns
    assert B.scaled_video(video, 0.5, tmp_path / "x0.5") == small  # made once
    assert small.stat().st_mtime_ns == stamp and not list(small.parent.glob("*.partial*"))
