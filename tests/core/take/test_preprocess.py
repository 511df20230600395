"""core.face_masks + core.take: crops, black background, region masks, the take cache."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from synthetic_media import BLANK, FRAMES, draw_face, preprocess_haar, write_take_video

from fpc.core.common import integrity, regions
from fpc.core.common.fileio import DamagedFileError, FormatError
from fpc.core.common.progress import Cancelled
from fpc.core.take import face_masks
from fpc.core.take.face_detect import FaceModelError
from fpc.core.take.preprocess import save_due, set_overrides
from fpc.core.take.store import DETECTED, FILLED, MISSING, Take, TakeError, iter_faces
from fpc.fpc_addon.cli import main as cli


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    path = tmp_path_factory.mktemp("take") / "actor.avi"
    return path, write_take_video(path)


# ----------------------------------------------------------------------------- masks


def test_prepare_face_on_exact_landmarks():
    image, truth = draw_face()
    # Exact landmarks as a renderer would give them: template shape fitted to the truth.
    from fpc.core.take.face_detect import estimate_landmarks

    pts = estimate_landmarks(
        (38, 30, 122, 140), (truth["right_eye"], truth["left_eye"]), truth["mouth"]
    )
    face = face_masks.prepare_face(image, pts, size=128, margin=4)
    assert face.image.shape == (128, 128, 3) and face.image.dtype == np.uint8
    assert set(face.masks) == set(regions.REGIONS)
    assert all(m.shape == (128, 128) and m.dtype == bool for m in face.masks.values())
    box = face.crop_box
    assert box[2] - box[0] == box[3] - box[1]
    assert np.allclose(face.landmarks, (pts - box[:2]) * 128 / (box[2] - box[0]), atol=1e-4)
    # Outside the face hull is black; inside it is the face.
    assert (face.image[~face.masks["face"]] == 0).all()
    assert face.image[face.masks["face"]].mean() > 60
    for region, key in (("mouth", "mouth"), ("left_eye", "left_eye"), ("right_eye", "right_eye")):
        x, y = face_masks.to_crop(truth[key], box, 128).astype(int)
        assert face.masks[region][y, x], region
    # Eye masks do not reach the mouth and vice versa.
    mx, my = face_masks.to_crop(truth["mouth"], box, 128).astype(int)
    assert not face.masks["left_eye"][my, mx] and not face.masks["right_eye"][my, mx]


def test_hull_margin_and_crop_padding():
    square = np.array([[10, 10], [20, 10], [20, 20], [10, 20]], np.float32) + 0.5
    plain = face_masks.hull_mask(square, 32)
    assert plain[10:21, 10:21].all() and plain.sum() == 121
    grown = face_masks.hull_mask(square, 32, margin=3)
    assert grown[7, 15] and grown[15, 23] and not grown[6, 15] and not grown[4, 4]
    # A crop box past the frame's corner is padded with black.
    image = np.full((40, 40, 3), 200, np.uint8)
    crop = face_masks.crop_image(image, np.array([-20, -20, 20, 20]), 40)
    assert (crop[:20, :] == 0).all() and (crop[:, :20] == 0).all() and (crop[20:, 20:] == 200).all()
    with pytest.raises(ValueError, match="not a square"):
        face_masks.crop_image(image, np.array([0, 0, 10, 20]), 40)
    with pytest.raises(ValueError, match=r"\(68, 2\)"):
        face_masks.prepare_face(image, np.zeros((5, 2)))


def test_hull_margin_grows_the_same_pixels_as_a_dilation_of_the_whole_mask():
    rng = np.random.default_rng(3)
    for _ in range(300):
        size = int(rng.choice([32, 64, 256]))
        centre = rng.uniform(-15, size + 15, 2)  # some hulls lie partly outside the crop
        points = centre + rng.normal(0, rng.uniform(0.5, size / 3), (int(rng.integers(3, 10)), 2))
        margin = float(rng.choice([1, 2.4, 3, 10, 17]))
        whole = face_masks.hull_mask(points, size).astype(np.uint8)
        r = int(round(margin))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        expected = cv2.dilate(whole, kernel).astype(bool)
        np.testing.assert_array_equal(face_masks.hull_mask(points, size, margin), expected)


# ----------------------------------------------------------------------------- takes


def test_free_camera_take(clip, tmp_path):
    video, truths = clip
    take = preprocess_haar(video, tmp_path / "actor.fpctake", margin=12)
    assert take.frame_count == FRAMES and take.fps == pytest.approx(25.0)
    assert take.mode == "free" and take.landmark_source == "estimated"
    assert take.status[BLANK] == FILLED and not take.detected[BLANK]
    assert (take.status[np.arange(FRAMES) != BLANK] == DETECTED).all()
    assert take.summary["detected"] == FRAMES - 1 and take.summary["examined"] == FRAMES
    assert take.face_found.all()
    assert take.crop_boxes.shape == (FRAMES, 4) and take.landmarks.shape == (FRAMES, 68, 2)
    # The crop follows the face smoothly: centres move monotonically with it.
    centres = (take.crop_boxes[:, 0] + take.crop_boxes[:, 2]) / 2
    assert np.all(np.diff(centres) >= -1.0)
    meta = json.loads((take.folder / "take.json").read_text())
    assert meta["format"] == "fpc-take" and meta["version"] == 2 and meta["margin"] == 12
    again = Take.open(take.folder / "take.json")
    assert np.array_equal(again.crop_boxes, take.crop_boxes)
    assert np.allclose(again.landmarks, take.landmarks, equal_nan=True)
    got = 0
    for idx, images, masks in iter_faces(take, batch=6):
        assert images.shape == (len(idx), 256, 256, 3) and images.dtype == np.uint8
        assert len(idx) <= 6
        for b, t in enumerate(idx):
            box = take.crop_boxes[t]
            if t != BLANK:
                for region in ("mouth", "left_eye", "right_eye"):
                    x, y = face_masks.to_crop(truths[t][region], box).astype(int)
                    assert masks[region][b, y, x], (t, region)
            assert (images[b][~masks["face"][b]] == 0).all()
        got += len(idx)
    assert got == FRAMES


def test_helmet_take_has_one_crop_and_one_mask_set(clip, tmp_path):
    video, truths = clip
    take = preprocess_haar(video, tmp_path / "helmet.fpctake", helmet=True, every=3)
    assert take.mode == "helmet"
    assert (take.crop_boxes == take.crop_boxes[0]).all()
    assert take.summary["examined"] == len(range(0, FRAMES, 3))
    assert take.face_found.all()
    a, b = take.masks_at(0), take.masks_at(FRAMES - 1)
    assert all(np.array_equal(a[r], b[r]) for r in a)
    for t in (0, FRAMES - 1):
        for region in ("mouth", "left_eye", "right_eye"):
            x, y = face_masks.to_crop(truths[t][region], take.crop_boxes[t]).astype(int)
            assert a[region][y, x], (t, region)


def test_overrides_survive_reprocessing(clip, tmp_path):
    video, _ = clip
    out = tmp_path / "o.fpctake"
    preprocess_haar(video, out, helmet=True, every=4)
    poly = [[100, 150], [160, 150], [160, 200], [100, 200]]
    take = set_overrides(out, crop=[20, 10, 140, 130], masks={"mouth": poly})
    assert np.allclose(take.crop_boxes, [20, 10, 140, 130])
    expected = face_masks.polygon_mask(np.array(poly, np.float32))
    assert np.array_equal(take.masks_at(3)["mouth"], expected)
    again = preprocess_haar(video, out, helmet=True, every=4)
    assert again.overrides["crop"] == [20, 10, 140, 130]
    assert np.allclose(again.crop_boxes, [20, 10, 140, 130])
    assert np.array_equal(again.masks_at(0)["mouth"], expected)
    cleared = set_overrides(out, clear_crop=True, clear_masks=["mouth"])
    assert "crop" not in cleared.overrides and not np.allclose(
        cleared.crop_boxes[0], [20, 10, 140, 130]
    )
    with pytest.raises(TakeError, match="unknown region 'nose'"):
        set_overrides(out, masks={"nose": poly})


def test_long_gap_is_missing_and_skipped(tmp_path):
    video = tmp_path / "gap.avi"
    write_take_video(video, frames=20, blank=range(4, 16))
    take = preprocess_haar(video, tmp_path / "gap.fpctake", max_gap_s=0.1)
    assert take.summary["missing"] > 0
    missing = np.flatnonzero(take.status == MISSING)
    assert set(missing) <= set(range(4, 16)) and take.summary["missing_frames"] == missing.tolist()
    assert np.isnan(take.landmarks[missing]).all()
    yielded = np.concatenate([idx for idx, _, _ in iter_faces(take)])
    assert not set(yielded) & set(missing) and len(yielded) == 20 - len(missing)


def test_cancel_then_resume(clip, tmp_path):
    video, _ = clip
    out = tmp_path / "r.fpctake"
    calls = []

    def stop_after_five():
        calls.append(1)
        return len(calls) >= 5

    with pytest.raises(Cancelled):
        preprocess_haar(video, out, should_cancel=stop_after_five)
    assert (out / "detect.partial.npz").is_file() and not (out / "take.json").exists()
    seen = []
    take = preprocess_haar(video, out, on_update=lambda d, t, m: seen.append(d))
    assert seen[0] == 6  # resumed after the five frames already done
    assert not (out / "detect.partial.npz").exists()
    fresh = preprocess_haar(video, tmp_path / "f.fpctake")
    assert np.allclose(take.raw_landmarks, fresh.raw_landmarks, equal_nan=True)


def test_an_interrupt_between_one_frames_appends_saves_whole_frames(clip, tmp_path, monkeypatch):
    """SIGTERM lands anywhere: here after frame 6's first two columns. The resume file
    holds the five whole frames, and the rerun resumes there, not from scratch."""
    from fpc.core.take import preprocess

    video, _ = clip
    out = tmp_path / "r.fpctake"
    appends, plain_append = [], preprocess.FrameBuffer.append

    def append(buffer, value):
        appends.append(1)
        if len(appends) == 5 * len(columns) + 3:
            raise KeyboardInterrupt
        plain_append(buffer, value)

    columns = ("examined", "detected", "faces", "landmarks", "boxes")
    monkeypatch.setattr(preprocess.FrameBuffer, "append", append)
    with pytest.raises(KeyboardInterrupt):
        preprocess_haar(video, out)
    monkeypatch.setattr(preprocess.FrameBuffer, "append", plain_append)
    seen = []
    take = preprocess_haar(video, out, on_update=lambda d, t, m: seen.append(d))
    assert seen[0] == 6 and not (out / "detect.partial.npz.damaged").exists()
    fresh = preprocess_haar(video, tmp_path / "f.fpctake")
    assert np.allclose(take.raw_landmarks, fresh.raw_landmarks, equal_nan=True)
    assert (take.detected == fresh.detected).all()


def test_a_damaged_resume_file_or_take_is_set_aside_and_the_rerun_starts_over(clip, tmp_path):
    video, _ = clip
    out = tmp_path / "r.fpctake"
    calls = []
    with pytest.raises(Cancelled):
        preprocess_haar(video, out, should_cancel=lambda: calls.append(1) or len(calls) >= 5)
    partial = out / "detect.partial.npz"
    partial.write_bytes(partial.read_bytes()[:-100])  # e.g. a full disk
    seen = []
    with pytest.warns(integrity.DamagedFileWarning, match=r"detect.partial.npz: damaged"):
        take = preprocess_haar(video, out, on_update=lambda d, t, m: seen.append(d))
    assert seen[0] == 1 and (out / "detect.partial.npz.damaged").is_file()  # started over
    fresh = preprocess_haar(video, tmp_path / "f.fpctake")
    assert np.allclose(take.raw_landmarks, fresh.raw_landmarks, equal_nan=True)
    npz = out / "take.npz"
    raw = bytearray(npz.read_bytes())
    raw[len(raw) // 2] ^= 0x10
    npz.write_bytes(bytes(raw))
    with pytest.raises(DamagedFileError, match=r"take.npz: damaged .*re-run `fpc preprocess`"):
        Take.open(out)
    meta = out / "take.json"
    meta.write_text(meta.read_text().replace('"mode": "free"', '"mode": "helmet"'))
    with pytest.raises(DamagedFileError, match=r"take.json: damaged \(its content does not"):
        Take.open(out)
    with pytest.warns(integrity.DamagedFileWarning, match="its overrides are lost"):
        again = preprocess_haar(video, out)  # the fix the message gives works
    assert np.allclose(again.raw_landmarks, fresh.raw_landmarks, equal_nan=True)


def test_bad_inputs(tmp_path):
    with pytest.raises(TakeError, match="none.mp4: file not found"):
        preprocess_haar(tmp_path / "none.mp4", tmp_path / "a.fpctake")
    assert not (tmp_path / "a.fpctake").exists()
    junk = tmp_path / "junk.mov"
    junk.write_bytes(b"\x00" * 500)
    with pytest.raises(TakeError, match="junk.mov"):
        preprocess_haar(junk, tmp_path / "b.fpctake")
    zero = tmp_path / "zero.avi"
    write_take_video(zero, frames=0)
    with pytest.raises(TakeError, match="zero.avi"):
        preprocess_haar(zero, tmp_path / "c.fpctake")
    noface = tmp_path / "noface.avi"
    write_take_video(noface, frames=4, blank=range(4))
    with pytest.raises(TakeError, match="no face found in any of the 4 frames"):
        preprocess_haar(noface, tmp_path / "d.fpctake")
    assert not (tmp_path / "d.fpctake" / "take.json").exists()
    model = tmp_path / "face.onnx"
    model.write_bytes(b"not onnx")
    with pytest.raises(FaceModelError, match="face.onnx: not a YuNet"):
        preprocess_haar(noface, tmp_path / "e.fpctake", face_models=[model])
    with pytest.raises(TakeError, match="margin"):
        preprocess_haar(noface, tmp_path / "e.fpctake", margin=-1)
    with pytest.raises(TakeError, match="no take.json"):
        Take.open(tmp_path)
    other = tmp_path / "other.fpctake"
    other.mkdir()
    (other / "take.json").write_text(json.dumps({"format": "fpc-take", "version": 99}))
    with pytest.raises(FormatError, match="version 99 is not supported"):
        Take.open(other)


def test_cli_preprocess_summary_and_errors(clip, tmp_path, capsys):
    video, _ = clip
    out = tmp_path / "cli.fpctake"
    sheet = tmp_path / "sheet.png"
    code = cli.main(
        [
            "preprocess",
            "--detector",
            "haar",
            "--video",
            str(video),
            "--out",
            str(out),
            "--every",
            "2",
            "--sheet",
            str(sheet),
        ]
    )
    text = capsys.readouterr().out
    assert code == 0
    assert f"faces {len(range(0, FRAMES, 2))}/{len(range(0, FRAMES, 2))}" in text
    assert "landmarks estimated" in text
    assert cv2.imread(str(sheet)) is not None
    code = cli.main(
        ["take-override", "--take", str(out), "--mask", "mouth", "90,150;170,150;130,210"]
    )
    assert code == 0 and "mouth" in Take.open(out).overrides["masks"]
    code = cli.main(["preprocess", "--video", str(tmp_path / "gone.mp4"), "--out", str(out)])
    assert code == 2 and "gone.mp4: file not found" in capsys.readouterr().err
    code = cli.main(["take-override", "--take", str(out), "--mask", "mouth", "1,2;x"])
    assert code == 2 and "x,y;x,y" in capsys.readouterr().err


def test_contact_sheets_of_shared_clips(shared_data, tmp_path):
    """Preprocess a few real clips (subsampled) and write sheets with mask outlines."""
    from fpc.core.take.store import contact_sheet

    videos = shared_data / "videos"
    clips = [
        videos / n
        for n in ("liveportrait_d10.mp4", "grid_lbax4n.mpg", "cremad_1001_DFA_HAP_XX.flv")
    ]
    clips = [c for c in clips if c.is_file()]
    if not clips:
        pytest.skip("shared clips missing")
    for clip_path in clips:
        take = preprocess_haar(
            clip_path, tmp_path / (clip_path.stem + ".fpctake"), helmet=True, every=12
        )
        assert take.face_found.all()
        sheet = contact_sheet(take, count=4)
        assert sheet.shape[2] == 3 and sheet.shape[0] > 0
        cv2.imwrite(str(tmp_path / f"{clip_path.stem}.png"), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))


def test_worker_job_cancel_keeps_detections_and_resumes(tmp_path):
    """The UI's background job: progress lines, Cancel (SIGTERM) saves, next run resumes."""
    import sys
    import time

    from fpc.fpc_addon.jobs import runner as jobs

    video = tmp_path / "long.avi"
    write_take_video(video, frames=300, blank=())
    out = tmp_path / "long.fpctake"
    job = jobs.Job(
        "Preprocess take",
        ["preprocess", "--detector", "haar", "--video", str(video), "--out", str(out)],
    )
    job.start(sys.executable)
    while job.poll() is None and job.done < 5:
        time.sleep(0.02)
    job.cancel()
    while job.poll() is None:
        time.sleep(0.02)
    assert (out / "detect.partial.npz").is_file() and not (out / "take.json").exists()
    seen = []
    take = preprocess_haar(video, out, on_update=lambda d, t, m: seen.append(d))
    assert seen[0] > 5 and take.summary["examined"] == 300


