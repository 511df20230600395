"""PNG helpers and contact sheets (core.images)."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest

from fpc.core.common import images
from fpc.core.common.images import (
    ImageError,
    as_rgb_uint8,
    contact_sheet,
    decode_png_pure,
    encode_png_pure,
    read_png,
    write_png,
)


@pytest.fixture
def no_opencv(monkeypatch):
    """core.images as it runs in Blender's Python (no cv2)."""
    monkeypatch.setattr(images, "_cv2", lambda: None)


def test_png_round_trip_is_exact_and_rgb(tmp_path):
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(12, 20, 3), dtype=np.uint8)
    image[0, 0] = (255, 0, 0)  # pure red stays red: channels are RGB, not BGR
    path = write_png(tmp_path / "sub" / "a.png", image)
    back = read_png(path)
    assert back.dtype == np.uint8 and back.shape == (12, 20, 3)
    np.testing.assert_array_equal(back, image)
    assert tuple(back[0, 0]) == (255, 0, 0)
    assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]


def test_read_png_errors_name_the_file(tmp_path):
    with pytest.raises(ImageError, match="missing.png: image file not found"):
        read_png(tmp_path / "missing.png")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    with pytest.raises(ImageError, match="bad.png: not a readable image"):
        read_png(bad)


def test_as_rgb_uint8_converts_grey_rgba_and_float():
    grey = np.full((2, 3), 7, dtype=np.uint8)
    assert as_rgb_uint8(grey).shape == (2, 3, 3)
    rgba = np.zeros((2, 2, 4), dtype=np.uint8)
    assert as_rgb_uint8(rgba).shape == (2, 2, 3)
    f = np.array([[[0.0, 0.5, 1.0]]], dtype=np.float32)
    assert as_rgb_uint8(f).tolist() == [[[0, 128, 255]]]
    with pytest.raises(ImageError, match="expected an"):
        as_rgb_uint8(np.zeros((2, 2, 2), dtype=np.uint8))


def test_contact_sheet_places_cells_on_a_grid():
    cells = [
        [np.full((10, 8, 3), 10 * (r * 3 + c + 1), dtype=np.uint8) for c in range(3)]
        for r in range(2)
    ]
    cells[1][2] = None
    sheet = contact_sheet(cells, pad=2, background=(0, 0, 0))
    assert sheet.shape == (2 + 2 * (10 + 2), 2 + 3 * (8 + 2), 3)
    # cell (r, c) starts at (2 + r * 12, 2 + c * 10)
    assert sheet[2, 2].tolist() == [10, 10, 10]
    assert sheet[2 + 12 + 9, 2 + 10 + 7].tolist() == [50, 50, 50]
    assert sheet[2 + 12 + 5, 2 + 20 + 4].tolist() == [0, 0, 0]  # empty cell keeps background
    assert sheet[1, 1].tolist() == [0, 0, 0]  # padding


def test_contact_sheet_labels_and_resizing():
    big = np.full((20, 20, 3), 200, dtype=np.uint8)
    small = np.full((10, 10, 3), 100, dtype=np.uint8)
    plain = contact_sheet([[big, small]], pad=0)
    assert plain.shape == (20, 40, 3)
    assert plain[5, 25].tolist() == [100, 100, 100]  # resized to the first cell's size
    labelled = contact_sheet([[big, small]], row_labels=["identity 0"], col_labels=["a", "b"])
    assert labelled.shape[0] > plain.shape[0] and labelled.shape[1] > plain.shape[1]
    label_area = labelled[:20, :]  # the column-label strip has drawn (light) text
    assert label_area.max() > 150
    with pytest.raises(ImageError, match="2 row labels for 1 rows"):
        contact_sheet([[big]], row_labels=["a", "b"])
    with pytest.raises(ImageError, match="no images"):
        contact_sheet([])


