"""Reading, writing, validating and listing lat-long HDR environment maps.

An environment map here is a float32 array of shape (H, W, 3) holding linear RGB radiance
(linear sRGB / Rec. 709 primaries, arbitrary but consistent units) in the lat-long layout of
:mod:`envmaps.latlong`, with W = 2 H. Files are OpenEXR (``.exr``, through
:mod:`uvmaps.image_io`) or Radiance RGBE (``.hdr`` / ``.pic``, read and written here).

The Radiance format follows the description in G. Ward, "Real Pixels", Graphics Gems II (1991)
and the Radiance file-format notes: a text header starting with ``#?``, ``VARIABLE=value`` lines,
an empty line, a resolution string such as ``-Y 128 +X 256``, then scanlines of 4-byte RGBE
pixels (a shared 8-bit exponent), either flat, "old-style" run-length encoded (a pixel
``1 1 1 n`` repeats the previous one) or "new-style" encoded (each scanline starts with
``2 2 W>>8 W&255`` and holds its four components one after another, each as runs and literals).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uvmaps.image_io import ImageFileError, atomic_path, read_exr, write_exr

__all__ = [
    "ENVMAP_SUFFIXES",
    "EnvmapError",
    "list_envmaps",
    "read_envmap",
    "read_hdr",
    "validate_envmap",
    "write_envmap",
    "write_hdr",
]

ENVMAP_SUFFIXES = (".exr", ".hdr", ".pic")
"""File name endings (case-insensitive) read as environment maps."""


class EnvmapError(ValueError):
    """An environment map that is unusable; the message names the file (or array) and why."""


# --------------------------------------------------------------------------------------------
# Validation


def validate_envmap(array: np.ndarray, source: str = "array") -> np.ndarray:
    """Check a lat-long map and return it as a contiguous float32 (H, W, 3) array.

    Accepts (H, W, 3) and (H, W, 4) (alpha is dropped). Rejects other channel counts (a
    one-channel map is refused rather than broadcast, since a grey map is more often a mistake
    than intended), non-finite or negative values, an empty map, a map under 2 texels high, and
    any aspect other than W = 2 H. ``source`` names the array in the error message (e.g. the
    file path).
    """
    data = np.asarray(array)
    if data.ndim != 3:
        raise EnvmapError(f"{source}: expected an (H, W, 3) array, got shape {data.shape}")
    h, w, c = data.shape
    if c == 4:
        data = data[..., :3]
    elif c != 3:
        raise EnvmapError(
            f"{source}: expected 3 colour channels (RGB, or RGBA with alpha dropped), "
            f"got {c}; convert a luminance-only map to RGB explicitly"
        )
    if h == 0 or w == 0:
        raise EnvmapError(f"{source}: empty map of shape {data.shape}")
    if h < 2:
        raise EnvmapError(
            f"{source}: a lat-long map needs at least 2 texels in each dimension (2 x 4, H x W), "
            f"got {h} x {w}"
        )
    if w != 2 * h:
        raise EnvmapError(
            f"{source}: a lat-long map needs width = 2 x height, got {w} x {h} (W x H)"
        )
    if not np.issubdtype(data.dtype, np.number) or np.issubdtype(data.dtype, np.complexfloating):
        raise EnvmapError(f"{source}: expected real numbers, got dtype {data.dtype}")
    data = np.ascontiguousarray(data, dtype=np.float32)
    bad = ~np.isfinite(data)
    if bad.any():
        row, col, _ = np.argwhere(bad)[0]
        raise EnvmapError(
            f"{source}: {int(bad.sum())} non-finite values (NaN or inf), first at row {row}, "
            f"column {col}"
        )
    if (data < 0).any():
        row, col, _ = np.argwhere(data < 0)[0]
        raise EnvmapError(
            f"{source}: {int((data < 0).sum())} negative values (min {data.min():.4g}), first "
            f"at row {row}, column {col}; radiance must be >= 0 (clip the map if that is noise)"
        )
    return data


# --------------------------------------------------------------------------------------------
# Public file functions


def read_envmap(path: str | Path) -> np.ndarray:
    """Read an ``.exr`` / ``.hdr`` / ``.pic`` lat-long map as validated float32 (H, W, 3)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in ENVMAP_SUFFIXES:
        raise EnvmapError(f"{path}: unsupported file type {path.suffix!r}; use .exr or .hdr")
    if not path.is_file():
        raise EnvmapError(f"{path}: no such file")
    try:
        data = read_exr(path) if suffix == ".exr" else read_hdr(path)
    except ImageFileError as err:
        raise EnvmapError(str(err)) from err
    return validate_envmap(data, source=str(path))


