"""Shared helpers for writers that need a file name, and SIGTERM as Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest
import torch

from fpc.core.common import fileio, integrity
from fpc.core.common.fileio import DamagedFileError, FormatError, atomic_output
from fpc.core.common.progress import sigterm_as_interrupt


def test_atomic_output_renames_into_place_and_keeps_the_suffix(tmp_path):
    path = tmp_path / "sub" / "clip.mp4"
    path.parent.mkdir()
    path.write_text("old")
    with atomic_output(path) as tmp:
        assert tmp.parent == path.parent and tmp.suffix == ".mp4"
        assert not tmp.exists()  # a fresh name (Blender backs up existing files)
        assert path.read_text() == "old"  # the old file stays until the block ends
        tmp.write_text("new")
    assert path.read_text() == "new"
    assert sorted(p.name for p in path.parent.iterdir()) == ["clip.mp4"]


def test_atomic_output_removes_the_temp_file_on_error(tmp_path):
    path = tmp_path / "new" / "rig.blend"
    with pytest.raises(RuntimeError, match="writer failed"):
        with atomic_output(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer failed")
    assert list(path.parent.iterdir()) == []  # folder made, nothing left in it


def test_sigterm_as_interrupt_raises_keyboard_interrupt_and_restores_the_handler():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        with sigterm_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(10)  # the handler interrupts this at once
    assert signal.getsignal(signal.SIGTERM) is before


# ------------------------------------------------------------------ checksums


def test_digest_covers_names_dtypes_shapes_and_bytes_but_not_key_order():
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    base = integrity.digest({"a": a, "n": 1})
    assert base.startswith("sha256:") and len(base) == 7 + 64
    assert integrity.digest({"n": 1, "a": a.copy()}) == base  # key order does not count
    assert integrity.digest({"b": a, "n": 1}) != base  # names count
    assert integrity.digest({"a": a.astype(np.float64), "n": 1}) != base  # dtypes count
    assert integrity.digest({"a": a.reshape(3, 2), "n": 1}) != base  # shapes count
    flipped = a.copy()
    flipped.reshape(-1).view(np.uint8)[5] ^= 1
    assert integrity.digest({"a": flipped, "n": 1}) != base  # one bit counts
    assert integrity.digest({"a": a, "n": 1.0}) != base  # 1 and 1.0 differ
    assert integrity.digest([1, "x"]) == integrity.digest((1, "x"))  # torch keeps tuples
    assert integrity.digest(float("nan")) == integrity.digest(float("nan"))
    t = torch.arange(6, dtype=torch.float32).reshape(2, 3)
    assert integrity.digest(t) == integrity.digest(t.clone()) != integrity.digest(t.double())
    assert integrity.digest(t.to(torch.bfloat16)) != integrity.digest(t.to(torch.float16))
    with pytest.raises(TypeError, match="no checksum for a object"):
        integrity.digest(object())


def test_with_checksum_and_checksum_matches():
    data = integrity.with_checksum({"format": "x", "version": 1, "v": [1.5, None]})
    assert integrity.checksum_matches(data)
    assert integrity.with_checksum(data) == data  # recomputing ignores the old checksum
    assert not integrity.checksum_matches({**data, "v": [1.5, 0]})
    assert not integrity.checksum_matches({k: v for k, v in data.items() if k != "checksum"})


def test_versioned_json_round_trip_and_refusals(tmp_path):
    path = tmp_path / "f.json"
    fileio.write_json(path, {"format": "fpc-x", "version": 2, "w": [0.25, 1e-7]})
    data = fileio.read_json(path, "fpc-x", 2, "make it again")
    assert data["w"] == [0.25, 1e-7] and data["checksum"].startswith("sha256:")
    path.write_text(path.read_text().replace("0.25", "0.26"))
    with pytest.raises(
        DamagedFileError,
        match=r"f.json: damaged \(its content does not match its checksum\); make it again",
    ):
        fileio.read_json(path, "fpc-x", 2, "make it again")
    path.write_text(json.dumps({"format": "fpc-x", "version": 1}))  # an earlier FPC's
    with pytest.raises(FormatError, match="fpc-x version 1 is not supported.*; make it again"):
        fileio.read_json(path, "fpc-x", 2, "make it again")
    path.write_text(json.dumps({"format": "fpc-x", "version": 2}))
    with pytest.raises(DamagedFileError, match=r"damaged \(no checksum\)"):
        fileio.read_json(path, "fpc-x", 2)
    path.write_bytes(b'{"format": "fpc-x", \xff')
    with pytest.raises(DamagedFileError, match="not valid JSON"):
        fileio.read_json(path, "fpc-x", 2)


def test_checked_npz_and_npy(tmp_path):
    arrays = {"a": np.arange(5, dtype=np.int16), "s": np.array("sig")}
    checksum = fileio.save_npz(tmp_path / "a.npz", arrays, "fpc-a", 1)
    back = fileio.load_npz(tmp_path / "a.npz", "fpc-a", 1, checksum=checksum)
    assert set(back) == {"a", "s"} and np.array_equal(back["a"], arrays["a"])
    with pytest.raises(DamagedFileError, match="not the ones its JSON file records"):
        fileio.load_npz(tmp_path / "a.npz", "fpc-a", 1, checksum="sha256:0")
    with pytest.raises(FormatError, match="fpc-a version 1 is not supported"):
        fileio.load_npz(tmp_path / "a.npz", "fpc-a", 2)
    np.savez(tmp_path / "plain.npz", a=arrays["a"])
    with pytest.raises(DamagedFileError, match=r"plain.npz: damaged \(no FPC header\)"):
        fileio.load_npz(tmp_path / "plain.npz", "fpc-a", 1)
    with pytest.raises(DamagedFileError, match=r"array 'b' missing"):
        fileio.check_arrays("a.npz", back, {"b": ("f", (None,))})
    with pytest.raises(DamagedFileError, match=r"array 'a' is int16\(5,\)"):
        fileio.check_arrays("a.npz", back, {"a": ("f", (None,))})
    assert fileio.check_arrays("a.npz", back, {"a": ("i", ("n",))}) == {"n": 5}
    digest = fileio.save_npy(tmp_path / "p.npy", arrays["a"])
    assert np.array_equal(fileio.load_npy(tmp_path / "p.npy", digest), arrays["a"])
    np.save(tmp_path / "p.npy", arrays["a"] + 1)
    with pytest.raises(DamagedFileError, match="p.npy: damaged"):
        fileio.load_npy(tmp_path / "p.npy", digest)


def test_set_aside_renames_and_warns(tmp_path):
    path = tmp_path / "job.partial"
    path.write_text("x")
    (tmp_path / "job.partial.damaged").write_text("older")
    with pytest.warns(integrity.DamagedFileWarning, match="job.partial: truncated; moved it to"):
        moved = integrity.set_aside(path, "truncated")
    assert moved.read_text() == "x" and not path.exists()


# ---------------------------------------------------------------- permissions


@pytest.fixture
def umask():
    old = os.umask(0o022)
    os.umask(old)

    def set_mask(mask: int) -> None:
        os.umask(mask)

    yield set_mask
    os.umask(old)


def _writers(tmp_path):
    """Every kind of FPC writer, each writing one file under ``tmp_path``."""

    def via_output(path):
        with fileio.atomic_output(path) as tmp:
            tmp.write_bytes(b"blend")  # Blender and OpenCV write with their own open()

    return {
        "bytes.bin": lambda p: fileio.atomic_write_bytes(p, b"x"),
        "v.json": lambda p: fileio.write_json(p, {"format": "f", "version": 1}),
        "a.npz": lambda p: fileio.save_npz(p, {"a": np.zeros(2)}, "f", 1),
        "a.npy": lambda p: fileio.save_npy(p, np.zeros(2)),
        "m.pt": lambda p: fileio.save_torch(p, {"format": "f", "version": 1}),
        "out.blend": via_output,
    }


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)])
def test_written_files_get_the_umask_mode_also_when_replacing(tmp_path, umask, mask, mode):
    umask(mask)
    assert fileio.current_umask() == mask
    for name, write in _writers(tmp_path).items():
        path = tmp_path / name
        write(path)
        assert path.stat().st_mode & 0o777 == mode, name
        os.chmod(path, 0o600 if mode != 0o600 else 0o640)
        write(path)  # overwriting gives the umask's mode again
        assert path.stat().st_mode & 0o777 == mode, name
    assert not [p.name for p in tmp_path.iterdir() if "tmp" in p.name]


def test_damaged_file_warnings_print_as_one_line(tmp_path, capsys, monkeypatch):
    import warnings

    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)  # restored after
    integrity.show_damaged_file_warnings_as_lines()
    integrity.show_damaged_file_warnings_as_lines()  # once only
    (tmp_path / "a.partial").write_text("x")
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        integrity.set_aside(tmp_path / "a.partial", "damaged (truncated)")
    err = capsys.readouterr().err
    assert err == (
        f"fpc: warning: {tmp_path / 'a.partial'}: damaged (truncated); moved it to "
        "a.partial.damaged and starting this step over\n"
    )