def test_image_sequence_take_with_crop_past_the_frame(tmp_path):
    """A folder of frames; the face sits at the left edge so its crop leaves the frame."""
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(3):
        image, _ = draw_face(cx=47 + i, cy=85)
        cv2.imwrite(str(folder / f"{i:03d}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    take = preprocess_haar(folder, tmp_path / "seq.fpctake", fps=12)
    assert take.fps == 12 and take.frame_count == 3 and take.face_found.all()
    assert take.detected.sum() >= 2
    assert (take.crop_boxes[:, 0] < 0).all()  # crop starts left of the frame
    ((idx, images, masks),) = list(iter_faces(take))
    assert idx.tolist() == [0, 1, 2] and images.shape == (3, 256, 256, 3)
    pad = int(
        np.ceil(-take.crop_boxes[0, 0] * 256 / (take.crop_boxes[0, 2] - take.crop_boxes[0, 0]))
    )
    assert (images[0, :, : max(pad - 1, 0)] == 0).all()


def test_rerunning_over_a_take_of_an_earlier_version_keeps_its_overrides(clip, tmp_path):
    video, _ = clip
    out = tmp_path / "old.fpctake"
    preprocess_haar(video, out)
    meta = json.loads((out / "take.json").read_text())
    for key in ("checksum", "arrays"):
        del meta[key]
    meta["version"] = 1  # as an FPC before checksums wrote it
    meta["overrides"] = {"crop": [10.0, 10.0, 90.0, 90.0]}
    (out / "take.json").write_text(json.dumps(meta))
    with pytest.raises(FormatError, match="fpc-take version 1 is not supported.*fpc preprocess"):
        Take.open(out)
    take = preprocess_haar(video, out)
    assert take.meta["version"] == 2 and take.overrides["crop"] == [10.0, 10.0, 90.0, 90.0]


def test_the_resume_file_is_saved_often_while_cheap_and_rarely_when_large():
    assert not save_due(1.9, 0.01)  # at least two seconds apart
    assert save_due(2.1, 0.01)
    assert not save_due(5.0, 0.7)  # a 0.7 s save waits 7 s: 10 % of the run at most
    assert save_due(7.1, 0.7)


def test_frame_buffer_grows_and_views_its_frames_without_copies():
    from fpc.core.take.preprocess import FrameBuffer

    buf = FrameBuffer((2, 3), np.float32, capacity=0)  # at least 16 frames of room
    for t in range(40):  # grown twice, by half each time
        buf.append(np.full((2, 3), t, np.float32))
    view = buf.view()
    assert len(buf) == 40 and view.shape == (40, 2, 3) and view.dtype == np.float32
    np.testing.assert_array_equal(view[:, 0, 0], np.arange(40))
    assert view.base is not None  # a view of the block, not a copy
    flags = FrameBuffer((), bool, capacity=4)
    flags.extend(np.array([True, False, True]))
    np.testing.assert_array_equal(flags.view(), [True, False, True])
    flags.extend(np.arange(40) % 2 == 0)  # past its room: grown to fit at once
    assert len(flags) == 43 and flags.view()[:3].tolist() == [True, False, True]
    assert flags.view()[3:].sum() == 20