def write_envmap(path: str | Path, array: np.ndarray, half: bool = True) -> None:
    """Validate and write a map atomically: EXR (ZIP; float16 if ``half``) or Radiance RGBE.

    The format follows the extension: ``.exr``, or ``.hdr`` / ``.pic`` (RGBE has about 1%
    precision and ignores ``half``). float16 holds values up to 65504 with 11 significant bits.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in ENVMAP_SUFFIXES:
        raise EnvmapError(f"{path}: unsupported file type {path.suffix!r}; use .exr or .hdr")
    data = validate_envmap(array, source=str(path))
    if suffix == ".exr":
        if half and data.max() > np.finfo(np.float16).max:
            raise EnvmapError(
                f"{path}: max value {data.max():.4g} overflows float16; scale the map or "
                "write with half=False"
            )
        write_exr(path, data, half=half)
    else:
        write_hdr(path, data)


def list_envmaps(folder: str | Path) -> list[Path]:
    """The environment-map files directly inside ``folder`` (.exr/.hdr/.pic), sorted by name.

    Hidden files (names starting with '.', e.g. unfinished atomic writes) are skipped. A missing
    folder, a path that is not a folder and a folder with no maps raise :class:`EnvmapError`.
    """
    folder = Path(folder)
    if not folder.exists():
        raise EnvmapError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise EnvmapError(f"{folder}: not a folder")
    found = sorted(
        p
        for p in folder.iterdir()
        if p.is_file() and p.suffix.lower() in ENVMAP_SUFFIXES and not p.name.startswith(".")
    )
    if not found:
        raise EnvmapError(f"{folder}: contains no environment maps ({', '.join(ENVMAP_SUFFIXES)})")
    return found


# --------------------------------------------------------------------------------------------
# Radiance RGBE: pixel encoding

_EXPONENT_BIAS = 128  # RGBE stores exponent + 128; 0 means black


def rgbe_to_float(rgbe: np.ndarray) -> np.ndarray:
    """(..., 4) uint8 RGBE to (..., 3) float32: (m + 0.5) * 2^(e - 136), black where e = 0."""
    rgbe = np.asarray(rgbe, dtype=np.uint8)
    exponent = rgbe[..., 3].astype(np.int32)
    # The +0.5 centres each mantissa bucket, as Radiance's colr_color does.
    scale = np.ldexp(np.float32(1.0), exponent - (_EXPONENT_BIAS + 8)).astype(np.float32)
    rgb = (rgbe[..., :3].astype(np.float32) + 0.5) * scale[..., None]
    return np.where(exponent[..., None] == 0, np.float32(0.0), rgb).astype(np.float32)


def float_to_rgbe(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) non-negative floats to (..., 4) uint8 RGBE (Radiance's setcolr, vectorised)."""
    rgb = np.asarray(rgb, dtype=np.float64)
    peak = rgb.max(axis=-1)
    mantissa, exponent = np.frexp(peak)  # peak = mantissa * 2^exponent, mantissa in [0.5, 1)
    tiny = peak <= 1e-32
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(tiny, 0.0, mantissa * 256.0 / np.where(tiny, 1.0, peak))
    out = np.zeros((*rgb.shape[:-1], 4), dtype=np.uint8)
    out[..., :3] = np.clip(np.floor(rgb * factor[..., None]), 0, 255).astype(np.uint8)
    out[..., 3] = np.where(tiny, 0, np.clip(exponent + _EXPONENT_BIAS, 0, 255)).astype(np.uint8)
    return out


# --------------------------------------------------------------------------------------------
# Radiance RGBE: header


