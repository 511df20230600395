"""Every command under bad input (issue 13): one ``fpc: error:`` line naming the file or
option and the fix, exit status 2, no traceback, and not one of the user's files changed.

One row per case of the issue, run in-process through ``main([...])`` on a small
workspace of real files: a take, a motion model, an encoder, a .blend, a text file.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from synthetic_media import _face_frame, preprocess_haar, write_take_video

from fpc.fpc_addon.cli import main as cli

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY_MOTION = [
    "--threads", "1", "--regions", "full", "--iterations", "1",
    "--set", "image_size=32", "--set", "kp_block_expansion=8", "--set", "kp_max_features=32",
    "--set", "dm_block_expansion=8", "--set", "dm_max_features=32", "--set", "dm_num_blocks=2",
    "--set", "gen_block_expansion=8", "--set", "gen_max_features=32",
    "--set", "gen_bottleneck_blocks=1",
]  # fmt: skip


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """The user's files: videos, a take, a dataset, a motion model, an encoder, a .blend,
    a text file and a folder."""
    pytest.importorskip("bpy")
    from fpc.core.motion.synthetic import write_synthetic_dataset

    root = tmp_path_factory.mktemp("bad_input")
    write_take_video(root / "v.avi")
    write_take_video(root / "other.avi", frames=10, blank=())
    preprocess_haar(root / "v.avi", root / "t.fpctake")
    write_take_video(root / "moved.avi")
    preprocess_haar(root / "moved.avi", root / "moved.fpctake")
    (root / "moved.avi").rename(root / "elsewhere.avi")
    write_synthetic_dataset(root / "ds", identities=2, samples=4, size=48)
    assert (
        cli.main(
            ["train-motion", "--data", str(root / "ds"), "--out", str(root / "mm.pt")] + TINY_MOTION
        )
        == 0
    )
    assert (root / "mm.pt.json").is_file()
    enc = ["train-expression", "--data", str(root / "ds"), "--out", str(root / "enc.pt")]
    assert cli.main([*enc, "--schedule-scale", "0.002"]) == 0
    assert cli.main(["sample-rig", "--out", str(root / "mywork.blend"), "--identities", "2"]) == 0
    shutil.copytree(root / "ds" / "images" / "00", root / "crops")
    (root / "crops" / "00001.png").write_bytes(b"\x89PNG\r\n\x1a\n damaged")
    (root / "notes.txt").write_text("my notes\n")
    (root / "notes.blend").write_text("not a blend at all\n")
    (root / "folder.npz").mkdir()
    (root / "folder.npz" / "keep.txt").write_text("keep\n")
    return root


def _snapshot(root: Path) -> dict[str, str]:
    """Every path under ``root`` -> SHA-256 of its bytes ("dir" for folders)."""
    out = {}
    for path in sorted(root.rglob("*")):
        key = str(path.relative_to(root))
        out[key] = "dir" if path.is_dir() else hashlib.sha256(path.read_bytes()).hexdigest()
    return out


# (case, argv with {ws} for the workspace, text the one error line must hold)
CASES = [
    # --- a user's file replaced without asking
    ("sample-rig over a .blend", ["sample-rig", "--out", "{ws}/mywork.blend"],
     "mywork.blend: a .blend file exists; pass --overwrite to replace it"),
    ("encoder over a motion model", ["train-expression", "--data", "{ws}/ds", "--out", "{ws}/mm.pt"],
     "mm.pt: exists and is a motion model, not an expression encoder"),
    ("encoder over a motion model, even with --overwrite",
     ["train-expression", "--data", "{ws}/ds", "--out", "{ws}/mm.pt", "--overwrite"],
     "mm.pt: exists and is a motion model, not an expression encoder"),
    ("encoder over an encoder", ["train-expression", "--data", "{ws}/ds", "--out", "{ws}/enc.pt"],
     "enc.pt: an expression encoder exists; pass --overwrite to replace it"),
    ("keypoints into a take", ["keypoints", "--model", "{ws}/mm.pt", "--take", "{ws}/t.fpctake",
                               "--out", "{ws}/t.fpctake/take.npz"],
     "exists and is part of a take (.fpctake folder)"),
    ("solve onto a text file", ["solve", "--blend", "{ws}/mywork.blend", "--take", "{ws}/t.fpctake",
                                "--encoder", "{ws}/enc.pt", "--out", "{ws}/notes.txt"],
     "--out {ws}/notes.txt: the output must be a .blend file (ending in .blend)"),
    ("solve onto a text file named .blend",
     ["solve", "--blend", "{ws}/mywork.blend", "--take", "{ws}/t.fpctake", "--encoder",
      "{ws}/enc.pt", "--out", "{ws}/notes.blend", "--overwrite"],
     "notes.blend: exists and is a file of another kind, not a .blend file"),
    ("solve weights onto a .blend", ["solve", "--blend", "{ws}/mywork.blend", "--take",
                                     "{ws}/t.fpctake", "--encoder", "{ws}/enc.pt", "--out",
                                     "{ws}/new.blend", "--json", "{ws}/mywork.blend"],
     "--json {ws}/mywork.blend: the output must be a weights JSON file"),
    ("preprocess onto a take of another video",
     ["preprocess", "--detector", "haar", "--video", "{ws}/other.avi", "--out", "{ws}/t.fpctake"],
     "t.fpctake: is a take of another video"),
    ("preprocess onto the motion model",
     ["preprocess", "--detector", "haar", "--video", "{ws}/other.avi", "--out", "{ws}/mm.pt"],
     "mm.pt: exists and is a motion model, not a folder"),
    ("train-motion onto an encoder", ["train-motion", "--data", "{ws}/ds", "--out", "{ws}/enc.pt"],
     "enc.pt: exists and is an expression encoder, not a motion model"),
    ("render-dataset --overwrite among the user's files",
     ["render-dataset", "--blend", "{ws}/mywork.blend", "--out", "{ws}/crops", "--samples", "1",
      "--overwrite"],
     "crops: exists and is a folder with other files, not a rendered dataset; FPC does not"),
    ("render-dataset onto the take", ["render-dataset", "--blend", "{ws}/mywork.blend", "--out",
                                      "{ws}/t.fpctake", "--samples", "1", "--overwrite"],
     "t.fpctake: exists and is a take (.fpctake folder), not a rendered dataset"),
    ("capture onto a .blend", ["capture", "--blend", "{ws}/mywork.blend", "--video", "{ws}/v.avi",
                               "--out", "{ws}/mywork.blend"],
     "mywork.blend: a .blend file exists; pass --overwrite to replace it"),
    ("capture's take onto the motion model",
     ["capture", "--blend", "{ws}/mywork.blend", "--video", "{ws}/v.avi", "--json", "{ws}/w.json",
      "--take", "{ws}/mm.pt", "--overwrite"],
     "--take {ws}/mm.pt: exists and is a motion model, not a folder"),
    ("capture's take of another video",
     ["capture", "--blend", "{ws}/mywork.blend", "--video", "{ws}/other.avi", "--json",
      "{ws}/w.json", "--take", "{ws}/t.fpctake"],
     "--take {ws}/t.fpctake: is a take of another video; pass --overwrite to replace it"),
    ("solve-prepare into the take", ["solve-prepare", "--take", "{ws}/t.fpctake", "--encoder",
                                     "{ws}/enc.pt", "--out", "{ws}/t.fpctake"],
     "t.fpctake: exists and is a take (.fpctake folder), not a solve-inputs folder"),
    ("demo into the dataset", ["demo", "--out", "{ws}/ds"],
     "ds: exists and is a rendered dataset, not a demo output folder"),
    ("contact sheet onto the take's video",
     ["preprocess", "--detector", "haar", "--video", "{ws}/v.avi", "--out", "{ws}/t.fpctake",
      "--sheet", "{ws}/v.avi"],
     "--sheet {ws}/v.avi: the output must be a PNG image (ending in .png)"),
    # --- an existing folder where a file is expected
    ("keypoints onto a folder", ["keypoints", "--model", "{ws}/mm.pt", "--take", "{ws}/t.fpctake",
                                 "--out", "{ws}/folder.npz"],
     "folder.npz: is a folder; pass a file name such as"),
    ("encoder onto a folder", ["train-expression", "--data", "{ws}/ds", "--out", "{ws}/ds"],
     "--out {ws}/ds: is a folder; pass a file name such as"),
    ("sample-rig onto a folder", ["sample-rig", "--out", "{ws}/ds"], "ds: is a folder"),
    ("output under a file", ["sample-rig", "--out", "{ws}/notes.txt/x.blend"],
     "cannot write into {ws}/notes.txt: it is a file, not a folder"),
    # --- inputs that moved or do not exist
    ("video moved after preprocessing",
     ["keypoints", "--model", "{ws}/mm.pt", "--take", "{ws}/moved.fpctake", "--out", "{ws}/k.npz"],
     "moved.avi is missing; put it back or re-run `fpc preprocess --video NEW_PATH`"),
    ("--blend is a text file", ["render-dataset", "--blend", "{ws}/notes.txt", "--out", "{ws}/d2"],
     "notes.txt: not a .blend file (a file of another kind); check the --blend path"),
    ("a damaged image to keypoints", ["keypoints", "--model", "{ws}/mm.pt", "--images",
                                      "{ws}/crops", "--out", "{ws}/k.npz"],
     "crops/00001.png: not a readable image"),
    ("motion model missing", ["train-expression", "--data", "{ws}/ds", "--features", "motion",
                              "{ws}/nothing.pt", "--out", "{ws}/new.pt"],
     "nothing.pt: motion model not found"),
    # --- numbers out of range, not finite, not whole
    ("--iterations 0", ["train-motion", "--data", "{ws}/ds", "--out", "{ws}/m2.pt", "--iterations", "0"],
     "argument --iterations: 0 is out of range: use an integer in [1, 100000000]"),
    ("--iterations 1.5", ["train-motion", "--data", "{ws}/ds", "--out", "{ws}/m2.pt",
                          "--iterations", "1.5"],
     "argument --iterations: '1.5' is not an integer in [1, 100000000]"),
    ("--sigma-upper -1", ["solve", "--take", "{ws}/t.fpctake", "--encoder", "{ws}/enc.pt",
                          "--out", "{ws}/s.blend", "--sigma-upper", "-1"],
     "argument --sigma-upper: -1 is out of range: use a number in [0, 1000000]"),
    ("--sigma-upper nan", ["solve", "--take", "{ws}/t.fpctake", "--encoder", "{ws}/enc.pt",
                           "--out", "{ws}/s.blend", "--sigma-upper", "nan"],
     "argument --sigma-upper: 'nan' is not a number in [0, 1000000]"),
    ("--per-second 0", ["solve", "--take", "{ws}/t.fpctake", "--encoder", "{ws}/enc.pt",
                        "--out", "{ws}/s.blend", "--per-second", "0"],
     "argument --per-second: 0 is out of range: use a number in (0, 100]"),
    ("--fps 0 (preprocess)", ["preprocess", "--video", "{ws}/v.avi", "--out", "{ws}/n.fpctake",
                              "--fps", "0"],
     "argument --fps: 0 is out of range: use a number in (0, 1000]"),
    ("--fps -1 (solve)", ["solve", "--take", "{ws}/t.fpctake", "--encoder", "{ws}/enc.pt",
                          "--out", "{ws}/s.blend", "--fps", "-1"],
     "argument --fps: -1 is out of range"),
    ("--seed -1", ["train-expression", "--data", "{ws}/ds", "--out", "{ws}/e2.pt", "--seed", "-1"],
     "argument --seed: -1 is out of range: use an integer in [0, 4294967295]"),
    ("--margin 1e9", ["preprocess", "--video", "{ws}/v.avi", "--out", "{ws}/n.fpctake",
                      "--margin", "1e9"],
     "argument --margin: 1e9 is out of range: use a number in [0, 64]"),
    ("--margin inf (override)", ["take-override", "--take", "{ws}/t.fpctake", "--margin", "inf"],
     "argument --margin: 'inf' is not a number in [0, 64]"),
    ("--identities 100000", ["sample-rig", "--out", "{ws}/big.blend", "--identities", "100000"],
     "argument --identities: 100000 is out of range: use an integer in [1, 64]"),
    ("--samples 0", ["render-dataset", "--out", "{ws}/d2", "--samples", "0"],
     "argument --samples: 0 is out of range"),
    ("--noise 2", ["render-dataset", "--out", "{ws}/d2", "--noise", "2"],
     "argument --noise: 2 is out of range: use a number in [0, 1]"),
    ("--batch-size 0", ["keypoints", "--model", "{ws}/mm.pt", "--take", "{ws}/t.fpctake",
                        "--out", "{ws}/k.npz", "--batch-size", "0"],
     "argument --batch-size: 0 is out of range"),
    ("--device foo", ["train-motion", "--data", "{ws}/ds", "--out", "{ws}/m2.pt", "--device", "foo"],
     "argument --device: 'foo' is not a device; use auto, cpu, cuda, cuda:N or mps"),
    ("--set image_size=abc", ["train-motion", "--data", "{ws}/ds", "--out", "{ws}/m2.pt",
                              "--set", "image_size=abc"],
     "--set image_size=abc: must be a whole number 16 to 1024"),
    ("--set lr=nan", ["train-motion", "--data", "{ws}/ds", "--out", "{ws}/m2.pt", "--set", "lr=NaN"],
     "--set lr=NaN: must be a finite number >= 0"),
    ("--set batch_size=100000", ["train-motion", "--data", "{ws}/ds", "--out", "{ws}/m2.pt",
                                 "--set", "batch_size=100000"],
     "--set batch_size=100000: must be a whole number 1 to 1024"),
    ("--set temperature=0", ["train-motion", "--data", "{ws}/ds", "--out", "{ws}/m2.pt",
                             "--set", "temperature=0"],
     "--set temperature=0: must be above 0"),
    ("--perceptual vgg19 without weights", ["train-motion", "--data", "{ws}/ds", "--out",
                                            "{ws}/m2.pt", "--perceptual", "vgg19"],
     "--perceptual vgg19 needs --vgg-weights FILE"),
    ("--vgg-weights a text file", ["train-motion", "--data", "{ws}/ds", "--out", "{ws}/m2.pt",
                                   "--vgg-weights", "{ws}/notes.txt"],
     "--vgg-weights {ws}/notes.txt: not a torch weights file"),
    ("--set unknown", ["train-motion", "--data", "{ws}/ds", "--out", "{ws}/m2.pt", "--set", "nope=1"],
     "--set nope: not a motion-model setting"),
    # --- take overrides checked against the video
    ("crop outside the video", ["take-override", "--take", "{ws}/t.fpctake", "--crop", "5000",
                                "5000", "6000", "6000"],
     "the box lies mostly outside the video frame (0 0 160 160 px)"),
    ("crop nan", ["take-override", "--take", "{ws}/t.fpctake", "--crop", "nan", "0", "50", "50"],
     "argument --crop: 'nan' is not a finite number"),
    ("mask with NaN", ["take-override", "--take", "{ws}/t.fpctake", "--mask", "mouth",
                       "nan,1;20,30;40,5"],
     "mask override for mouth: every point must be a finite x,y in the crop (0 to 256 px)"),
    ("mask outside the crop", ["take-override", "--take", "{ws}/t.fpctake", "--mask", "mouth",
                               "0,0;900,0;0,900"],
     "mask override for mouth: every point must be a finite x,y in the crop"),
    ("--clear-mask nose", ["take-override", "--take", "{ws}/t.fpctake", "--clear-mask", "nose"],
     "mask override: unknown region 'nose'; use one of"),
    ("--mask nose", ["take-override", "--take", "{ws}/t.fpctake", "--mask", "nose", "1,1;9,1;1,9"],
     "mask override: unknown region 'nose'; use one of"),
]  # fmt: skip


@pytest.mark.parametrize(("argv", "message"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_refused_in_one_line_and_changes_nothing(ws, capsys, argv, message):
    before = _snapshot(ws)
    capsys.readouterr()
    code = cli.main([a.format(ws=ws) for a in argv])
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("fpc: error:")]
    assert code == 2, err
    assert len(errors) == 1 and message.format(ws=ws) in errors[0], err
    assert "Traceback" not in err
    assert _snapshot(ws) == before  # nothing changed, nothing left behind


def test_replacing_needs_overwrite_keeps_a_blend1_and_drops_stale_sidecars(ws, tmp_path, capsys):
    """The same kind is replaced with --overwrite: a .blend keeps Blender's backup, and an
    encoder written where a deleted motion model's summary is left takes that away."""
    blend = tmp_path / "work.blend"
    shutil.copy(ws / "mywork.blend", blend)
    old = blend.read_bytes()
    assert cli.main(["sample-rig", "--out", str(blend), "--identities", "2", "--seed", "3"]) == 2
    assert cli.main(["sample-rig", "--out", str(blend), "--identities", "2", "--overwrite"]) == 0
    assert (tmp_path / "work.blend1").read_bytes() == old
    assert blend.read_bytes()[:4] == old[:4] and blend.read_bytes() != old

    shutil.copy(ws / "mm.pt.json", tmp_path / "gone.pt.json")  # its model was deleted
    out = tmp_path / "gone.pt"
    argv = ["train-expression", "--data", str(ws / "ds"), "--out", str(out)]
    assert cli.main([*argv, "--schedule-scale", "0.002"]) == 0
    assert out.is_file() and not (tmp_path / "gone.pt.json").exists()


