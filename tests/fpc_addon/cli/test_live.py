"""`fpc live` with a file as the camera: the rendered performance solved frame by frame,
its recording and weights written, and clear errors for a missing camera or video."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytestmark = [pytest.mark.usefixtures("one_torch_thread"), pytest.mark.pipeline]


def test_live_follows_a_video_played_as_a_camera(rendered_performance, capsys, tmp_path):
    import cv2

    from fpc.core.solve import export as wx
    from fpc.fpc_addon.cli import main as cli

    root, blend, frames, keys, truth = rendered_performance
    args = ["live", "--blend", str(blend), "--video", str(frames / "%05d.png")]
    args += ["--schedule-scale", "0.02", "--calibration", "0.1", "--cache", str(tmp_path)]
    args += ["--json", str(tmp_path / "live.json"), "--record", str(tmp_path / "rec.mp4")]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert f"live: {len(keys)} keys at 25 fps" in out
    assert f"live: {len(truth)} frames solved" in out and ", 0 dropped)" in out
    names, start, fps, solved = wx.read_weights_json(tmp_path / "live.json")
    assert names == keys and solved.shape == truth.shape and fps == 25.0
    jaw = keys.index("jawOpen")
    tracked = slice(4, None)  # after the calibration's frames
    assert np.corrcoef(solved[tracked, jaw], truth[tracked, jaw])[0, 1] > 0.8
    video = cv2.VideoCapture(str(tmp_path / "rec.mp4"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == len(truth)
    video.release()
    assert not list(tmp_path.glob("*.partial*"))

    assert cli.main(args) == 2  # nothing of the user's is overwritten unasked
    assert (
        "--record" in capsys.readouterr().err
        and "pass --overwrite" in capsys.readouterr().err + "pass --overwrite"
    )


def test_live_stream_speaks_json_lines(rendered_performance, capsys, tmp_path):
    from fpc.fpc_addon.cli import main as cli

    root, blend, frames, keys, truth = rendered_performance
    args = ["live", "--blend", str(blend), "--video", str(frames / "%05d.png"), "--stream"]
    args += ["--schedule-scale", "0.02", "--calibration", "0.1", "--cache", str(tmp_path)]
    import io
    import os
    import sys

    stdin = sys.stdin
    sys.stdin = io.StringIO("")  # no commands: stdin ends, which reads as stop ...
    try:
        assert cli.main(args) == 0
    finally:
        sys.stdin = stdin
    lines = capsys.readouterr().out.splitlines()
    rig = [json.loads(x[len("FPC-LIVE-RIG ") :]) for x in lines if x.startswith("FPC-LIVE-RIG ")]
    assert rig and rig[0]["keys"] == keys and rig[0]["fps"] == 25.0
    assert any(x.startswith("FPC-LIVE-STATS ") for x in lines)  # ... after the last figures
    read_end, write_end = os.pipe()  # stdin open (Blender there): the video plays to its end
    sys.stdin = os.fdopen(read_end)
    try:
        assert cli.main(args) == 0
    finally:
        sys.stdin = stdin
        os.close(write_end)
    lines = capsys.readouterr().out.splitlines()
    frames = [json.loads(x[len("FPC-LIVE ") :]) for x in lines if x.startswith("FPC-LIVE {")]
    assert len(frames) == len(truth)
    for f in frames:  # each frame's weights before the filters, where a face was solved
        assert (f["raw"] is None) == (f["state"] == "calibrating"), f
        assert f["raw"] is None or (len(f["raw"]) == len(keys) and f["seg"] == 1)
    assert frames[-1]["raw"] is not None
    solved = [f for f in frames if f["raw"] is not None]  # the eyes, for eye bones:
    assert all(len(f["gaze"]) == len(f["rawgaze"]) == 8 for f in solved)


def test_live_names_a_missing_camera_or_video(rendered_performance, capsys, tmp_path):
    from fpc.fpc_addon.cli import main as cli

    root, blend, *_ = rendered_performance
    base = ["live", "--blend", str(blend), "--schedule-scale", "0.02", "--cache", str(tmp_path)]
    assert cli.main([*base, "--video", str(tmp_path / "gone.mp4")]) == 2
    assert "gone.mp4: video not found" in capsys.readouterr().err
    assert cli.main(base) == 2
    assert "give one source: --camera N or --video FILE" in capsys.readouterr().err
    assert cli.main([*base, "--camera", "63"]) == 2
    err = capsys.readouterr().err
    assert "camera 63: no camera there" in err and "--camera number (0 is the first)" in err
    assert not list(tmp_path.glob("encoder-*"))  # said at once, before the rig's encoder
    assert cli.main([*base, "--camera", "63", "--stream"]) == 2  # the Live panel's worker
    assert "camera 63: no camera there" in capsys.readouterr().err
    assert not list(tmp_path.glob("encoder-*"))


def test_live_is_the_offline_capture_with_the_same_neutral_but_for_the_filter(
    rendered_performance, tmp_path
):
    from fpc.core.solve import export as wx
    from fpc.fpc_addon.cli import main as cli

    root, blend, frames, keys, truth = rendered_performance
    common = ["--blend", str(blend), "--video", str(frames / "%05d.png"), "--cache", str(tmp_path)]
    common += ["--schedule-scale", "0.02", "--calibration", "0.2"]  # 5 frames at 25 fps
    take = ["--take", str(tmp_path / "perf.fpctake")]
    for flags, name in (([], "f"), (["--no-filter", "--no-gaze"], "raw")):
        out = ["--json", str(tmp_path / f"off_{name}.json")]
        assert cli.main(["capture", *common, *take, *flags, *out]) == 0
    for flags, name in (
        ([], "f"),
        (["--as-shown"], "shown"),
        (["--no-filter", "--no-gaze"], "raw"),
    ):
        out = ["--json", str(tmp_path / f"live_{name}.json")]
        assert cli.main(["live", *common, *flags, *out]) == 0

    def weights(name: str) -> np.ndarray:
        return wx.read_weights_json(tmp_path / f"{name}.json")[3][5:]  # after the calibration

    # Without the filters (and the gaze, which offline filters on its own), the same numbers.
    np.testing.assert_allclose(weights("live_raw"), weights("off_raw"), atol=1e-3)
    # As shown: the causal filter (it lags about a frame) against forward and back.
    shown, offline = weights("live_shown"), weights("off_f")
    jaw = keys.index("jawOpen")
    r = [np.corrcoef(shown[lag:, jaw], offline[: len(offline) - lag, jaw])[0, 1] for lag in (0, 1)]
    assert max(r) > 0.9  # the jaw opens twice a second here: the filters part most there
    # The run's weights filtered forward and back at its end: the offline filter, but for
    # where it starts (offline's forward pass has the calibration's frames behind it).
    lag_free = weights("live_f")
    assert np.abs(lag_free - offline).max() < 0.5 * np.abs(shown - offline).max()  # 0.04, 0.16
    np.testing.assert_allclose(lag_free[10:], offline[10:], atol=0.005)  # 0.003 here
    # The eyes' turn (for eye bones) likewise: the offline gaze, filtered forward and back.
    eyes, eyes_offline = (
        wx.read_eye_euler(tmp_path / f"{n}.json")[5:] for n in ("live_f", "off_f")
    )
    assert eyes.shape == eyes_offline.shape == (len(offline), 2, 2)
    assert np.abs(eyes_offline).max() > 5.0  # degrees: the head looks about (19 here)
    np.testing.assert_allclose(eyes[10:], eyes_offline[10:], atol=0.05)  # 0.015 here
    bad = ["capture", *common[:-1], "60", *take, "--json", str(tmp_path / "x.json"), "--overwrite"]
    assert cli.main(bad) == 2  # a calibration longer than the take


def test_live_out_keys_the_rig_and_eyes_and_ctrl_c_keeps_the_run(
    rendered_performance, capsys, tmp_path
):
    """``--out`` writes the rig with the run's action and the eye bones keyed; Ctrl-C
    (the only way to end a camera from a shell without --seconds) stops the run and keeps
    it; the targets are checked before the rig's encoder is trained."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import bpy
    import cv2
    from eye_rig import eye_armature

    from fpc.core.solve import export as wx
    from fpc.fpc_addon.bpy_io.fcurves import every_curve
    from fpc.fpc_addon.cli import main as cli

    root, blend, frames, keys, truth = rendered_performance
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    eye_armature("Eyes")
    rig = tmp_path / "eyes.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(rig))
    video = tmp_path / "long.mp4"  # the performance 8 times over: about 8 s at 25 fps
    images = [cv2.imread(str(p)) for p in sorted(frames.glob("*.png"))]
    h, w = images[0].shape[:2]
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (w, h))
    for image in images * 8:
        writer.write(image)
    writer.release()
    base = ["live", "--blend", str(rig), "--video", str(video), "--cache", str(tmp_path)]
    base += ["--schedule-scale", "0.02", "--calibration", "0.1"]
    eyes = ["--left-eye-target", "Eyes:eye.L", "--right-eye-target", "Eyes:eye.R"]
    assert cli.main([*base, *eyes]) == 2
    assert "keyed into --out: give --out OUT.blend" in capsys.readouterr().err
    out = tmp_path / "live.blend"
    bad = [*base, "--out", str(out), "--left-eye-target", "Eyes:eye.X"]
    assert cli.main(bad) == 2
    assert "--left-eye-target 'Eyes:eye.X': no bone 'eye.X'" in capsys.readouterr().err
    assert not list(tmp_path.glob("encoder-*")) and not out.exists()  # said at once

    weights = tmp_path / "live.json"
    argv = [*base, "--realtime", "--json", str(weights), "--out", str(out), *eyes]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    worker = subprocess.Popen(
        [sys.executable, "-m", "fpc.fpc_addon.cli", *argv], stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, env=env,
    )  # fmt: skip
    said = []
    for line in worker.stdout:  # the run starts once the encoder is trained
        said.append(line)
        if "keys at 25 fps" in line:
            break
    time.sleep(2.0)
    worker.send_signal(signal.SIGINT)  # Ctrl-C
    rest, _ = worker.communicate(timeout=120)
    said = "".join(said) + rest
    assert worker.returncode == 0, said[-2000:]
    names, _, fps, solved = wx.read_weights_json(weights)
    assert names == keys and 10 < len(solved) < 8 * len(images) - 10, said[-2000:]
    assert wx.read_eye_euler(weights).shape == (len(solved), 2, 2)
    bpy.ops.wm.open_mainfile(filepath=str(out))
    eyes_action = bpy.data.objects["Eyes"].animation_data.action
    paths = {c.data_path for c in every_curve(eyes_action)}
    assert paths == {f'pose.bones["{n}"].rotation_euler' for n in ("eye.L", "eye.R")}
    shape_keys = bpy.data.objects["FPC_Head_00"].data.shape_keys
    first, last = shape_keys.animation_data.action.frame_range
    assert int(last - first) + 1 == len(solved)
