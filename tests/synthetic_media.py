"""Synthetic face media shared by the take tests: a cartoon face OpenCV's Haar cascade
finds, and a short clip of it with a blank frame."""

from __future__ import annotations

import cv2
import numpy as np


def draw_face(
    size: int = 160, cx: float = 80, cy: float = 85, s: float = 1.0, mouth: float = 0.0
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A cartoon frontal face that OpenCV's Haar cascade finds, RGB uint8, and the true
    centres (px) of its right eye (image left), left eye and mouth."""
    im = np.full((size, size, 3), (40, 90, 160), np.uint8)

    def p(x, y):
        return (int(round(cx + x * s)), int(round(cy + y * s)))

    def a(w, h):
        return (int(round(w * s)), int(round(h * s)))

    cv2.ellipse(im, p(0, 0), a(42, 55), 0, 0, 360, (200, 170, 150), -1)
    for side in (-1, 1):
        cv2.ellipse(im, p(side * 17, -12), a(9, 4), 0, 0, 360, (245, 245, 245), -1)
        cv2.circle(im, p(side * 17, -12), int(3.5 * s), (30, 20, 20), -1)
        cv2.ellipse(im, p(side * 17, -24), a(11, 3), 0, 180, 360, (60, 40, 30), -1)
    cv2.line(im, p(0, -8), p(-3, 12), (150, 120, 100), 2)
    cv2.ellipse(im, p(0, 14), a(6, 3), 0, 0, 360, (140, 110, 95), -1)
    cv2.ellipse(im, p(0, 30), a(14, 3 + 10 * mouth), 0, 0, 360, (120, 50, 60), -1)
    im = cv2.GaussianBlur(im, (5, 5), 1.2)
    truth = {
        "right_eye": np.array(p(-17, -12), np.float32) + 0.5,
        "left_eye": np.array(p(17, -12), np.float32) + 0.5,
        "mouth": np.array(p(0, 30), np.float32) + 0.5,
    }
    return cv2.cvtColor(im, cv2.COLOR_BGR2RGB), truth


FRAMES = 16
BLANK = 7  # a frame without a face


def _face_frame(i: int):
    return draw_face(cx=76 + 0.5 * i, s=1.0 + 0.003 * i, mouth=0.2 * (i % 4) / 3)


def write_take_video(path, frames=FRAMES, blank=(BLANK,)):
    """An MJPEG clip of the synthetic face; returns the true feature centres per frame."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (160, 160))
    truths = []
    for i in range(frames):
        image, truth = _face_frame(i)
        if i in blank:
            image = np.full_like(image, 90)
        writer.write(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        truths.append(truth)
    writer.release()
    return truths


def preprocess_haar(video, out, **options):
    """``preprocess_take`` with the OpenCV Haar path: the cartoon face above is made for the
    Haar cascades (the face mesh is tested on renders and real frames)."""
    from fpc.core.take.preprocess import preprocess_take

    return preprocess_take(video, out, detector="haar", **options)


def shipped_clip_frames(count: int) -> list:
    """The first ``count`` BGR frames of the real clip FPC ships for its demo (GRID)."""
    import cv2

    from fpc.fpc_addon.demo_real import SAMPLE_VIDEO

    capture = cv2.VideoCapture(str(SAMPLE_VIDEO))
    frames = [capture.read()[1] for _ in range(count)]
    capture.release()
    return frames
