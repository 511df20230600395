"""core.video: frame-accurate streaming reads of videos and image sequences."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fpc.core.take.video import VideoError, open_video


def _frame(i: int, size: int = 64) -> np.ndarray:
    """BGR frame whose brightness encodes its index (robust to MJPEG compression)."""
    return np.full((size, size, 3), 10 + 8 * i, np.uint8)


def write_video(path, count: int, fps: float = 24.0, size: int = 64) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (size, size))
    assert writer.isOpened()
    for i in range(count):
        writer.write(_frame(i, size))
    writer.release()


def _index_of(rgb: np.ndarray) -> int:
    return int(round((float(rgb.mean()) - 10) / 8))


def test_video_info_and_frame_accurate_reads(tmp_path):
    path = tmp_path / "clip.avi"
    write_video(path, 20, fps=24.0)
    src = open_video(path)
    assert src.info.kind == "video"
    assert src.info.fps == pytest.approx(24.0)
    assert (src.info.width, src.info.height) == (64, 64)
    assert src.count_frames() == 20
    got = list(src.iter_frames([17, 3, 3, 9, 40]))
    assert [i for i, _ in got] == [3, 9, 17]  # sorted, deduplicated, past-the-end dropped
    assert [_index_of(f) for _, f in got] == [3, 9, 17]
    assert got[0][1].shape == (64, 64, 3) and got[0][1].dtype == np.uint8
    assert [i for i, _ in src.iter_frames(start=2, step=5)] == [2, 7, 12, 17]
    assert _index_of(src.read(11)) == 11
    with pytest.raises(VideoError, match="past the end"):
        src.read(25)


def test_scan_counts_every_frame_and_decodes_only_samples(tmp_path):
    path = tmp_path / "clip.avi"
    write_video(path, 13)
    seen = list(open_video(path).scan(step=4, skip_before=5))
    assert [i for i, _ in seen] == list(range(13))
    decoded = [i for i, f in seen if f is not None]
    assert decoded == [8, 12]
    assert all(_index_of(f) == i for i, f in seen if f is not None)


def test_image_sequence_folder_and_pattern(tmp_path):
    folder = tmp_path / "shots"
    folder.mkdir()
    for i in (1, 2, 10):  # natural order: 10 after 2
        cv2.imwrite(str(folder / f"f_{i}.png"), _frame(i))
    (folder / "notes.txt").write_text("ignored")
    src = open_video(folder, fps=30)
    assert src.info.kind == "images" and src.info.frame_count == 3 and src.info.fps == 30
    assert [_index_of(f) for _, f in src.iter_frames()] == [1, 2, 10]
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"frame_{i:04d}.png"), _frame(i + 4))
    pattern = open_video(tmp_path / "frame_%04d.png")
    assert pattern.info.frame_count == 3
    assert _index_of(pattern.read(2)) == 6


def test_bad_inputs_name_the_file(tmp_path):
    with pytest.raises(VideoError, match="missing.mp4: file not found"):
        open_video(tmp_path / "missing.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video at all" * 10)
    with pytest.raises(VideoError, match="junk.mp4"):
        open_video(junk)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(VideoError, match="no images found"):
        open_video(empty)
    zero = tmp_path / "zero.avi"
    write_video(zero, 0)
    with pytest.raises(VideoError, match="zero.avi"):
        open_video(zero)


def test_random_access_reader_forward_backward_and_jumps(tmp_path):
    from fpc.core.take.video import RandomAccessReader

    path = tmp_path / "clip.avi"
    write_video(path, 30)
    reader = RandomAccessReader(open_video(path))
    for index in (0, 1, 2, 7, 3, 29, 5):
        assert _index_of(reader.read(index)) == index
    with pytest.raises(VideoError, match="past the end"):
        reader.read(30)
    reader.close()
