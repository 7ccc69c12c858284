"""Comparison sheets: (H, W, 3) images in a labelled grid, colour maps, image files.

Images here are numpy arrays, (H, W, 3) uint8 (or float in [0, 1]), row 0 at the top.
OpenImageIO does the text, the pasting, the colour tables and the file formats; it is
imported inside the functions that use it so importing dwskin stays fast.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from dwskin.errors import OptionError, OutputError, RenderError

#: colour maps OpenImageIO's ``ImageBufAlgo.color_map`` knows
COLORMAPS = ("viridis", "inferno", "magma", "plasma", "turbo", "blue-red", "spectrum", "heat")
#: fonts tried in order (OpenImageIO bundles the Droid family); the first one found is used
FONTS = ("DroidSans", "DejaVuSans", "LiberationSans", "Arial", "Helvetica")
#: entries in each colour table
_TABLE_SIZE = 256
#: colour of values that are NaN
NAN_COLOR = (0.5, 0.5, 0.5)


@dataclass(frozen=True)
class SheetLayout:
    """Sizes of a sheet, pixels.

    margin : int            blank border on every side
    gap : int               space between tiles, and between a tile and its caption block
    title_size : int        font size of the title; the title band is ``round(1.6·title_size)``
    label_size : int        font size of row labels and the colour bar's text
    caption_size : int      largest font size of the two caption lines under each tile
                            (smaller when a caption would be wider than its tile)
    min_caption_size : int  smallest caption font size: a column narrower than its widest
                            caption at this size is widened to it (0: captions shrink to
                            fit the tile, down to 8)
    note_size : int         font size of the note line under the title
    row_label_width : int or None   width of the row-label column; None: the widest label + 2·gap
    colorbar_height : int   height of the colour bar strip
    background : (3,) float sheet colour; text : (3,) float   text colour
    """

    margin: int = 16
    gap: int = 8
    title_size: int = 22
    label_size: int = 16
    caption_size: int = 14
    min_caption_size: int = 11
    note_size: int = 13
    row_label_width: int | None = None
    colorbar_height: int = 16
    background: tuple = (1.0, 1.0, 1.0)
    text: tuple = (0.08, 0.08, 0.08)

    def line_height(self, size: int) -> int:
        """Height of one line of text of font ``size``: ``round(1.3·size)``."""
        return int(round(1.3 * size))

    def caption_height(self) -> int:
        """Caption block under a tile: ``gap // 2 + 2·line_height(caption_size)``."""
        return self.gap // 2 + 2 * self.line_height(self.caption_size)

    def title_height(self, title: str, note_lines: int = 0) -> int:
        """Title band: ``round(1.6·title_size)`` (0 without a title), plus
        ``note_lines·line_height(note_size) + gap // 2`` with a note."""
        band = int(round(1.6 * self.title_size)) if title else 0
        return band + (note_lines * self.line_height(self.note_size) + self.gap // 2 if note_lines else 0)

    def colorbar_band(self) -> int:
        """Colour-bar band: ``gap + colorbar_height + line_height(label_size)``."""
        return self.gap + self.colorbar_height + self.line_height(self.label_size)


DEFAULT_LAYOUT = SheetLayout()


@lru_cache(maxsize=1)
def font_name() -> str:
    """The font used for every label: the first of :data:`FONTS` that OpenImageIO finds.

    Returns "" (OpenImageIO's default font) when none of them is installed.
    """
    import OpenImageIO as oiio

    found = set(filter(None, oiio.get_string_attribute("font_list").split(";")))
    for name in FONTS:
        if name in found:
            return name
    return sorted(found)[0] if found else ""


def _text(buf, x: int, y: int, text: str, size: int, color, alignx: str = "left") -> None:
    """Draw one line with its top at ``y``."""
    import OpenImageIO as oiio

    if not text:
        return
    ok = oiio.ImageBufAlgo.render_text(
        buf, int(x), int(y), text, int(size), font_name(), tuple(float(c) for c in color),
        alignx=alignx, aligny="top",
    )
    if not ok:
        raise RenderError(
            f"OpenImageIO cannot draw text: {buf.geterror() or oiio.geterror()}",
            hint="install a TrueType font, e.g. apt-get install fonts-dejavu-core",
        )


def _text_width(text: str, size: int) -> int:
    import OpenImageIO as oiio

    if not text:
        return 0
    roi = oiio.ImageBufAlgo.text_size(text, int(size), font_name())
    return int(roi.xend - roi.xbegin) if roi.defined else int(0.6 * size * len(text))


def _as_float_image(image: np.ndarray, name: str) -> np.ndarray:
    """(H, W, 3) float32 in [0, 1] from uint8 or float."""
    arr = np.asarray(image)
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise ValueError(f"{name} must be (H, W, 3), got {arr.shape}")
    arr = arr[:, :, :3]
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / 255.0
    return np.clip(np.nan_to_num(arr.astype(np.float32)), 0.0, 1.0)


def degrees_label(value: float, digits: int = 0) -> str:
    """``value`` degrees as a caption writes it: ``"150°"``; ``"-"`` when not a number.

    A value that rounds to zero is ``"0°"``, never ``"-0°"``: ``-0.0`` and small negatives
    (a twist of −0.2° read back from a quaternion) print a sign Python's format keeps.
    """
    v = float(value)
    if not np.isfinite(v):
        return "-"
    text = f"{v:.{int(digits)}f}"
    if text.lstrip("-").strip("0.") == "":
        text = text.lstrip("-")
    return f"{text}°"


def _wrap(text: str, size: int, width: int) -> list[str]:
    """``text`` as one line, or two split at the space that makes the wider one narrowest
    when one line is wider than ``width`` pixels; [] for no text."""
    if not text:
        return []
    words = text.split(" ")
    if _text_width(text, size) <= width or len(words) < 2:
        return [text]
    splits = [(" ".join(words[:i]), " ".join(words[i:])) for i in range(1, len(words))]
    return list(min(splits, key=lambda ab: max(_text_width(ab[0], size), _text_width(ab[1], size))))


def _caption_lines(label) -> list[str]:
    if label is None:
        return []
    if isinstance(label, str):
        return label.split("\n")[:2]
    return [str(s) for s in label][:2]


def compose_sheet(
    cells: list[list[np.ndarray]],
    row_labels: list[str],
    cell_labels: list[list] | None = None,
    title: str = "",
    colorbar: tuple | None = None,
    layout: SheetLayout = DEFAULT_LAYOUT,
    note: str = "",
) -> np.ndarray:
    """Lay thumbnails out in a labelled grid: one row per method, one column per frame.

    Parameters
    ----------
    cells : list (rows) of list (columns) of (H, W, 3) uint8 or float in [0, 1]
        The thumbnails; rows may be shorter than the longest one. Each slot is the size of
        the largest tile; smaller tiles are centred in it.
    row_labels : list[str], one per row
        Drawn left of each row (the method name).
    cell_labels : list of list of str or (str, str), or None
        Two short caption lines under each tile ("frame 12  180°", "collapse 0.04"); a str
        is split at its newline.
    title : str
        A line across the top.
    colorbar : (name, vmin, vmax, cmap) or None
        A colour bar under the grid, with ``name`` in the middle and ``vmin`` / ``vmax``
        at its ends (formatted with ``.3g``); ``cmap`` is one of :data:`COLORMAPS`.
    layout : SheetLayout
    note : str
        Smaller text under the title (what the captions' numbers measure): one line, or two
        split at a space when one is wider than the sheet, set smaller if still too wide.

    Returns
    -------
    (H, W, 3) uint8
        ``W = 2·margin + row_label_width + cols·slot_w + (cols − 1)·gap``,
        ``H = 2·margin + title_height(title, note lines) + rows·(tile_h + caption_height)
        + (rows − 1)·gap + (colorbar_band if colorbar)``; ``slot_w`` is ``tile_w``, or the
        widest caption at ``min_caption_size`` when that is wider (tiles centred in it).
    """
    import OpenImageIO as oiio

    rows = len(cells)
    if rows == 0 or max((len(r) for r in cells), default=0) == 0:
        raise ValueError("cells must hold at least one image")
    if len(row_labels) != rows:
        raise ValueError(f"row_labels has {len(row_labels)} labels for {rows} rows")
    cols = max(len(r) for r in cells)
    tiles = [[_as_float_image(img, f"cells[{i}][{j}]") for j, img in enumerate(r)] for i, r in enumerate(cells)]
    tile_h = max(t.shape[0] for r in tiles for t in r)
    tile_w = max(t.shape[1] for r in tiles for t in r)
    lay = layout
    label_w = lay.row_label_width
    if label_w is None:
        label_w = max(_text_width(s, lay.label_size) for s in row_labels) + 2 * lay.gap
    cap_h = lay.caption_height()
    captions = [[_caption_lines(c) for c in r] for r in (cell_labels or [])]
    widest = max((_text_width(s, lay.caption_size) for r in captions for c in r for s in c), default=0)
    # a narrow tile (a standing leg) gets a column its captions can be read in
    slot_w = max(tile_w, -(-widest * lay.min_caption_size // lay.caption_size))
    width = 2 * lay.margin + label_w + cols * slot_w + (cols - 1) * lay.gap
    note_lines = _wrap(note, lay.note_size, width - 2 * lay.margin)
    title_h = lay.title_height(title, len(note_lines))
    height = 2 * lay.margin + title_h + rows * (tile_h + cap_h) + (rows - 1) * lay.gap
    if colorbar is not None:
        height += lay.colorbar_band()

    buf = oiio.ImageBuf(oiio.ImageSpec(width, height, 3, oiio.FLOAT))
    oiio.ImageBufAlgo.fill(buf, tuple(float(c) for c in lay.background))
    # a title wider than a narrow sheet is set smaller rather than cut at the edges
    title_size = lay.title_size
    if title and _text_width(title, title_size) > width - 2 * lay.margin:
        title_size = max(8, int(title_size * (width - 2 * lay.margin) / _text_width(title, title_size)))
    _text(buf, width // 2, lay.margin, title, title_size, lay.text, alignx="center")
    if note_lines:
        note_size, room = lay.note_size, width - 2 * lay.margin
        wide = max(_text_width(line, note_size) for line in note_lines)
        if wide > room:
            note_size = max(8, int(note_size * room / wide))
        top = lay.margin + lay.title_height(title) + lay.gap // 2 * bool(title)
        for k, line in enumerate(note_lines):
            _text(buf, width // 2, top + k * lay.line_height(lay.note_size), line, note_size, lay.text,
                  alignx="center")

    # shrink the captions together (not one by one) so the sheet reads evenly
    cap_size = lay.caption_size
    if widest > slot_w:
        cap_size = max(8, int(lay.caption_size * slot_w / widest))
    line_h = lay.line_height(lay.caption_size)

    x0 = lay.margin + label_w
    for i, row in enumerate(tiles):
        y = lay.margin + title_h + i * (tile_h + cap_h + lay.gap)
        label_top = y + (tile_h - lay.line_height(lay.label_size)) // 2
        _text(buf, lay.margin, label_top, row_labels[i], lay.label_size, lay.text)
        for j, tile in enumerate(row):
            x = x0 + j * (slot_w + lay.gap)
            src = oiio.ImageBuf(np.ascontiguousarray(tile))
            ok = oiio.ImageBufAlgo.paste(
                buf, x + (slot_w - tile.shape[1]) // 2, y + (tile_h - tile.shape[0]) // 2, 0, 0, src
            )
            if not ok:
                raise RenderError(f"OpenImageIO cannot paste a tile: {buf.geterror()}")
            lines = captions[i][j] if i < len(captions) and j < len(captions[i]) else []
            for k, line in enumerate(lines):
                top = y + tile_h + lay.gap // 2 + k * line_h
                _text(buf, x + slot_w // 2, top, line, cap_size, lay.text, alignx="center")

    if colorbar is not None:
        _draw_colorbar(buf, colorbar, x0, cols * slot_w + (cols - 1) * lay.gap,
                       height - lay.margin - lay.colorbar_band() + lay.gap, lay)

    pixels = buf.get_pixels(oiio.FLOAT)
    return (np.clip(pixels, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _draw_colorbar(buf, colorbar: tuple, x: int, width: int, y: int, lay: SheetLayout) -> None:
    """A horizontal bar ``width`` wide at (x, y), its name and range in a line under it."""
    import OpenImageIO as oiio

    name, vmin, vmax, cmap = colorbar
    ramp = colormap(np.linspace(float(vmin), float(vmax), width), vmin, vmax, cmap)
    strip = np.repeat(ramp[None].astype(np.float32), lay.colorbar_height, axis=0)
    oiio.ImageBufAlgo.paste(buf, x, y, 0, 0, oiio.ImageBuf(np.ascontiguousarray(strip)))
    top = y + lay.colorbar_height + 2
    _text(buf, x, top, f"{float(vmin):.3g}", lay.label_size, lay.text, alignx="left")
    _text(buf, x + width // 2, top, str(name), lay.label_size, lay.text, alignx="center")
    _text(buf, x + width, top, f"{float(vmax):.3g}", lay.label_size, lay.text, alignx="right")


def _srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1: ``12.92·c`` below 0.0031308, else ``1.055·c^(1/2.4) − 0.055``."""
    c = np.clip(linear, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


@lru_cache(maxsize=len(COLORMAPS))
def _table(name: str) -> np.ndarray:
    """(_TABLE_SIZE, 3) display colours of OpenImageIO's map ``name`` over [0, 1]."""
    import OpenImageIO as oiio

    ramp = oiio.ImageBuf(np.linspace(0.0, 1.0, _TABLE_SIZE, dtype=np.float32).reshape(1, -1, 1))
    mapped = oiio.ImageBufAlgo.color_map(ramp, 0, name)
    if mapped.has_error:
        raise OptionError(f"OpenImageIO has no colour map {name!r}: {mapped.geterror()}")
    # OpenImageIO's tables are scene-linear; thumbnails and sheets are display sRGB
    return _srgb_encode(mapped.get_pixels(oiio.FLOAT).reshape(_TABLE_SIZE, 3).astype(np.float64))


def colormap(values: np.ndarray, vmin: float, vmax: float, name: str = "viridis") -> np.ndarray:
    """Display colours (n, 3) float64 in [0, 1] for ``values`` (n,).

    ``t = clip((v − vmin) / (vmax − vmin), 0, 1)``, then linear interpolation in a
    256-entry table of OpenImageIO's map ``name`` (one of :data:`COLORMAPS`), sRGB-encoded.
    NaN gives :data:`NAN_COLOR`; ``vmax == vmin`` maps everything to the map's middle.
    """
    if name not in COLORMAPS:
        raise OptionError(f"unknown colour map {name!r}", hint=f"use one of {', '.join(COLORMAPS)}")
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    span = float(vmax) - float(vmin)
    if span != 0.0 and np.isfinite(span):
        t = np.clip((v - float(vmin)) / span, 0.0, 1.0)
    else:
        t = np.full(v.shape, 0.5)
    table = _table(name)
    pos = np.nan_to_num(t, nan=0.0) * (_TABLE_SIZE - 1)
    lo = np.minimum(pos.astype(np.int64), _TABLE_SIZE - 2)
    frac = (pos - lo)[:, None]
    out = table[lo] * (1.0 - frac) + table[lo + 1] * frac
    out[np.isnan(v)] = NAN_COLOR
    return out


def writable_extensions() -> list[str]:
    """The first file extension of every format OpenImageIO here can write, e.g. ``.png``."""
    import OpenImageIO as oiio

    writers = set(oiio.get_string_attribute("output_format_list").split(","))
    out = []
    for entry in oiio.get_string_attribute("extension_list").split(";"):
        fmt, _, exts = entry.partition(":")
        # "null" and "term" are not files a user would want
        if fmt in writers and fmt not in ("null", "term") and exts:
            out.append("." + exts.split(",")[0])
    return out


def write_image(path, image: np.ndarray, force: bool = False, protect=()) -> Path:
    """Write (H, W, 3 or 4) uint8 / float [0, 1] (or (H, W)) ``image`` to ``path``, atomically.

    The format follows the extension (``.png``, ``.exr``, ``.tif``, ``.jpg`` and the rest
    OpenImageIO writes); no extension, and ``-`` (standard output), write PNG. 8-bit formats
    get uint8 (float input is rounded), EXR gets half floats (uint8 input divided by 255).

    OpenImageIO encodes into memory (a memfd), never into the output's folder: its codecs do
    not all check their writes (libpng left a 0-byte file on a full disk and reported success;
    libjpeg ends the process), so the encoded bytes are then written by
    :func:`dwskin.atomic.atomic_file` (every write checked, synced, renamed when complete; an
    existing ``path`` replaced only with ``force`` and only if it is an image; ``path`` never
    a file of ``protect``, the run's inputs).
    """
    import OpenImageIO as oiio

    from dwskin.atomic import atomic_file, check_output, is_stream

    path = Path(path)
    stream = is_stream(path)
    ext = "" if stream else path.suffix.lower()
    out = oiio.ImageOutput.create(path.name if ext else "png")
    if out is None:
        oiio.geterror()  # clear OpenImageIO's pending message; ours says it in one line
        raise OutputError(
            f"cannot write {ext!r} images", path=path,
            hint=f"OpenImageIO writes {' '.join(writable_extensions())}",
        )
    fmt = out.format_name()
    check_output(path, force, protect, kind="image")  # before the image is encoded

    arr = np.asarray(image)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[2] not in (1, 3, 4):
        raise ValueError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got {np.asarray(image).shape}")
    high_range = fmt in ("openexr", "hdr", "fits")
    if arr.dtype == np.uint8 and not high_range:
        data, write_type = np.ascontiguousarray(arr), oiio.UINT8
    else:
        data = arr.astype(np.float32) / 255.0 if arr.dtype == np.uint8 else arr.astype(np.float32)
        data = np.ascontiguousarray(data)
        write_type = oiio.HALF if fmt == "openexr" else (oiio.FLOAT if high_range else oiio.UINT8)

    encoded = _encode(oiio, data, write_type, fmt, path)
    with atomic_file(path, force=force, protect=protect, kind="image") as target:
        target.write(encoded)
    return path


#: bytes an encoder may add to the raw pixels (headers, incompressible blocks), besides 2x
_ENCODING_SLACK = 64 << 10


def _encode(oiio, data: np.ndarray, write_type, fmt: str, path: Path) -> memoryview:
    """The file's bytes, encoded by OpenImageIO into an anonymous in-memory file.

    The memfd is not on any disk, so no codec meets a full one; the file size limit
    (``ulimit -f``) applies to it as to any file, so an image whose encoding could exceed it
    is refused first (libjpeg would end the process).
    """
    import resource

    bound = 2 * data.size * np.dtype(np.float32 if write_type != oiio.UINT8 else np.uint8).itemsize + _ENCODING_SLACK
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft != resource.RLIM_INFINITY and bound > soft:
        raise OutputError(f"the image may need up to {bound:,} bytes, over the file size limit "
                          f"(ulimit -f) of {soft:,}", path=str(path), hint="raise ulimit -f or lower --size")
    try:
        fd = os.memfd_create("dwskin-image", os.MFD_CLOEXEC)
    except OSError as exc:
        raise OutputError(f"cannot encode the image in memory: {exc.strerror or exc}", path=str(path)) from None
    try:
        buf = oiio.ImageBuf(data)
        # the EXR and TIFF writers stamp the time of writing (capDate, DateTime) unless told a
        # date: an empty one keeps two runs byte-identical (docs/cli-json.md, "Determinism")
        buf.specmod().attribute("DateTime", "")
        if not buf.write(f"/proc/self/fd/{fd}", write_type, fmt):
            raise OutputError(f"cannot encode the image: {buf.geterror() or oiio.geterror()}", path=str(path))
        size = os.fstat(fd).st_size
        if size == 0:
            raise OutputError("OpenImageIO encoded nothing", path=str(path))
        with os.fdopen(os.dup(fd), "rb") as fh:
            fh.seek(0)
            return memoryview(fh.read())
    except OSError as exc:
        raise OutputError(f"cannot encode the image: {exc.strerror or exc}", path=str(path)) from None
    finally:
        os.close(fd)
