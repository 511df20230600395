"""The output policy: kinds told apart by their headers, other kinds refused, the same kind
replaced only when asked, writability and space checked first, .blend1 backups."""

from __future__ import annotations

import errno
import shutil

import numpy as np
import pytest

from fpc.core.common import fileio, outputs
from fpc.core.common.images import write_png
from fpc.core.common.outputs import OutputError, check_output, identify


@pytest.fixture
def files(tmp_path):
    """One real file of each kind, written by FPC's own writers."""
    from fpc.core.motion.checkpoint import save_checkpoint
    from fpc.core.motion.synthetic import write_synthetic_dataset
    from fpc.core.solve import export as wx
    from fpc.core.solve import keyframes as kf

    keys = ["jawOpen", "eyeBlink_L"]
    weights = np.zeros((3, 2), np.float32)
    made = {
        "csv": wx.write_weights_csv(tmp_path / "w.csv", keys, weights),
        "json": wx.write_weights_json(tmp_path / "w.json", keys, weights),
        "keyframes": kf.save_keyframes(tmp_path / "k.json", keys, []),
        "png": write_png(tmp_path / "s.png", np.zeros((4, 4, 3), np.uint8)),
        "model": save_checkpoint(tmp_path / "m.pt", {"iteration": 0}),
        "npz": fileio.atomic_save_npz(tmp_path / "a.npz", x=np.zeros(2)),
        "keypoints": fileio.atomic_save_npz(
            tmp_path / "kp.npz", format=np.array("fpc-motion-keypoints"), x=np.zeros(2)
        ),
        "text": fileio.atomic_write_text(tmp_path / "notes.txt", "notes\n"),
        "blend": fileio.atomic_write_bytes(tmp_path / "r.blend", b"BLENDER-v500" + bytes(64)),
    }
    write_synthetic_dataset(tmp_path / "ds", identities=2, samples=1, size=16)
    made["dataset"] = tmp_path / "ds"
    (tmp_path / "empty").mkdir()
    made["empty"] = tmp_path / "empty"
    return made


def test_identify_tells_the_kinds_apart(files, tmp_path):
    tags = {name: identify(path) for name, path in files.items()}
    assert tags == {
        "csv": "fpc-weights-csv",
        "json": "fpc-weights",
        "keyframes": "fpc-keyframes",
        "png": "png",
        "model": "fpc-motion-model",
        "npz": "npz",
        "keypoints": "fpc-motion-keypoints",
        "text": "file",
        "blend": "blend",
        "dataset": "fpc-dataset",
        "empty": "empty folder",
    }
    assert identify(tmp_path / "nothing") == "missing"
    assert outputs.describe(files["dataset"] / "poses.npy") == (
        f"part of a rendered dataset {files['dataset']}"
    )


def test_another_kind_is_refused_even_with_overwrite(files):
    with pytest.raises(OutputError, match="exists and is a motion model, not an expression"):
        check_output(files["model"], outputs.ENCODER, overwrite=True)
    fake = fileio.atomic_write_text(files["text"].with_name("notes.blend"), "not a blend\n")
    with pytest.raises(OutputError, match="exists and is a file of another kind, not a .blend"):
        check_output(fake, outputs.BLEND, overwrite=True)
    with pytest.raises(OutputError, match="the output must be a .blend file .ending in .blend."):
        check_output(files["text"], outputs.BLEND)
    with pytest.raises(OutputError, match="exists and is an npz file of other arrays"):
        check_output(files["npz"], outputs.KEYPOINTS, overwrite=True)
    with pytest.raises(OutputError, match="is a folder; pass a file name such as"):
        check_output(files["dataset"], outputs.ENCODER)
    with pytest.raises(OutputError, match="exists and is a rendered dataset, not a take"):
        check_output(files["dataset"], outputs.TAKE, resume=True)
    with pytest.raises(OutputError, match="exists and is a PNG image, not a folder"):
        check_output(files["png"], outputs.DATASET, resume=True)


