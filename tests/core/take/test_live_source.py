"""Frames as they come: fresh frames in order and only the newest for a busy consumer (the
rest counted), no frame lost to one slow solve, every frame in order for a file, a recording kept when the camera stops mid-take, and a
camera's recording written at the rate the camera delivers."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from fpc.core.common.frame_rate import measured_rate
from fpc.core.take import live_source
from fpc.core.take.live_source import FrameGrabber, LiveSourceError, camera_unavailable_message


class _Capture:
    """Stands in for ``cv2.VideoCapture``: ``frames`` frames of a grey level each, then a
    failed read (a camera unplugged, or a file's end)."""

    def __init__(self, frames: int, size=(48, 64)) -> None:
        self.frames, self.size, self.read_at = frames, size, 0
        self.released = False

    def read(self):
        if self.read_at >= self.frames:
            return False, None
        image = np.full((*self.size, 3), self.read_at % 256, np.uint8)
        self.read_at += 1
        return True, image

    def release(self) -> None:
        self.released = True


class _PacedCamera(_Capture):
    """A camera whose frame ``i`` comes at ``start + i / fps`` (``fps(i)``: the rate from
    frame ``i`` on, e.g. lower once the light dims), whatever its driver claims."""

    def __init__(self, frames: int, fps) -> None:
        super().__init__(frames)
        self.fps, self.start, self.due = fps, None, 0.0

    def read(self):
        now = time.monotonic()
        if self.start is None:
            self.start = self.due = now
        else:
            self.due += 1.0 / self.fps(self.read_at)
        time.sleep(max(0.0, self.due - now))
        return super().read()


def _video_rate_and_frames(path) -> tuple[float, int]:
    video = cv2.VideoCapture(str(path))
    rate, count = video.get(cv2.CAP_PROP_FPS), int(video.get(cv2.CAP_PROP_FRAME_COUNT))
    video.release()
    return rate, count


def test_measured_rate_is_the_count_over_the_time_unless_near_the_claimed_rate():
    assert measured_rate(16, 1.0, 30.0) == pytest.approx(15.0)  # 15 intervals in 1 s
    assert measured_rate(31, 1.0, 30.0) == 30.0  # 30 fps is what it claims: kept exactly
    assert measured_rate(30, 1.0, 30.0) == 30.0  # 29 fps: within 5 %, the claimed rate
    assert measured_rate(28, 1.0, 30.0) == pytest.approx(27.0)  # 10 % off: as measured
    assert measured_rate(10, 0.3, 30.0) == 30.0  # too short to tell
    assert measured_rate(1, 5.0, 25.0) == 25.0
    assert measured_rate(5000, 1.0, 30.0) == 240.0


def test_a_camera_slower_than_it_claims_is_recorded_at_its_own_rate(tmp_path):
    path = tmp_path / "take.mp4"
    camera = _PacedCamera(24, lambda i: 15.0)  # claims 30, delivers 15 (dim light)
    grabber = FrameGrabber(camera, 30.0, "camera 0", drop=False, camera=True, record=path)
    while grabber.get(timeout=2.0) is not None:
        pass
    assert grabber.close() == path
    assert 12.0 < grabber.record_fps < 15.5
    rate, count = _video_rate_and_frames(path)
    assert rate == pytest.approx(grabber.record_fps, rel=0.01) and count == 24
    assert f"recorded 24 frames to {path} at" in grabber.recording_note(path)
    assert "warning" not in grabber.recording_note(path)
    assert grabber.measured_fps() == pytest.approx(grabber.record_fps, rel=0.05)


def test_a_camera_at_its_claimed_rate_is_recorded_at_exactly_that_rate(tmp_path):
    path = tmp_path / "take.mp4"
    grabber = FrameGrabber(
        _PacedCamera(40, lambda i: 30.0), 30.0, "camera 0", drop=False, camera=True, record=path
    )
    while grabber.get(timeout=2.0) is not None:
        pass
    grabber.close()
    assert grabber.record_fps == 30.0 and _video_rate_and_frames(path) == (30.0, 40)


def test_a_recording_started_after_a_second_takes_the_rate_at_once_and_warns_of_a_change(
    tmp_path,
):
    # 20 fps for the first 1.5 s, then 10 fps: the recording starts at 1.2 s
    camera = _PacedCamera(45, lambda i: 20.0 if i < 30 else 10.0)
    grabber = FrameGrabber(camera, 30.0, "camera 0", drop=False, camera=True)
    while (frame := grabber.get(timeout=2.0)) is not None and frame.index < 24:
        pass
    path = grabber.record(tmp_path / "take.mp4")
    time.sleep(0.15)
    assert grabber.record_fps == pytest.approx(20.0, rel=0.1)  # the second before it
    while grabber.get(timeout=2.0) is not None:
        pass
    grabber.close()
    rate, count = _video_rate_and_frames(path)
    assert rate == pytest.approx(grabber.record_fps, rel=0.01) and count == grabber.recorded
    note = grabber.recording_note(path)
    assert "warning: camera 0 delivered" in note and "as fast as the performance" in note


def test_a_busy_consumer_gets_a_fresh_frame_and_the_stale_ones_are_counted():
    with FrameGrabber(_Capture(40), fps=200.0, name="cam", paced=True) as grabber:
        first = grabber.get()
        time.sleep(0.2)  # the solve is busy: about 40 frames come meanwhile
        newest = grabber.get()
        assert newest.index > first.index + 5 and newest.image[0, 0, 0] == newest.index
        assert time.monotonic() - newest.time <= grabber.max_wait_s + 0.02
        while grabber.get(timeout=1.0) is not None:
            pass
        assert grabber.ended and grabber.error == "" and grabber.read_count == 40
        assert grabber.dropped > 5
        assert newest.clock == newest.time  # live: the clock is the wall clock


def _solve_a_30_fps_camera(solve) -> tuple[FrameGrabber, list[int], list[float]]:
    """30 frames of a camera at 30 fps, each handed to ``solve(frame, grabber)`` (which
    takes its time): the grabber, the indices handed over and how long each waited."""
    got, waits = [], []
    with FrameGrabber(_PacedCamera(30, lambda i: 30.0), 30.0, "camera 0", camera=True) as grabber:
        while (frame := grabber.get(timeout=2.0)) is not None:
            got.append(frame.index)
            waits.append(time.monotonic() - frame.time)
            solve(frame, grabber)
    return grabber, got, waits


def test_one_slow_solve_costs_no_frame_and_a_slow_machine_stays_fresh():
    def once_slow(frame, _grabber) -> None:
        time.sleep(0.045 if frame.index == 10 else 0.005)  # once slower than a frame

    grabber, got, _ = _solve_a_30_fps_camera(once_slow)
    assert got == list(range(30)) and grabber.dropped == 0
    # every solve slower than two frames
    grabber, _, waits = _solve_a_30_fps_camera(lambda *_: time.sleep(0.07))
    # (the source's last frame is handed over however long it waited: nothing came after)
    assert grabber.dropped > 5 and max(waits[:-2]) <= grabber.max_wait_s + 0.035


def test_frames_read_during_an_excused_slow_solve_are_all_handed_over():
    def calibrating_at_5(frame, grabber) -> None:
        if frame.index == 5:
            with grabber.excusing():  # a calibration's end: four frames' time
                time.sleep(0.13)
        else:
            time.sleep(0.005)

    grabber, got, _ = _solve_a_30_fps_camera(calibrating_at_5)
    assert got == list(range(30)) and grabber.dropped == 0


def test_a_file_read_as_fast_as_it_goes_hands_over_every_frame_in_order():
    with FrameGrabber(_Capture(30), fps=25.0, name="file", paced=False, drop=False) as grabber:
        got = []
        while (frame := grabber.get(timeout=2.0)) is not None:
            got.append(frame)
            time.sleep(0.002)
    assert [f.index for f in got] == list(range(30)) and grabber.dropped == 0
    assert got[25].clock - got[0].clock == pytest.approx(1.0)  # the performance's own time


def test_a_camera_unplugged_mid_take_keeps_the_recording_up_to_there(tmp_path):
    capture = _Capture(12)
    path = tmp_path / "take.mp4"
    grabber = FrameGrabber(capture, 25.0, "camera 0", drop=False, camera=True, record=path)
    while grabber.get(timeout=2.0) is not None:
        pass
    assert grabber.ended and "camera 0 stopped delivering frames (unplugged?)" in grabber.error
    assert grabber.close() == path and capture.released
    assert not list(tmp_path.glob("*.partial*"))
    video = cv2.VideoCapture(str(path))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == grabber.recorded == 12  # all of them
    assert grabber.record_span == (0, 11)
    video.release()


def test_missing_sources_are_named():
    with pytest.raises(LiveSourceError, match="gone.mp4: video not found"):
        FrameGrabber.video("gone.mp4")
    with pytest.raises(LiveSourceError, match="camera 63: no camera there"):
        FrameGrabber.camera(63)


def test_a_camera_that_does_not_open_is_explained_for_the_platform(tmp_path, monkeypatch):
    missing = camera_unavailable_message(2, "linux", tmp_path / "video2")
    assert missing.startswith("camera 2: no camera there (") and "does not exist" in missing
    device = tmp_path / "video0"
    device.touch()
    busy = camera_unavailable_message(0, "linux", device)
    assert "another program is using it" in busy
    monkeypatch.setattr(live_source.os, "access", lambda *a: False)
    denied = camera_unavailable_message(0, "linux", device)
    assert f"{device} is there but this user may not open it" in denied
    assert "usermod -aG video" in denied
    mac = camera_unavailable_message(0, "darwin")
    assert "another program is using it" in mac and "Privacy & Security > Camera" in mac
    assert "Settings > Privacy" in camera_unavailable_message(1, "win32")