def _test_image(height=23, width=31, channels=3, seed=0):
    """Smooth gradients plus noise: every filter type has something to predict."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:height, :width]
    base = np.stack([xx * 7, yy * 5, xx * 3 + yy * 4, 255 - xx * 2][:channels], axis=-1)
    return ((base + rng.integers(0, 9, base.shape)) % 256).astype(np.uint8)


def _reference_png(pixels: np.ndarray, filters: list[int], colour_type: int) -> bytes:
    """A byte-by-byte PNG encoder straight from the spec, with given row filters."""
    h, w, c = pixels.shape
    rows, out, prev = pixels.reshape(h, w * c).astype(int), bytearray(), [0] * (w * c)
    for y in range(h):
        cur, kind = rows[y].tolist(), filters[y % len(filters)]
        out.append(kind)
        for i, x in enumerate(cur):
            a = cur[i - c] if i >= c else 0
            b, cc = prev[i], (prev[i - c] if i >= c else 0)
            if kind == 0:
                pred = 0
            elif kind == 1:
                pred = a
            elif kind == 2:
                pred = b
            elif kind == 3:
                pred = (a + b) // 2
            else:
                p = a + b - cc
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - cc)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else cc)
            out.append((x - pred) % 256)
        prev = cur

    def chunk(kind, body):
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    header = struct.pack(">IIBBBBB", w, h, 8, colour_type, 0, 0, 0)
    return (
        images.PNG_SIGNATURE
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(bytes(out)))
        + chunk(b"IEND", b"")
    )


def _opencv_decode(data: bytes) -> np.ndarray:
    """OpenCV's decode of PNG bytes in stored channel order, ``(H, W, C)``."""
    cv = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if cv.ndim == 2:
        return cv[..., None]
    return cv[..., [2, 1, 0, 3][: cv.shape[2]]]


@pytest.mark.parametrize("channels,colour_type", [(1, 0), (3, 2), (4, 6)])
def test_pure_decoder_handles_all_five_filters(channels, colour_type):
    pixels = _test_image(channels=channels)
    for filters in ([0], [1], [2], [3], [4], [4, 3, 2, 1, 0]):
        data = _reference_png(pixels, filters, colour_type)
        np.testing.assert_array_equal(decode_png_pure(data), pixels)
        np.testing.assert_array_equal(_opencv_decode(data), pixels)  # the reference is right


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_pure_encoder_is_read_back_by_opencv_and_itself(channels):
    pixels = _test_image(channels=channels)
    data = encode_png_pure(pixels if channels > 1 else pixels[..., 0])
    np.testing.assert_array_equal(decode_png_pure(data), pixels)
    np.testing.assert_array_equal(_opencv_decode(data), pixels)
    kinds = np.frombuffer(zlib.decompress(data[data.index(b"IDAT") + 4 : -16]), np.uint8)
    assert set(kinds.reshape(pixels.shape[0], -1)[:, 0].tolist()) <= {0, 1, 2}


def test_both_paths_round_trip_to_identical_pixels(tmp_path, monkeypatch):
    image = _test_image(40, 52)
    with_cv = read_png(write_png(tmp_path / "cv.png", image))
    monkeypatch.setattr(images, "_cv2", lambda: None)
    pure = read_png(write_png(tmp_path / "pure.png", image))
    np.testing.assert_array_equal(with_cv, image)
    np.testing.assert_array_equal(pure, image)
    np.testing.assert_array_equal(read_png(tmp_path / "cv.png"), image)  # cv2's file, pure reader
    monkeypatch.undo()
    np.testing.assert_array_equal(read_png(tmp_path / "pure.png"), image)  # and the reverse


def test_pure_reader_decodes_opencv_pngs(no_opencv):
    rgb = _test_image(30, 44)
    for params in ([], [cv2.IMWRITE_PNG_COMPRESSION, 0], [cv2.IMWRITE_PNG_STRATEGY, 3]):
        data = cv2.imencode(".png", rgb[..., ::-1], params)[1].tobytes()
        np.testing.assert_array_equal(decode_png_pure(data), rgb)
    grey16 = (np.arange(20 * 9, dtype=np.uint16).reshape(20, 9) * 331).astype(np.uint16)
    data = cv2.imencode(".png", grey16)[1].tobytes()
    expected = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_array_equal(decode_png_pure(data)[..., 0], expected)