def _parse_header(data: bytes, path: Path) -> tuple[int, int, bool, bool, np.ndarray, int]:
    """Return (height, width, flip_rows, flip_cols, colour_divisor, data_offset)."""
    if not data.startswith(b"#?"):
        raise ImageFileError(f"{path}: not a Radiance HDR file (no '#?' signature)")
    pos = 0
    divisor = np.ones(3, dtype=np.float64)
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            raise ImageFileError(f"{path}: truncated header (no empty line before the size)")
        line = data[pos:end].strip().decode("ascii", errors="replace")
        pos = end + 1
        if not line:
            break
        key, _, value = line.partition("=")
        key = key.strip().upper()
        if key == "FORMAT" and value.strip() != "32-bit_rle_rgbe":
            raise ImageFileError(f"{path}: unsupported pixel format {value.strip()!r}")
        try:
            if key == "EXPOSURE":
                # Radiance: stored = original * EXPOSURE (cumulative), so divide to undo it.
                divisor *= float(value)
            elif key == "COLORCORR":
                divisor *= np.array([float(v) for v in value.split()[:3]])
        except ValueError as err:
            raise ImageFileError(f"{path}: bad header line {line!r}") from err
    end = data.find(b"\n", pos)
    tokens = data[pos : end if end >= 0 else len(data)].decode("ascii", "replace").split()
    if len(tokens) != 4 or tokens[0] not in ("-Y", "+Y") or tokens[2] not in ("+X", "-X"):
        raise ImageFileError(
            f"{path}: unsupported resolution line {' '.join(tokens)!r} (need '-Y H +X W')"
        )
    try:
        height, width = int(tokens[1]), int(tokens[3])
    except ValueError as err:
        raise ImageFileError(f"{path}: bad resolution line {' '.join(tokens)!r}") from err
    if height <= 0 or width <= 0 or np.any(divisor <= 0):
        raise ImageFileError(f"{path}: bad size {width} x {height} or exposure in header")
    offset = end + 1 if end >= 0 else len(data)
    return height, width, tokens[0] == "+Y", tokens[2] == "-X", divisor, offset


# --------------------------------------------------------------------------------------------
# Radiance RGBE: scanlines


def _new_rle_scanline(data: bytes, pos: int, width: int, path: Path) -> tuple[np.ndarray, int]:
    """Decode one new-style RLE scanline starting after its 4-byte marker: (W, 4) uint8."""
    line = np.empty((4, width), dtype=np.uint8)
    for channel in range(4):
        out = bytearray()
        while len(out) < width:
            if pos >= len(data):
                raise ImageFileError(f"{path}: truncated run-length data")
            count = data[pos]
            if count > 128:  # a run: count - 128 copies of the next byte
                out += data[pos + 1 : pos + 2] * (count - 128)
                pos += 2
            elif count > 0:  # a literal: the next count bytes
                out += data[pos + 1 : pos + 1 + count]
                pos += 1 + count
            else:
                raise ImageFileError(f"{path}: bad run-length code 0")
        if len(out) != width:
            raise ImageFileError(f"{path}: run-length data overruns the scanline")
        line[channel] = np.frombuffer(bytes(out), dtype=np.uint8)
    return line.T, pos


def _flat_scanline(data: bytes, pos: int, width: int, path: Path) -> tuple[np.ndarray, int]:
    """Decode one flat or old-style RLE scanline (pixel ``1 1 1 n`` repeats the previous)."""
    line = np.empty((width, 4), dtype=np.uint8)
    x, shift = 0, 0
    while x < width:
        pixel = data[pos : pos + 4]
        if len(pixel) < 4:
            raise ImageFileError(f"{path}: truncated pixel data")
        pos += 4
        if pixel[0] == 1 and pixel[1] == 1 and pixel[2] == 1:
            if x == 0:
                raise ImageFileError(f"{path}: repeat code at the start of a scanline")
            count = pixel[3] << shift
            if x + count > width:
                raise ImageFileError(f"{path}: repeat code overruns the scanline")
            line[x : x + count] = line[x - 1]
            x += count
            shift += 8  # consecutive repeat codes build larger counts
        else:
            line[x] = np.frombuffer(pixel, dtype=np.uint8)
            x += 1
            shift = 0
    return line, pos