def test_a_take_of_another_video_is_replaced_clean_with_overwrite(ws, tmp_path, capsys):
    from fpc.core.take.preprocess import set_overrides
    from fpc.core.take.store import Take

    take = tmp_path / "t.fpctake"
    preprocess_haar(ws / "v.avi", take)
    set_overrides(
        take, crop=[20, 20, 140, 140], masks={"mouth": [[90, 150], [170, 150], [130, 210]]}
    )
    argv = ["preprocess", "--detector", "haar", "--video", str(ws / "v.avi"), "--out", str(take)]
    assert cli.main(argv) == 0  # the same video: re-run, overrides kept
    assert Take.open(take).overrides["crop"] == [20.0, 20.0, 140.0, 140.0]
    other = [
        "preprocess",
        "--detector",
        "haar",
        "--video",
        str(ws / "other.avi"),
        "--out",
        str(take),
    ]
    assert cli.main(other) == 2
    assert "pass --overwrite to replace it" in capsys.readouterr().err
    assert cli.main([*other, "--overwrite"]) == 0
    new = Take.open(take)
    assert new.frame_count == 10 and "crop" not in new.overrides and not new.overrides.get("masks")
    # a moved copy of the video is the same video (its fingerprint), overrides stay
    set_overrides(take, crop=[10, 10, 150, 150])
    shutil.copy(ws / "other.avi", tmp_path / "renamed.avi")
    again = ["preprocess", "--detector", "haar", "--video", str(tmp_path / "renamed.avi")]
    assert cli.main([*again, "--out", str(take)]) == 0
    assert Take.open(take).overrides["crop"] == [10.0, 10.0, 150.0, 150.0]


