"""Frame arrays: blocks that stand for the whole array in checksums, npz files and reads."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.common import fileio, integrity
from fpc.core.common.frame_arrays import (
    FileChangedError,
    FrameSpool,
    InMemoryFrames,
    MappedFrames,
    NpzFrames,
    as_frames,
)


def _frames(count: int = 11) -> np.ndarray:
    values = np.arange(count * 4 * 3, dtype=np.float32).reshape(count, 4, 3)
    values[3] = np.nan
    return values


def test_blocks_cover_the_frames_in_order_and_hash_as_the_whole_array():
    whole = _frames()
    frames = InMemoryFrames(whole)
    starts = [start for start, _ in frames.blocks(4)]
    assert starts == [0, 4, 8]
    np.testing.assert_array_equal(np.concatenate([b for _, b in frames.blocks(4)]), whole)
    assert integrity.digest({"m": frames, "n": 1}) == integrity.digest({"m": whole, "n": 1})
    assert integrity.digest(frames) != integrity.digest(whole[:-1])
    np.testing.assert_array_equal(frames.frames([7, 0, 7]), whole[[7, 0, 7]])
    np.testing.assert_array_equal(frames.read(2, 5), whole[2:5])
    assert as_frames(frames) is frames and frames.any_finite()
    assert not as_frames(np.full((3, 2), np.nan)).any_finite()


@pytest.mark.parametrize("compress", [True, False])
def test_an_npz_member_is_written_and_read_a_block_at_a_time(tmp_path, compress):
    """save_npz streams a frame array into the npz (np.load reads it as any member);
    load_npz gives it back lazily, checked, in blocks, and also reads members that
    np.savez_compressed wrote."""
    whole = _frames(1000)
    doubled = MappedFrames(InMemoryFrames(whole), lambda start, block: block * 2)
    path = tmp_path / "a.npz"
    checksum = fileio.save_npz(path, {"m": doubled, "k": np.arange(3)}, "t", 1, compress)
    assert checksum == integrity.digest({"m": whole * 2, "k": np.arange(3)})
    with np.load(path) as data:
        np.testing.assert_array_equal(data["m"], whole * 2)
    loaded = fileio.load_npz(path, "t", 1, lazy=("m",))
    lazy = loaded["m"]
    assert isinstance(lazy, NpzFrames) and lazy.shape == (1000, 4, 3)
    np.testing.assert_array_equal(loaded["k"], np.arange(3))
    np.testing.assert_array_equal(np.concatenate([b for _, b in lazy.blocks(300)]), whole * 2)
    np.testing.assert_array_equal(lazy.frames([999, 5]), whole[[999, 5]] * 2)
    read = []
    counted = MappedFrames(lazy, lambda start, block: read.append(start) or block)
    np.testing.assert_array_equal(counted.read(0, 3), whole[:3] * 2)
    assert read == [0]  # the first block only
    plain = tmp_path / "plain.npz"
    np.savez_compressed(plain, m=whole)
    np.testing.assert_array_equal(NpzFrames(plain, "m").read(), whole)


def test_a_changed_or_damaged_npz_is_refused(tmp_path):
    path = tmp_path / "a.npz"
    fileio.save_npz(path, {"m": InMemoryFrames(_frames(600))}, "t", 1)
    lazy = fileio.load_npz(path, "t", 1, lazy=("m",))["m"]
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0x01  # inside the stored frames
    path.write_bytes(bytes(raw))
    with pytest.raises(FileChangedError, match="changed since it was opened"):
        lazy.read()
    # the zip's own CRC or the checksum: either names the file as damaged
    with pytest.raises(fileio.DamagedFileError, match=r"a.npz: damaged \((unreadable|its arr)"):
        fileio.load_npz(path, "t", 1, lazy=("m",))
    path.write_bytes(bytes(raw[: len(raw) // 2]))
    with pytest.raises(fileio.DamagedFileError, match="a.npz: damaged"):
        fileio.load_npz(path, "t", 1, lazy=("m",))


def test_a_spool_appends_keeps_what_a_resume_counts_and_refuses_less(tmp_path):
    path = tmp_path / "s.raw"
    whole = _frames(700)  # more than one block of 512
    spool = FrameSpool(path, np.float32, (4, 3))
    for frame in whole:
        spool.append(frame)
    spool.sync()
    assert path.stat().st_size == whole.nbytes and len(spool) == 700
    spool.close()
    kept = FrameSpool(path, np.float32, (4, 3), keep=600)  # a resume file counted 600
    kept.extend(whole[600:650])
    frames = kept.frames()
    kept.close()
    np.testing.assert_array_equal(frames.read(), whole[:650])
    np.testing.assert_array_equal(frames.frame(649), whole[649])
    with pytest.raises(ValueError, match="holds 650 frames, not 651"):
        FrameSpool(path, np.float32, (4, 3), keep=651)


def test_a_json_table_is_written_a_row_a_line_and_reads_back_with_its_checksum(tmp_path):
    """write_json writes a JsonRows table a block of rows at a time, one row a line; the
    file reads back (and checks) as the same dict with plain lists would have been."""
    from fpc.core.common.frame_arrays import JsonRows

    table = np.array([[0.1234567, -0.0, 1.0], [2.5, np.nan, 3e-7], [1, 2, 3]], np.float64)
    rows = JsonRows(table, decimals=6)
    data = {"format": "t", "version": 1, "rows": rows, "empty": JsonRows(np.zeros((0, 2)))}
    path = fileio.write_json(tmp_path / "a.json", data)
    back = fileio.read_json(path, "t", 1)
    expected = np.round(table, 6).tolist()
    assert back["rows"][0] == expected[0] and back["rows"][2] == expected[2]
    assert np.isnan(back["rows"][1][1]) and back["empty"] == []
    plain = {"format": "t", "version": 1, "rows": expected, "empty": []}
    assert back["checksum"] == integrity.digest(plain) == integrity.digest(data)
    lines = path.read_text().splitlines()
    assert "    [0.123457, -0.0, 1.0]," in lines and len(lines) == 11
    with pytest.raises(ValueError, match=r"must be \(T, m\)"):
        JsonRows(np.zeros(3))