def test_the_same_kind_needs_overwrite_unless_the_job_resumes(files, tmp_path):
    with pytest.raises(OutputError, match=r"--csv .*w.csv: a weights CSV file exists; pass "):
        check_output(files["csv"], outputs.WEIGHTS_CSV, option="--csv")
    assert check_output(files["csv"], outputs.WEIGHTS_CSV, overwrite=True) == files["csv"]
    assert check_output(files["model"], outputs.MOTION_MODEL, resume=True) == files["model"]
    assert check_output(files["dataset"], outputs.DATASET, resume=True) == files["dataset"]
    assert check_output(files["empty"], outputs.TAKE) == files["empty"]
    (tmp_path / "blank.pt").touch()  # an empty file holds nothing to lose
    assert check_output(tmp_path / "blank.pt", outputs.ENCODER) == tmp_path / "blank.pt"
    own = tmp_path / "unfinished"
    own.mkdir()
    (own / "detect.partial.npz").write_bytes(b"x")
    with pytest.raises(OutputError, match="a folder with other files, not a take"):
        check_output(own, outputs.TAKE, resume=True)
    assert check_output(own, outputs.TAKE, resume=True, is_own=lambda p: True) == own


def test_writability_and_free_space_are_checked_first(files, tmp_path, monkeypatch):
    out = tmp_path / "new" / "deeper" / "enc.pt"
    assert check_output(out, outputs.ENCODER) == out and not out.parent.exists()
    with pytest.raises(OutputError, match=r"cannot write into .*notes.txt: it is a file"):
        check_output(files["text"] / "x.pt", outputs.ENCODER)
    with pytest.raises(OutputError, match=r"needs about 1000000000 MB but .* free; free some"):
        check_output(out, outputs.ENCODER, size_bytes=10**12 * 1000)

    with pytest.raises(OutputError, match=r"/dev/null: is a device or other special file"):
        check_output("/dev/null", outputs.ENCODER, overwrite=True)

    full = shutil.disk_usage(tmp_path)._replace(free=0)
    monkeypatch.setattr(outputs.shutil, "disk_usage", lambda _: full)
    with pytest.raises(OutputError, match=r"needs about 4 MB but .* has 0 kB free"):
        check_output(tmp_path / "m.pt", outputs.MOTION_MODEL, resume=True)  # the floor

    def refuse(*args, **kwargs):
        raise OSError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(outputs.tempfile, "mkstemp", refuse)
    with pytest.raises(OutputError, match=r"cannot write into .* \(permission denied\); choose"):
        check_output(out, outputs.ENCODER)


def test_blend_output_keeps_the_replaced_file_as_blend1(tmp_path):
    path = tmp_path / "scene.blend"
    with outputs.blend_output(path) as tmp:
        tmp.write_bytes(b"BLENDER first")
    assert path.read_bytes() == b"BLENDER first" and not outputs.backup_path(path).exists()
    with outputs.blend_output(path) as tmp:
        tmp.write_bytes(b"BLENDER second")
    assert path.read_bytes() == b"BLENDER second"
    assert (tmp_path / "scene.blend1").read_bytes() == b"BLENDER first"
    with pytest.raises(RuntimeError), outputs.blend_output(path) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("save failed")
    assert path.read_bytes() == b"BLENDER second"  # a failed save changes nothing
    assert (tmp_path / "scene.blend1").read_bytes() == b"BLENDER first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.blend", "scene.blend1"]


def test_sidecars_go_with_the_output_they_describe(files, tmp_path):
    from fpc.core.motion.status import status_path, write_status

    model = files["model"]
    write_status(model, {"iteration": 0})
    side = status_path(model)
    outputs.clear_stale_sidecars(model)  # the model is there: its summary stays
    assert side.is_file()
    model.unlink()
    fileio.atomic_write_bytes(model, b"")  # something else is written there now
    outputs.clear_stale_sidecars(model)
    assert not side.exists()
    write_status(model, {"iteration": 0})
    outputs.remove_sidecars(model, outputs.MOTION_MODEL)
    assert not side.exists()