def test_a_damaged_take_is_set_aside_and_made_again(ws, tmp_path, capsys):
    take = tmp_path / "t.fpctake"
    shutil.copytree(ws / "t.fpctake", take)
    (take / "take.json").write_text('{"format": "fpc-ta')
    argv = ["preprocess", "--detector", "haar", "--video", str(ws / "v.avi"), "--out", str(take)]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert f"fpc: warning: {take / 'take.json'}: damaged" in err and "overrides are lost" in err
    assert (take / "take.json.damaged").read_text() == '{"format": "fpc-ta'
    from fpc.core.take.store import Take

    assert Take.open(take).frame_count == 16


def test_corrupt_image_in_a_sequence_leaves_no_take_folder(ws, tmp_path, capsys):
    import cv2

    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(5):
        cv2.imwrite(str(frames / f"f_{i:03d}.png"), _face_frame(i)[0][:, :, ::-1])
    (frames / "f_003.png").write_bytes(b"\x89PNG\r\n\x1a\n damaged")
    out = tmp_path / "seq.fpctake"
    argv = ["preprocess", "--detector", "haar", "--video", str(frames), "--out", str(out)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "f_003.png: cannot read this image (frame 3 of 5 in the sequence" in err
    assert "replace or remove it" in err and "Traceback" not in err
    assert not out.exists()


def test_truncated_video_is_reported_and_recorded(ws, tmp_path, capsys):
    from fpc.core.take.store import Take

    short = tmp_path / "short.avi"
    short.write_bytes((ws / "v.avi").read_bytes()[:20000])
    out = tmp_path / "short.fpctake"
    argv = ["preprocess", "--detector", "haar", "--video", str(short), "--out", str(out)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    take = Take.open(out)
    assert take.meta["frames_claimed"] == 16 and take.frame_count < 16
    assert f"note: {short}: the container claims 16 frames but only {take.frame_count} could" in (
        printed
    )
    assert "the take has the frames read" in take.meta["video_note"]
    full = Take.open(ws / "t.fpctake")
    assert "video_note" not in full.meta and "frames_claimed" not in full.meta
    # later commands say so too
    model = ["train-motion", "--takes", str(out), "--out", str(tmp_path / "m.pt"), *TINY_MOTION]
    assert cli.main(model) == 0
    assert f"train-motion: note: {out}: {short}: the container claims 16" in capsys.readouterr().out


def test_a_percent_in_a_video_name_is_a_file_not_a_pattern(ws, tmp_path, capsys):
    from fpc.core.take.store import Take

    video = tmp_path / "50%_speed.avi"
    shutil.copy(ws / "v.avi", video)
    out = tmp_path / "speed.fpctake"
    argv = ["preprocess", "--detector", "haar", "--video", str(video), "--out", str(out)]
    assert cli.main(argv) == 0
    assert Take.open(out).frame_count == 16


def test_operating_system_errors_are_one_line(ws, tmp_path, monkeypatch, capsys):
    """A full disk, a read-only folder or a permission problem met while writing: the path
    from the error and the fix, status 2; --debug adds the traceback."""
    import errno

    from fpc.core.common import fileio, outputs

    def full_disk(path, write):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(fileio, "atomic_write", full_disk)
    sheet = tmp_path / "sheet.png"
    take = tmp_path / "full.fpctake"
    argv = ["preprocess", "--detector", "haar", "--video", str(ws / "v.avi"), "--out", str(take)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "take.npz: no space left on the disk; free some space or choose another folder" in err
    assert "Traceback" not in err
    assert cli.main(["--debug", *argv, "--sheet", str(sheet)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1].startswith("fpc: error:")

    full = shutil.disk_usage(tmp_path)._replace(free=1000)
    monkeypatch.setattr(outputs.shutil, "disk_usage", lambda _: full)
    out = tmp_path / "m.pt"
    argv = ["train-motion", "--data", str(ws / "ds"), "--out", str(out)]
    assert cli.main(argv) == 2  # a full disk is met before the training
    assert f"--out {out}: needs about 4 MB but {tmp_path} has 1 kB free" in capsys.readouterr().err
    monkeypatch.undo()

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(outputs.tempfile, "mkstemp", read_only)
    out = tmp_path / "enc.pt"
    argv = ["train-expression", "--data", str(ws / "ds"), "--out", str(out)]
    assert cli.main(argv) == 2  # refused before the training, not after it
    err = capsys.readouterr().err
    assert f"--out {out}: cannot write into {tmp_path} (read-only file system)" in err
    assert not out.exists()


def test_the_console_script_prints_no_traceback(ws, tmp_path):
    """The real entry point (a subprocess, once; what background jobs run): one line on
    stderr, status 2."""
    result = subprocess.run(
        [sys.executable, "-m", "fpc.fpc_addon.cli"]
        + ["take-override", "--take", str(ws / "t.fpctake"), "--clear-mask", "nose"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "fpc: error: mask override: unknown region 'nose'; use one of mouth, left_eye, "
        "right_eye, face"
    ]


@pytest.mark.parametrize(
    ("error", "line"),
    [
        (OSError(28, "No space left on device", "/d/enc.pt"),
         "/d/enc.pt: no space left on the disk; free some space or choose another folder"),
        (PermissionError(13, "Permission denied", "/d/x.blend"),
         "/d/x.blend: permission denied; choose a folder you can write to"),
        (OSError(30, "Read-only file system", "/ro/t.fpctake"),
         "/ro/t.fpctake: the folder is read-only; choose a writable folder"),
        (IsADirectoryError(21, "Is a directory", "/d/out"),
         "/d/out: is a folder where a file is expected; pass a file name"),
        (OSError(28, "No space left on device"),
         "no space left on the disk; free some space"),
        (OSError(5, "Input/output error", "/d/v.mp4"),
         "/d/v.mp4: Input/output error; check the path, the permissions and the free space"),
    ],
)  # fmt: skip
def test_os_errors_name_the_path_and_the_fix(error, line):
    assert cli.os_error_message(error).startswith(line)
