"""Render farms: a dataset rendered in shards and merged equals a single-machine render of
the same seed, byte for byte (32 px, Workbench)."""

from __future__ import annotations

import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from any_rig import head  # noqa: E402

from fpc.core.rig.dataset import (  # noqa: E402
    LANDMARKS_NAME,
    Dataset,
    DatasetError,
    manifest_differences,
)
from fpc.core.rig.shards import block_missing, sample_block  # noqa: E402

SIZE = 32
SAMPLES = 5


@pytest.fixture
def farm_scene(clean_scene, tmp_path):
    """Two heads saved in a .blend (one subdivided at render time), and a pose library."""
    a = head("HeadA")
    a["fpc_identity"] = 0
    b = head("HeadB", radius=0.12)
    b.location = (0.3, 0.0, 0.0)
    sub = b.modifiers.new("Subdivision", "SUBSURF")  # the first image of a shard is exact too
    sub.levels, sub.render_levels = 0, 1
    blend = tmp_path / "heads.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    lib = tmp_path / "lib.json"
    poses = [
        {"name": "neutral", "weights": {}},
        {"name": "jaw", "weights": {"jawOpen": 1.0}},
        {"name": "blink", "weights": {"eyeBlink_L": 1.0}},
    ]
    lib.write_text(json.dumps({"format": "fpc-poses", "version": 1, "poses": poses}))
    return blend, lib


def _argv(blend, lib, out, *extra):
    args = ["render-dataset", "--blend", str(blend), "--out", str(out), "--size", str(SIZE)]
    return [*args, "--samples", str(SAMPLES), "--poses", str(lib), "--seed", "7", *extra]


def _files(root):
    return sorted(p.relative_to(root) for p in (root / "images").rglob("*") if p.is_file())


def test_shards_merge_into_the_single_machine_dataset(farm_scene, tmp_path, capsys):
    from fpc.fpc_addon.cli import main as cli

    blend, lib = farm_scene
    assert cli.main(_argv(blend, lib, tmp_path / "whole")) == 0
    shards = [tmp_path / f"shard{i}" for i in (1, 2, 3)]
    for i, folder in enumerate(reversed(shards)):  # any order, any machine
        assert cli.main(_argv(blend, lib, folder, "--shard", f"{3 - i}/3")) == 0
    out = capsys.readouterr().out
    assert "shard 2/3: samples 1..2" in out and "shard 3/3 complete" in out
    part = Dataset.open(shards[1])
    assert list(sample_block(part.manifest)) == [1, 2] and not block_missing(part)
    assert not part.is_complete()  # as a dataset a shard is unfinished: nothing trains on it
    assert len(_files(shards[1])) == 2 * 2 * 2  # 2 identities x 2 samples x (png, sidecar)
    assert not (shards[1] / LANDMARKS_NAME).exists()

    assert cli.main(["merge-dataset", str(tmp_path / "merged"), *map(str, shards)]) == 0
    assert "3 shards, 10 images" in capsys.readouterr().out
    whole, merged = Dataset.open(tmp_path / "whole"), Dataset.open(tmp_path / "merged")
    assert manifest_differences(whole.manifest, merged.manifest) == []
    assert "shard" not in merged.manifest and merged.is_complete()
    np.testing.assert_array_equal(whole.poses, merged.poses)
    np.testing.assert_array_equal(whole.library_weights(), merged.library_weights())
    np.testing.assert_array_equal(whole.landmarks(), merged.landmarks())
    assert np.isfinite(merged.landmarks()).all() and (merged.root / LANDMARKS_NAME).is_file()
    assert _files(whole.root) == _files(merged.root)
    for rel in _files(whole.root):
        if rel.suffix == ".png":  # the images byte for byte
            assert (whole.root / rel).read_bytes() == (merged.root / rel).read_bytes(), rel
    # the poses differ from sample to sample, so equal bytes are not an accident
    assert len({whole.load_image(0, s).tobytes() for s in range(SAMPLES)}) > 2
    # merging again resumes: nothing to copy, same result
    assert cli.main(["merge-dataset", str(tmp_path / "merged"), *map(str, shards)]) == 0


