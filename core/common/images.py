"""PNG reading/writing and contact sheets; images are ``(H, W, 3)`` uint8 RGB arrays.

OpenCV is used when it can be imported (the worker Python). Blender's own Python has
numpy but no OpenCV, so this module also carries a dependency-free PNG codec
(:func:`encode_png_pure` / :func:`decode_png_pure`, numpy + zlib), an area resize and
a tiny bitmap font for contact-sheet labels; both paths give identical pixels.

Long because of the pure numpy + zlib PNG codec that Blender's own Python needs when
OpenCV is missing.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

import numpy as np

from .fileio import atomic_write_bytes
from .optional import module_if_available

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# PNG colour type -> channels (0 grey, 2 RGB, 3 palette, 4 grey+alpha, 6 RGBA).
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


class ImageError(ValueError):
    """An image file that cannot be read or an array that is not an image."""


def _cv2() -> ModuleType | None:
    """OpenCV when importable, else ``None`` (Blender's bundled Python)."""
    return module_if_available("cv2")


def has_opencv() -> bool:
    """Whether OpenCV is importable in this process."""
    return _cv2() is not None


def as_rgb_uint8(image: np.ndarray, source: str = "image") -> np.ndarray:
    """Return ``image`` as ``(H, W, 3)`` uint8 RGB (grey and RGBA inputs are converted).

    Float arrays are taken to be in [0, 1].
    """
    image = np.asarray(image)
    if image.dtype != np.uint8:
        if not np.issubdtype(image.dtype, np.floating):
            raise ImageError(f"{source}: expected uint8 or float pixels, got {image.dtype}")
        image = (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ImageError(f"{source}: expected an (H, W, 3) image, got shape {image.shape}")
    return np.ascontiguousarray(image[:, :, :3])


# --- dependency-free PNG codec ------------------------------------------------------


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def encode_png_pure(pixels: np.ndarray, level: int = 6) -> bytes:
    """PNG bytes of 8-bit ``(H, W)`` grey, ``(H, W, 1|3|4)`` grey/RGB/RGBA pixels.

    Each row gets filter None, Sub or Up, whichever has the smallest sum of absolute
    (signed) residuals, libpng's heuristic restricted to the filters that vectorise.
    """
    pixels = np.asarray(pixels)
    if pixels.dtype != np.uint8:
        raise ImageError(f"PNG encode: expected uint8 pixels, got {pixels.dtype}")
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    if pixels.ndim != 3 or pixels.shape[2] not in (1, 3, 4) or 0 in pixels.shape[:2]:
        raise ImageError(f"PNG encode: expected (H, W[, 1|3|4]) pixels, got {pixels.shape}")
    height, width, channels = pixels.shape
    colour_type = {1: 0, 3: 2, 4: 6}[channels]
    rows = np.ascontiguousarray(pixels).reshape(height, width * channels)
    sub = rows.copy()
    sub[:, channels:] -= rows[:, :-channels]  # uint8 arithmetic wraps mod 256, as PNG wants
    up = rows.copy()
    up[1:] -= rows[:-1]
    candidates = np.stack([rows, sub, up])  # (3, H, W*C): filter types 0, 1, 2
    cost = np.abs(candidates.view(np.int8).astype(np.int32)).sum(axis=2)
    choice = np.argmin(cost, axis=0)
    filtered = candidates[choice, np.arange(height)]
    raw = np.empty((height, width * channels + 1), dtype=np.uint8)
    raw[:, 0] = choice
    raw[:, 1:] = filtered
    header = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    return b"".join(
        (
            PNG_SIGNATURE,
            _chunk(b"IHDR", header),
            _chunk(b"IDAT", zlib.compress(raw.tobytes(), level)),
            _chunk(b"IEND", b""),
        )
    )


def _unfilter(raw: np.ndarray, height: int, stride: int, bpp: int, source: str) -> np.ndarray:
    """Undo PNG row filters: ``raw`` is ``height * (1 + stride)`` bytes -> ``(H, stride)``."""
    raw = raw.reshape(height, stride + 1)
    kinds = raw[:, 0]
    out = np.empty((height, stride), dtype=np.uint8)
    prev = np.zeros(stride, dtype=np.uint8)
    for y in range(height):
        line = raw[y, 1:]
        kind = kinds[y]
        if kind == 0:
            cur = line.copy()
        elif kind == 1:  # Sub: running sum along each byte lane
            lanes = line.reshape(-1, bpp)
            cur = np.cumsum(lanes, axis=0, dtype=np.uint8).reshape(-1)
        elif kind == 2:  # Up
            cur = line + prev
        elif kind in (3, 4):
            cur = _unfilter_sequential(line, prev, bpp, paeth=kind == 4)
        else:
            raise ImageError(f"{source}: corrupt PNG (row {y} has filter type {kind})")
        out[y] = cur
        prev = cur
    return out


def _unfilter_sequential(line: np.ndarray, prev: np.ndarray, bpp: int, paeth: bool) -> np.ndarray:
    """Average (3) or Paeth (4): each byte depends on the decoded byte ``bpp`` to its left,
    so the dependence on the row above is vectorised and the left one runs in Python."""
    n = line.size
    cur = line.astype(np.int64).tolist()
    b = prev.astype(np.int64)
    if not paeth:
        up = b.tolist()
        for i in range(min(bpp, n)):
            cur[i] = (cur[i] + (up[i] >> 1)) & 255
        for i in range(bpp, n):
            cur[i] = (cur[i] + ((cur[i - bpp] + up[i]) >> 1)) & 255
        return np.array(cur, dtype=np.uint8)
    c = np.zeros(n, dtype=np.int64)
    c[bpp:] = b[:-bpp]
    pa = np.abs(b - c).tolist()  # |p - a| with p = a + b - c
    bl, cl = b.tolist(), c.tolist()
    for i in range(min(bpp, n)):  # a = c = 0: the predictor is b
        cur[i] = (cur[i] + bl[i]) & 255
    for i in range(bpp, n):
        a, bb, cc = cur[i - bpp], bl[i], cl[i]
        pb = abs(a - cc)
        pc = abs(a + bb - cc - cc)
        if pa[i] <= pb and pa[i] <= pc:
            pred = a
        elif pb <= pc:
            pred = bb
        else:
            pred = cc
        cur[i] = (cur[i] + pred) & 255
    return np.array(cur, dtype=np.uint8)


def decode_png_pure(data: bytes, source: str = "PNG") -> np.ndarray:
    """Decode PNG bytes to ``(H, W, C)`` uint8 (C = 1, 2, 3 or 4, as stored).

    Supports bit depth 8 (16 is reduced to 8 by its high byte, as OpenCV does),
    all colour types including palettes (expanded to RGB or RGBA with ``tRNS``),
    all five filter types; interlaced PNGs are refused.
    """
    data = bytes(data)
    if not data.startswith(PNG_SIGNATURE):
        raise ImageError(
            f"{source}: not a readable image (not a PNG; without OpenCV only PNG is supported)"
        )
    pos, header, palette, alpha_table, idat = len(PNG_SIGNATURE), None, None, None, []
    while pos + 8 <= len(data):
        (length,), kind = struct.unpack(">I", data[pos : pos + 4]), data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        crc = data[pos + 8 + length : pos + 12 + length]
        if len(body) != length or len(crc) != 4:
            raise ImageError(f"{source}: not a readable image (truncated PNG chunk {kind!r})")
        if struct.unpack(">I", crc)[0] != zlib.crc32(kind + body):
            raise ImageError(f"{source}: not a readable image (bad CRC in PNG chunk {kind!r})")
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"PLTE":
            palette = np.frombuffer(body, dtype=np.uint8).reshape(-1, 3)
        elif kind == b"tRNS":
            alpha_table = np.frombuffer(body, dtype=np.uint8)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if header is None or not idat:
        raise ImageError(f"{source}: not a readable image (PNG without IHDR or IDAT)")
    width, height, depth, colour_type, _, _, interlace = header
    if colour_type not in _CHANNELS or depth not in (8, 16) or (colour_type == 3 and depth != 8):
        raise ImageError(
            f"{source}: unsupported PNG (bit depth {depth}, colour type {colour_type}); "
            "save it as 8-bit RGB or install OpenCV in this Python"
        )
    if interlace:
        raise ImageError(
            f"{source}: unsupported PNG (interlaced); save it non-interlaced or install OpenCV"
        )
    channels = _CHANNELS[colour_type]
    bpp = channels * depth // 8
    stride = width * bpp
    try:
        raw = np.frombuffer(zlib.decompress(b"".join(idat)), dtype=np.uint8)
    except zlib.error as exc:
        raise ImageError(f"{source}: not a readable image (corrupt PNG data: {exc})") from None
    if raw.size < height * (stride + 1):
        raise ImageError(f"{source}: not a readable image (PNG pixel data is truncated)")
    rows = _unfilter(raw[: height * (stride + 1)], height, stride, bpp, source)
    if depth == 16:
        rows = rows[:, 0::2]  # big-endian: the high byte, as OpenCV's 8-bit read gives
    pixels = rows.reshape(height, width, channels)
    if colour_type == 3:
        if palette is None:
            raise ImageError(f"{source}: not a readable image (palette PNG without PLTE)")
        index = pixels[:, :, 0]
        if index.max(initial=0) >= len(palette):
            raise ImageError(f"{source}: not a readable image (palette index out of range)")
        if alpha_table is not None:
            alpha = np.full(len(palette), 255, dtype=np.uint8)
            alpha[: min(len(alpha_table), len(palette))] = alpha_table[: len(palette)]
            return np.concatenate([palette[index], alpha[index][:, :, None]], axis=2)
        return palette[index]
    return pixels


def _to_rgb(pixels: np.ndarray) -> np.ndarray:
    """``(H, W, C)`` as decoded -> ``(H, W, 3)`` RGB (alpha dropped, grey repeated)."""
    if pixels.shape[2] in (1, 2):
        return np.ascontiguousarray(np.repeat(pixels[:, :, :1], 3, axis=2))
    return np.ascontiguousarray(pixels[:, :, :3])


# --- public I/O ---------------------------------------------------------------------


def read_png(path: str | Path) -> np.ndarray:
    """Read an image file as ``(H, W, 3)`` uint8 RGB (alpha is dropped).

    With OpenCV any format it reads works; without it, PNG only.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: image file not found")
    cv2 = _cv2()
    if cv2 is None:
        return _to_rgb(decode_png_pure(path.read_bytes(), source=str(path)))
    data = np.fromfile(path, dtype=np.uint8)
    if not data.size:
        raise ImageError(f"{path}: not a readable image (the file is empty)")
    try:
        bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
    except cv2.error as exc:  # OpenCV's own message names no file
        raise ImageError(f"{path}: not a readable image ({str(exc).strip()[-80:]})") from exc
    if bgr is None:
        raise ImageError(f"{path}: not a readable image (corrupt or unsupported format)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an ``(H, W, 3)`` RGB image."""
    rgb = as_rgb_uint8(image)
    cv2 = _cv2()
    if cv2 is None:
        return encode_png_pure(rgb)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 RGB
        raise ImageError("could not encode PNG")
    return buf.tobytes()


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an RGB image as PNG atomically (temp file + rename)."""
    return atomic_write_bytes(path, encode_png(image))


# --- resizing and labels ------------------------------------------------------------


def _area_weights(n_out: int, n_in: int) -> np.ndarray:
    """``(n_out, n_in)`` weights averaging the source span each output pixel covers."""
    scale = n_in / n_out
    edges = np.arange(n_out + 1) * scale
    lo, hi = edges[:-1, None], edges[1:, None]
    src = np.arange(n_in)[None, :]
    overlap = np.clip(np.minimum(hi, src + 1) - np.maximum(lo, src), 0.0, None)
    return overlap / overlap.sum(axis=1, keepdims=True)


def resize_area(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Box-filter resize of an ``(H, W, C)`` uint8 image to ``(height, width, C)``
    (the dependency-free stand-in for ``cv2.INTER_AREA``; exact for integer factors)."""
    wy = _area_weights(height, image.shape[0])
    wx = _area_weights(width, image.shape[1])
    out = np.einsum("yh,hwc,xw->yxc", wy, image.astype(np.float64), wx)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def _fit(image: np.ndarray, height: int, width: int) -> np.ndarray:
    if image.shape[:2] == (height, width):
        return image
    cv2 = _cv2()
    if cv2 is None:
        return resize_area(image, height, width)
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


# 3x5 glyphs, one 3-bit row per digit (top to bottom; bit 2 = left column).
_GLYPHS = {
    "0": "75557", "1": "26227", "2": "71747", "3": "71717", "4": "55711",
    "5": "74717", "6": "74757", "7": "71111", "8": "75757", "9": "75717",
    "A": "25755", "B": "65656", "C": "74447", "D": "65556", "E": "74647",
    "F": "74644", "G": "74557", "H": "55755", "I": "72227", "J": "11157",
    "K": "55655", "L": "44447", "M": "57755", "N": "65555", "O": "25552",
    "P": "75744", "Q": "25573", "R": "65655", "S": "34216", "T": "72222",
    "U": "55557", "V": "55552", "W": "55775", "X": "55255", "Y": "55222",
    "Z": "71247", " ": "00000", "-": "00700", "_": "00007", ".": "00002",
    ":": "02020", "/": "11244", "(": "24442", ")": "42224", "+": "02720",
    "=": "07070", ",": "00024", "%": "51245", "#": "57575", "'": "22000",
}  # fmt: skip


def _text_bitmap(text: str) -> np.ndarray:
    """``(5, 4 * len(text) - 1)`` bool mask of ``text`` in the 3x5 font (upper-cased;
    unknown characters render as a box)."""
    columns = []
    for i, char in enumerate(text.upper()):
        rows = _GLYPHS.get(char, "77777")
        glyph = np.array([[(int(r) >> (2 - b)) & 1 for b in range(3)] for r in rows], dtype=bool)
        if i:
            columns.append(np.zeros((5, 1), dtype=bool))
        columns.append(glyph)
    return np.concatenate(columns, axis=1) if columns else np.zeros((5, 0), dtype=bool)


def _draw_label(
    canvas: np.ndarray, text: str, x: int, y: int, width: int, height: int, text_px: int
) -> None:
    """Centre ``text`` (about ``text_px`` high) in the box (x, y, width, height)."""
    if not text:
        return
    cv2 = _cv2()
    if cv2 is None:
        _draw_label_bitmap(canvas, text, x, y, width, height, text_px)
        return
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = max(text_px / 30.0, 0.3)
    (tw, th), _ = cv2.getTextSize(text, font, scale, 1)
    if tw > width - 4:
        scale *= (width - 4) / tw
        (tw, th), _ = cv2.getTextSize(text, font, scale, 1)
    org = (x + max((width - tw) // 2, 0), y + (height + th) // 2)
    cv2.putText(canvas, text, org, font, scale, (230, 230, 230), 1, cv2.LINE_AA)


def _draw_label_bitmap(
    canvas: np.ndarray, text: str, x: int, y: int, width: int, height: int, text_px: int
) -> None:
    """The no-OpenCV label: the 3x5 font scaled by a whole factor to fit the box."""
    mask = _text_bitmap(text)
    scale = max(1, min(text_px // 8, (width - 2) // max(mask.shape[1], 1), (height - 2) // 5))
    mask = np.repeat(np.repeat(mask, scale, axis=0), scale, axis=1)
    mh, mw = mask.shape
    mw = min(mw, max(width, 0), canvas.shape[1] - x)
    mh = min(mh, max(height, 0), canvas.shape[0] - y)
    if mw <= 0 or mh <= 0:
        return
    ox = x + max((width - mw) // 2, 0)
    oy = y + max((height - mh) // 2, 0)
    region = canvas[oy : oy + mh, ox : ox + mw]
    region[mask[: region.shape[0], : region.shape[1]]] = (230, 230, 230)


def contact_sheet(
    grid: Sequence[Sequence[np.ndarray | None]],
    row_labels: Sequence[str] | None = None,
    col_labels: Sequence[str] | None = None,
    pad: int = 4,
    label_size: int = 20,
    background: tuple[int, int, int] = (40, 40, 40),
) -> np.ndarray:
    """Tile a grid of images (rows x columns) into one ``(H, W, 3)`` uint8 RGB sheet.

    Every cell is resized to the first image's size; ``None`` leaves a cell empty.
    ``row_labels`` are drawn in a left column, ``col_labels`` in a top row
    (``label_size`` pixels high/wide for text; ~6 px per character for rows).
    """
    rows = [list(r) for r in grid]
    if not rows or not any(rows):
        raise ImageError("contact sheet: the grid has no images")
    first = next((c for r in rows for c in r if c is not None), None)
    if first is None:
        raise ImageError("contact sheet: every cell is empty")
    cell_h, cell_w = as_rgb_uint8(first).shape[:2]
    n_rows, n_cols = len(rows), max(len(r) for r in rows)
    if row_labels is not None and len(row_labels) != n_rows:
        raise ImageError(f"contact sheet: {len(row_labels)} row labels for {n_rows} rows")
    if col_labels is not None and len(col_labels) != n_cols:
        raise ImageError(f"contact sheet: {len(col_labels)} column labels for {n_cols} columns")
    left = 0
    if row_labels is not None:
        left = max(label_size * 2, 8 * max((len(t) for t in row_labels), default=0)) + pad
    top = label_size + pad if col_labels is not None else 0
    height = top + pad + n_rows * (cell_h + pad)
    width = left + pad + n_cols * (cell_w + pad)
    sheet = np.empty((height, width, 3), dtype=np.uint8)
    sheet[:] = background
    for r, row in enumerate(rows):
        y = top + pad + r * (cell_h + pad)
        for c, cell in enumerate(row):
            if cell is None:
                continue
            x = left + pad + c * (cell_w + pad)
            sheet[y : y + cell_h, x : x + cell_w] = _fit(as_rgb_uint8(cell), cell_h, cell_w)
        if row_labels is not None:
            _draw_label(sheet, str(row_labels[r]), pad, y, left - pad, cell_h, label_size)
    if col_labels is not None:
        for c, text in enumerate(col_labels):
            x = left + pad + c * (cell_w + pad)
            _draw_label(sheet, str(text), x, pad, cell_w, label_size, label_size)
    return sheet