def _is_new_rle(data: bytes, pos: int, width: int) -> bool:
    head = data[pos : pos + 4]
    return (
        8 <= width <= 0x7FFF
        and len(head) == 4
        and head[0] == 2
        and head[1] == 2
        and head[2] & 0x80 == 0
        and (head[2] << 8 | head[3]) == width
    )


def _decode_pixels(data: bytes, pos: int, height: int, width: int, path: Path) -> np.ndarray:
    """All scanlines as (H, W, 4) uint8, vectorised when the file is flat without repeats."""
    flat_size = height * width * 4
    if not _is_new_rle(data, pos, width) and len(data) - pos >= flat_size:
        pixels = np.frombuffer(data, dtype=np.uint8, count=flat_size, offset=pos)
        pixels = pixels.reshape(height, width, 4)
        if not (pixels[..., :3] == 1).all(axis=-1).any():
            return pixels.copy()
    rows = np.empty((height, width, 4), dtype=np.uint8)
    for y in range(height):
        if _is_new_rle(data, pos, width):
            rows[y], pos = _new_rle_scanline(data, pos + 4, width, path)
        else:
            rows[y], pos = _flat_scanline(data, pos, width, path)
    return rows


def read_hdr(path: str | Path) -> np.ndarray:
    """Read a Radiance RGBE file as float32 (H, W, 3), top row first, EXPOSURE undone.

    Supports the four Y-major orientations (``-Y H +X W`` is the standard one), flat, old-style
    and new-style run-length encoded scanlines. Raises ImageFileError naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageFileError(f"{path}: no such file")
    data = path.read_bytes()
    height, width, flip_rows, flip_cols, divisor, pos = _parse_header(data, path)
    rgb = rgbe_to_float(_decode_pixels(data, pos, height, width, path))
    if flip_rows:
        rgb = rgb[::-1]
    if flip_cols:
        rgb = rgb[:, ::-1]
    if np.any(divisor != 1.0):
        rgb = rgb / divisor.astype(np.float32)
    return np.ascontiguousarray(rgb, dtype=np.float32)


_MIN_RUN = 4  # shorter repeats are cheaper as literals (as in Radiance's fwritescan)


def _rle_channel(values: np.ndarray) -> bytes:
    """New-style run-length encoding of one component of one scanline."""
    starts = np.flatnonzero(np.r_[True, values[1:] != values[:-1]])
    lengths = np.diff(np.r_[starts, len(values)])
    out = bytearray()
    literal_start = 0

    def flush_literal(stop: int) -> None:
        for i in range(literal_start, stop, 128):
            chunk = values[i : min(i + 128, stop)]
            out.append(len(chunk))
            out.extend(chunk.tobytes())

    for start, length in zip(starts.tolist(), lengths.tolist(), strict=True):
        if length < _MIN_RUN:
            continue
        flush_literal(start)
        value = int(values[start])
        for done in range(0, length, 127):
            out += bytes((128 + min(127, length - done), value))
        literal_start = start + length
    flush_literal(len(values))
    return bytes(out)


def write_hdr(path: str | Path, array: np.ndarray) -> None:
    """Write (H, W, 3) non-negative linear RGB as Radiance RGBE, new-style RLE, atomically."""
    path = Path(path)
    data = np.asarray(array, dtype=np.float32)
    if data.ndim != 3 or data.shape[2] != 3:
        raise ImageFileError(f"{path}: cannot write shape {data.shape} as Radiance RGBE")
    height, width, _ = data.shape
    rgbe = float_to_rgbe(np.maximum(data, 0.0))
    header = (
        "#?RADIANCE\n# written by envmaps.io (relightify toolkit)\n"
        f"FORMAT=32-bit_rle_rgbe\n\n-Y {height} +X {width}\n"
    ).encode("ascii")
    chunks = [header]
    if 8 <= width <= 0x7FFF:
        marker = bytes((2, 2, width >> 8, width & 0xFF))
        for y in range(height):
            chunks.append(marker)
            chunks.extend(_rle_channel(rgbe[y, :, c]) for c in range(4))
    else:  # the new-style encoding cannot describe these widths
        chunks.append(rgbe.tobytes())
    with atomic_path(path) as tmp:
        tmp.write_bytes(b"".join(chunks))