def test_merge_refuses_incomplete_foreign_and_missing_shards(farm_scene, tmp_path, capsys):
    from fpc.fpc_addon.cli import main as cli

    blend, lib = farm_scene
    one, two = tmp_path / "s1", tmp_path / "s2"
    assert cli.main(_argv(blend, lib, one, "--shard", "1/2")) == 0
    merge = ["merge-dataset", str(tmp_path / "m")]
    assert cli.main([*merge, str(one)]) == 2
    assert "shards 2/2 are missing" in capsys.readouterr().err
    assert cli.main([*merge, str(one), str(one)]) == 2
    assert "shard 1/2 is given more than once" in capsys.readouterr().err
    assert cli.main(_argv(blend, lib, two, "--shard", "2/2", "--seed", "8")) == 0
    assert cli.main([*merge, str(one), str(two)]) == 2
    assert "is a shard of another render" in capsys.readouterr().err
    assert cli.main(_argv(blend, lib, two, "--shard", "2/2", "--overwrite")) == 0
    Dataset.open(two).sidecar_path(1, 4).unlink()  # an unfinished shard
    assert cli.main([*merge, str(one), str(two)]) == 2
    assert "shard 2/2 has 1 images still to render" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()  # nothing written by a refused merge
    assert cli.main(_argv(blend, lib, two, "--shard", "2/2")) == 0  # resumes the shard
    assert "rendered 1 images" in capsys.readouterr().out
    assert cli.main([*merge, str(one), str(two)]) == 0
    assert cli.main(["merge-dataset", str(tmp_path / "m2"), str(tmp_path / "m")]) == 2
    assert "is a whole dataset, not a shard" in capsys.readouterr().err
    for bad, message in (
        ("3/2", "1 <= I <= N"),
        ("x", "give the shard as I/N"),
        ("1/9", "more shards than the 5 samples"),
    ):
        assert cli.main(_argv(blend, lib, tmp_path / "bad", "--shard", bad)) == 2
        assert message in capsys.readouterr().err
    with pytest.raises(
        DatasetError, match="holds a dataset rendered with different parameters \\(shard\\)"
    ):
        from fpc.fpc_addon.render.dataset import DatasetRender, DatasetSettings

        settings = DatasetSettings(str(one), SAMPLES, SIZE, seed=7, poses=str(lib), shard=(2, 2))
        DatasetRender(bpy.context.scene, settings)


def test_sheet_and_status_of_a_shard(farm_scene, tmp_path, capsys):
    from fpc.core.common.images import read_png
    from fpc.fpc_addon.cli import main as cli

    blend, lib = farm_scene
    assert cli.main(_argv(blend, lib, tmp_path / "s", "--shard", "2/2")) == 0
    sheet = tmp_path / "sheet.png"
    assert (
        cli.main(["dataset-sheet", str(tmp_path / "s"), "--out", str(sheet), "--columns", "3"]) == 0
    )
    image = read_png(sheet)
    assert image.shape[0] > 2 * SIZE and image.shape[1] > 3 * SIZE
    assert cli.main(["dataset-sheet", str(tmp_path / "s"), "--out", str(tmp_path / "a.jpg")]) == 2
    assert "a.jpg: the output must be a PNG image (ending in .png); pass --out a.png" in (
        capsys.readouterr().err
    )
    assert cli.main(["dataset-sheet", str(tmp_path / "s"), "--out", str(sheet)]) == 2
    assert "pass --overwrite to replace it" in capsys.readouterr().err
    from fpc.fpc_addon.render.dataset import disk_status

    assert disk_status(str(tmp_path / "s"), max_age=0) == "6 of 6 images on disk (shard 2/2)"
    lm = Dataset.open(tmp_path / "s").landmarks()
    assert np.isnan(lm[:, :2]).all() and np.isfinite(lm[:, 2:]).all()  # samples 2..4 only


def test_merge_names_a_damaged_image_and_the_sheet_notes_missing_ones(farm_scene, tmp_path, capsys):
    """A shard PNG cut to 50 bytes is never merged: the merge names it and the command that
    renders it again, which then does; a sheet of a shard with images missing says so."""
    from fpc.fpc_addon.cli import main as cli

    blend, lib = farm_scene
    one, two = tmp_path / "s1", tmp_path / "s2"
    assert cli.main(_argv(blend, lib, one, "--shard", "1/2")) == 0
    assert cli.main(_argv(blend, lib, two, "--shard", "2/2")) == 0
    cut = Dataset.open(two).image_path(1, 3)
    cut.write_bytes(cut.read_bytes()[:50])
    merge = ["merge-dataset", str(tmp_path / "m"), str(one), str(two)]
    assert cli.main(merge) == 2
    err = capsys.readouterr().err
    assert f"{cut}: damaged (50 bytes, " in err and "re-run `fpc render-dataset`" in err, err
    assert (1, 3) in Dataset.open(two).missing()  # set aside: the shard's re-run renders it
    assert cli.main(_argv(blend, lib, two, "--shard", "2/2")) == 0
    assert "rendered 1 images" in capsys.readouterr().out
    assert cli.main(merge) == 0  # the merge resumes with the image rendered again
    assert Dataset.open(tmp_path / "m").is_complete()

    for sample in (2, 4):
        Dataset.open(two).image_path(0, sample).unlink()
    sheet = ["dataset-sheet", str(two), "--out", str(tmp_path / "sheet.png")]
    assert cli.main(sheet) == 0
    out = capsys.readouterr().out
    assert "note: 2 of 6 images are missing, first " in out and "00002.png" in out, out
