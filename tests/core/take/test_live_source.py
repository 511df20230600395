"""Frames as they come: the newest frame for a busy consumer (the rest counted), every
frame in order for a file, and a recording kept when the camera stops mid-take."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from fpc.core.take.live_source import FrameGrabber, LiveSourceError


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


def test_a_busy_consumer_gets_the_newest_frame_and_the_rest_are_counted():
    with FrameGrabber(_Capture(40), fps=200.0, name="cam", paced=True) as grabber:
        first = grabber.get()
        time.sleep(0.2)  # the solve is busy: about 40 frames come meanwhile
        newest = grabber.get()
        assert newest.index > first.index + 5 and newest.image[0, 0, 0] == newest.index
        while grabber.get(timeout=1.0) is not None:
            pass
        assert grabber.ended and grabber.error == "" and grabber.read_count == 40
        assert grabber.dropped > 5
        assert newest.clock == newest.time  # live: the clock is the wall clock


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