def test_pure_reader_decodes_blender_pngs(tmp_path, no_opencv):
    bpy = pytest.importorskip("bpy")
    h, w = 12, 20
    yy, xx = np.mgrid[:h, :w]
    rgba = np.stack([xx / (w - 1), yy / (h - 1), 0.5 + 0 * xx, 1.0 + 0 * xx], -1)
    image = bpy.data.images.new("fpc_test_png", w, h, alpha=True)
    try:
        image.pixels.foreach_set(rgba.astype(np.float32).ravel())
        image.filepath_raw = str(tmp_path / "blender.png")
        image.file_format = "PNG"
        image.save()
    finally:
        bpy.data.images.remove(image)
    data = (tmp_path / "blender.png").read_bytes()
    pixels = decode_png_pure(data)
    np.testing.assert_array_equal(pixels, _opencv_decode(data))
    top_left = (0, 255, 128)  # Blender stores rows bottom-up: its row 0 is the image's last
    assert tuple(read_png(tmp_path / "blender.png")[0, 0]) == top_left


def test_pure_reader_palette_and_errors(tmp_path, no_opencv):
    palette = np.array([[255, 0, 0], [0, 0, 255], [10, 20, 30]], np.uint8)
    index = np.array([[0, 1, 2], [2, 1, 0]], np.uint8)
    data = _reference_png(index[..., None], [0], 3)
    plte = struct.pack(">I", 9) + b"PLTE" + palette.tobytes()
    plte += struct.pack(">I", zlib.crc32(b"PLTE" + palette.tobytes()))
    data = data[:33] + plte + data[33:]
    np.testing.assert_array_equal(decode_png_pure(data), palette[index])
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    with pytest.raises(ImageError, match="bad.png: not a readable image.*only PNG"):
        read_png(bad)
    good = encode_png_pure(_test_image())
    corrupt = bytearray(good)
    corrupt[40] ^= 0xFF  # inside IDAT: the CRC no longer matches
    with pytest.raises(ImageError, match="bad CRC"):
        decode_png_pure(bytes(corrupt), "x.png")
    with pytest.raises(ImageError, match="truncated"):
        decode_png_pure(good[:45], "x.png")
    interlaced = bytearray(_reference_png(_test_image(), [0], 2))
    interlaced[28] = 1
    interlaced[29:33] = struct.pack(">I", zlib.crc32(bytes(interlaced[12:29])))
    with pytest.raises(ImageError, match="interlaced"):
        decode_png_pure(bytes(interlaced), "x.png")
    with pytest.raises(ImageError, match="expected uint8"):
        encode_png_pure(np.zeros((2, 2, 3), np.float32))


def test_area_resize_matches_opencv():
    image = _test_image(64, 48)
    for height, width in ((32, 24), (16, 16), (21, 35), (64, 48)):
        mine = images.resize_area(image, height, width)
        ref = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
        assert mine.shape == ref.shape
        assert np.abs(mine.astype(int) - ref).max() <= 1


def test_contact_sheet_without_opencv_draws_bitmap_labels(no_opencv):
    big = np.full((20, 20, 3), 200, dtype=np.uint8)
    small = np.full((10, 10, 3), 100, dtype=np.uint8)
    sheet = contact_sheet([[big, small]], row_labels=["identity 0"], col_labels=["a", "b"])
    assert sheet[:20].max() == 230  # label text in the top strip
    assert sheet[5 + 20 + 4, -10].tolist() == [100, 100, 100]  # resized by the area filter
    glyph = images._text_bitmap("1")
    assert glyph.astype(int).tolist() == [[0, 1, 0], [1, 1, 0], [0, 1, 0], [0, 1, 0], [1, 1, 1]]
