"""The dataset folder format (core.dataset): manifest, resume check, reader."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fpc.core.common import integrity
from fpc.core.common.fileio import DamagedFileError
from fpc.core.common.images import write_png
from fpc.core.rig.dataset import (
    DATASET_FORMAT,
    Dataset,
    DatasetError,
    make_manifest,
    manifest_differences,
)
from fpc.core.rig.poses import augment
from fpc.core.rig.spec import RigSpec

KEYS = ["browDown_L", "browDown_R", "jawOpen", "mouthSmile_L", "mouthSmile_R"]


def _manifest(samples: int = 3, seed: int = 0, size: int = 32, identities=("A", "B")):
    rig = RigSpec.from_names(KEYS)
    library = np.eye(len(KEYS), dtype=np.float32)
    poses, recipes = augment(library, rig, samples, seed=seed)
    manifest = make_manifest(
        rig,
        [{"name": n, "has_landmarks": True} for n in identities],
        size,
        "workbench",
        {
            "fx": 75.5,
            "fy": 75.5,
            "cx": size / 2,
            "cy": size / 2,
            "matrix_object": np.eye(4).tolist(),
        },
        {
            "source": "test",
            "pose_names": [f"p{i}" for i in range(5)],
            "weights_file": "library.npy",
        },
        seed,
        0.15,
        0.5,
        recipes,
    )
    return manifest, poses, library


def _finish(ds: Dataset, i: int, s: int, value: float = 1.0) -> None:
    write_png(ds.image_path(i, s), np.full((ds.image_size, ds.image_size, 3), 9, np.uint8))
    ds.write_sidecar(i, s, np.full((68, 2), value, np.float32))


def test_create_open_round_trip(tmp_path):
    manifest, poses, library = _manifest()
    Dataset.create(tmp_path / "ds", manifest, poses, library)
    ds = Dataset.open(tmp_path / "ds")
    assert ds.manifest["format"] == DATASET_FORMAT and ds.manifest["version"] == 2
    assert ds.rig.key_names == KEYS
    assert ds.rig.mirror_pairs() == [("browDown_L", "browDown_R"), ("mouthSmile_L", "mouthSmile_R")]
    assert ds.rig.halves == ["upper", "upper", "lower", "lower", "lower"]
    assert ds.identities == ["A", "B"]
    assert ds.image_size == 32 and ds.num_samples == 3
    np.testing.assert_array_equal(ds.poses, poses)
    np.testing.assert_array_equal(ds.library_weights(), library)
    assert set(ds.manifest["samples"][0]) == {"upper", "lower", "mirror_upper", "mirror_lower"}
    assert ds.image_path(1, 2) == tmp_path / "ds" / "images" / "01" / "00002.png"
    with pytest.raises(IndexError, match="sample 3 out of range"):
        ds.image_path(0, 3)


def test_missing_landmarks_and_completion(tmp_path):
    manifest, poses, library = _manifest(samples=2)
    ds = Dataset.create(tmp_path, manifest, poses, library)
    assert ds.missing() == [(0, 0), (0, 1), (1, 0), (1, 1)] and not ds.is_complete()
    _finish(ds, 0, 1, 3.0)
    write_png(ds.image_path(1, 0), np.zeros((32, 32, 3), np.uint8))  # image but no sidecar
    assert ds.missing() == [(0, 0), (1, 0), (1, 1)]
    lm = ds.landmarks()
    assert lm.shape == (2, 2, 68, 2) and lm.dtype == np.float32
    assert np.all(lm[0, 1] == 3.0) and np.isnan(lm[0, 0]).all()
    with pytest.raises(DatasetError, match="3 images are not rendered yet"):
        ds.assemble_landmarks()
    for i, s in ds.missing():
        _finish(ds, i, s, 10 * i + s)
    assert ds.is_complete() and ds.count_finished() == 4
    ds.assemble_landmarks()
    with np.load(tmp_path / "landmarks.npz") as stored:
        assert stored["landmarks"].shape == (2, 2, 68, 2)
    assert Dataset.open(tmp_path).landmarks()[1, 1, 0, 0] == 11.0
    assert ds.load_image(0, 1).shape == (32, 32, 3)


def test_open_refuses_non_dataset_and_other_versions(tmp_path):
    with pytest.raises(DatasetError, match="dataset folder not found"):
        Dataset.open(tmp_path / "nope")
    with pytest.raises(DatasetError, match="not an FPC dataset"):
        Dataset.open(tmp_path)
    manifest, poses, library = _manifest()
    Dataset.create(tmp_path, manifest, poses, library)
    data = json.loads((tmp_path / "manifest.json").read_text())
    data["version"] = 1  # an earlier FPC's manifest: no checksums
    del data["checksum"]
    (tmp_path / "manifest.json").write_text(json.dumps(data))
    with pytest.raises(DatasetError, match="version 1 is not supported.*--overwrite"):
        Dataset.open(tmp_path)
    data["format"] = "something-else"
    (tmp_path / "manifest.json").write_text(json.dumps(data))
    with pytest.raises(DatasetError, match="not an FPC fpc-dataset file"):
        Dataset.open(tmp_path)
    data["format"], data["version"] = "fpc-dataset", 2
    data = integrity.with_checksum(data)
    data["seed"] += 1  # edited by hand: no longer its checksum
    (tmp_path / "manifest.json").write_text(json.dumps(data))
    with pytest.raises(DamagedFileError, match=r"manifest.json: damaged \(its content does not"):
        Dataset.open(tmp_path)


def test_same_parameters_resume_and_keep_finished_images(tmp_path):
    manifest, poses, library = _manifest()
    ds = Dataset.create(tmp_path, manifest, poses, library)
    _finish(ds, 0, 0)
    again = Dataset.create(tmp_path, *_manifest()[:2], library)
    assert (0, 0) not in again.missing() and len(again.missing()) == 5


def test_different_parameters_refuse_then_overwrite_keeps_user_files(tmp_path):
    manifest, poses, library = _manifest()
    ds = Dataset.create(tmp_path, manifest, poses, library)
    _finish(ds, 0, 0)
    _finish(ds, 1, 2)
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "images" / "00" / "keep.png").write_bytes(b"user file")
    other, other_poses, _ = _manifest(size=48)
    with pytest.raises(
        DatasetError, match=r"different parameters \(camera, image_size\).*--overwrite"
    ):
        Dataset.create(tmp_path, other, other_poses, library)
    assert (tmp_path / "images" / "00" / "00000.png").is_file()  # nothing touched
    seeded, seeded_poses, _ = _manifest(seed=5)
    with pytest.raises(DatasetError, match="different parameters"):
        Dataset.create(tmp_path, seeded, seeded_poses, library)
    new = Dataset.create(tmp_path, other, other_poses, library, overwrite=True)
    assert new.image_size == 48 and len(new.missing()) == 6
    assert not (tmp_path / "images" / "00" / "00000.png").exists()
    assert not (tmp_path / "images" / "01" / "00002.lm.npz").exists()
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert (tmp_path / "images" / "00" / "keep.png").read_bytes() == b"user file"


def test_refuses_a_non_empty_foreign_folder(tmp_path):
    (tmp_path / "holiday.jpg").write_bytes(b"x")
    manifest, poses, library = _manifest()
    with pytest.raises(DatasetError, match="not empty and is not an FPC dataset"):
        Dataset.create(tmp_path, manifest, poses, library)
    Dataset.create(tmp_path, manifest, poses, library, overwrite=True)
    assert (tmp_path / "holiday.jpg").is_file() and (tmp_path / "manifest.json").is_file()


def test_manifest_differences_tolerates_float_noise():
    a, _, _ = _manifest()
    b = json.loads(json.dumps(a))
    b["camera"]["fx"] += 1e-9
    assert manifest_differences(a, b) == []
    b["camera"]["fx"] += 1.0
    b["engine"] = "cycles"
    assert manifest_differences(a, b) == ["camera", "engine"]


class _Log:
    def __init__(self):
        self.text = ""

    def write(self, s):
        self.text += s

    def flush(self):
        pass

    def isatty(self):
        return False


def test_console_progress_eta_counts_only_this_runs_work(monkeypatch):
    """A resumed job: 90 of 100 units were on disk; this run did 5 in 5 s -> 5 s left."""
    from fpc.core.common import progress

    clock = [100.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: clock[0])
    resumed, fresh, found = _Log(), _Log(), _Log()
    update = progress.console_progress("render", resumed, start=90)
    plain = progress.console_progress("render", fresh, start=0)  # counts all 95 as this run's
    first = progress.console_progress("render", found)  # start: the first update's done
    update(90, 100, "resuming")
    first(90, 100, "resuming")
    assert "ETA ?" in resumed.text and "ETA ?" in found.text  # no rate yet
    clock[0] += 5.0
    update(95, 100, "")
    plain(95, 100, "")
    first(95, 100, "")
    assert resumed.text.splitlines()[-1] == "render 95/100  95.0% ETA 0:05"
    assert found.text.splitlines()[-1] == "render 95/100  95.0% ETA 0:05"
    assert fresh.text.splitlines()[-1] == "render 95/100  95.0% ETA 0:00"


def test_cli_progress_json_reports_the_start(monkeypatch, capsys):
    from fpc.core.common import progress

    monkeypatch.setenv(progress.PROGRESS_ENV, "1")
    progress.cli_progress("render", start=7)(8, 10, "x")
    line = capsys.readouterr().out.strip()
    assert line.startswith(progress.PROGRESS_PREFIX)
    data = json.loads(line[len(progress.PROGRESS_PREFIX) :])
    assert data == {"label": "render", "done": 8, "total": 10, "message": "x", "start": 7}


def test_damaged_landmark_files_are_set_aside_and_rendered_again(tmp_path):
    manifest, poses, library = _manifest(samples=2)
    ds = Dataset.create(tmp_path, manifest, poses, library)
    for i, s in ds.missing():
        _finish(ds, i, s, 10 * i + s)
    ds.assemble_landmarks()
    whole = tmp_path / "landmarks.npz"
    whole.write_bytes(whole.read_bytes()[:-30])  # truncated: the sidecars are read instead
    with pytest.warns(integrity.DamagedFileWarning, match="landmarks.npz: damaged"):
        lm = Dataset.open(tmp_path).landmarks()
    assert lm[1, 1, 0, 0] == 11.0 and (tmp_path / "landmarks.npz.damaged").is_file()
    side = ds.sidecar_path(1, 0)
    side.write_bytes(side.read_bytes()[:-40])  # cut short
    with pytest.warns(integrity.DamagedFileWarning, match=r"00000.lm.npz: damaged"):
        with pytest.raises(DatasetError, match="render-dataset"):
            ds.landmarks()
    assert ds.missing() == [(1, 0)]  # the next render makes it again
    np.testing.assert_array_equal(ds.poses, poses)
    (tmp_path / "poses.npy").write_bytes((tmp_path / "poses.npy").read_bytes()[:-4])
    with pytest.raises(DamagedFileError, match=r"poses.npy: damaged"):
        _ = Dataset.open(tmp_path).poses


def test_resuming_rewrites_a_damaged_poses_file_whose_content_is_known(tmp_path):
    manifest, poses, library = _manifest()
    ds = Dataset.create(tmp_path, manifest, poses, library)
    _finish(ds, 0, 0)
    (tmp_path / "poses.npy").write_bytes(b"\x93NUMPY broken")
    with pytest.warns(integrity.DamagedFileWarning, match=r"poses.npy: damaged.*rewriting it"):
        again = Dataset.create(tmp_path, *_manifest()[:2], library)
    np.testing.assert_array_equal(Dataset.open(tmp_path).poses, poses)
    assert (0, 0) not in again.missing()  # the finished image is kept


def test_images_are_checked_against_what_their_sidecar_recorded(tmp_path):
    """Every finished image carries its size and SHA-256 in its sidecar; a changed, cut,
    emptied or undecodable image is named with the fix and set aside to be rendered again."""
    manifest, poses, library = _manifest(samples=3)
    ds = Dataset.create(tmp_path, manifest, poses, library)
    for i, s in ds.missing():
        _finish(ds, i, s)
    ds.check_image(0, 0)  # as rendered
    cut = ds.image_path(0, 1)
    size = cut.stat().st_size
    cut.write_bytes(cut.read_bytes()[:50])
    with pytest.raises(
        DatasetError, match=rf"00001.png: damaged \(50 bytes, {size} when rendered\); set aside"
    ):
        ds.check_image(0, 1)
    assert (0, 1) in ds.missing() and (tmp_path / "images/00/00001.png.damaged").is_file()
    changed = ds.image_path(1, 0)
    data = bytearray(changed.read_bytes())
    data[len(data) // 2] ^= 0xFF
    changed.write_bytes(bytes(data))
    with pytest.raises(
        DatasetError, match="its bytes changed since it was rendered.*render-dataset"
    ):
        ds.check_image(1, 0)
    empty = ds.image_path(1, 1)
    empty.write_bytes(b"")
    with pytest.raises(
        DatasetError, match=r"00001.png: damaged \(not a readable image \(the file is empty\)\)"
    ):
        ds.load_image(1, 1)  # a reader names the file and the fix, not OpenCV's message
    assert (1, 1) in ds.missing()
    with pytest.raises(DatasetError, match="image missing; re-run `fpc render-dataset`"):
        ds.check_image(1, 1)
