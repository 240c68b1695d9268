"""Image files shared by every layer: EXR (linear float), PNG (8/16-bit, already encoded).

Writes are atomic: the data go to a temporary file in the destination folder, which is then
renamed over the target, so that a killed process never leaves a half-written image.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import OpenEXR

__all__ = [
    "ImageFileError",
    "atomic_path",
    "output_folder_problem",
    "read_exr",
    "read_png",
    "write_exr",
    "write_png",
]


class ImageFileError(ValueError):
    """An image that cannot be read or written; the message names the file."""


def output_folder_problem(out: str | Path) -> str | None:
    """Why ``--out`` cannot be made or written as a folder, as one line naming it, or None:
    an existing file, a path under a file, or a folder without write permission. Creates
    nothing (commands check this before any work)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        return f"--out {out}: is an existing file, not a folder"
    existing = out
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        return f"--out {out}: {existing} is not a folder, so the folder cannot be made"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"--out {out}: cannot write in {existing} (permission denied)"
    return None


_UMASK = os.umask(0)
os.umask(_UMASK)


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


_EXR_LAYOUT = {1: "Y", 3: "RGB", 4: "RGBA"}


def write_exr(path: str | Path, image: np.ndarray, half: bool = False) -> None:
    """Write (H, W), (H, W, 1), (H, W, 3) or (H, W, 4) linear data as EXR (float32 or float16)."""
    data = np.asarray(image)
    if data.ndim == 2:
        data = data[..., None]
    if data.ndim != 3 or data.shape[2] not in _EXR_LAYOUT:
        raise ImageFileError(f"{path}: cannot write shape {np.shape(image)} as EXR")
    data = np.ascontiguousarray(data, dtype=np.float16 if half else np.float32)
    name = _EXR_LAYOUT[data.shape[2]]
    pixels = data[..., 0] if name == "Y" else data
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, {name: pixels}) as exr:
            exr.write(str(tmp))


def read_exr(path: str | Path) -> np.ndarray:
    """Read an EXR as float32 (H, W, C), C = 1 for luminance-only files, else 3 (or 4 with A)."""
    path = Path(path)
    if not path.is_file():
        raise ImageFileError(f"{path}: no such file")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as exr:
            channels = {k: np.asarray(v.pixels) for k, v in exr.channels().items()}
    except Exception as err:  # OpenEXR raises bare RuntimeErrors
        raise ImageFileError(f"{path}: not a readable EXR file ({err})") from err
    names = [n for n in ("R", "G", "B", "A") if n in channels]
    if names[:3] == ["R", "G", "B"]:
        planes = [channels[n] for n in names]
    elif "Y" in channels:
        planes = [channels["Y"]]
    elif len(channels) == 1:
        planes = list(channels.values())
    else:
        raise ImageFileError(f"{path}: expected RGB(A) or Y channels, found {sorted(channels)}")
    return np.stack(planes, axis=-1).astype(np.float32)


def write_png(path: str | Path, image: np.ndarray, bits: int = 8) -> None:
    """Write values in [0, 1] (already encoded, e.g. sRGB) as an 8- or 16-bit PNG."""
    import png  # pypng: 16-bit colour PNGs, which Pillow cannot write

    data = np.clip(np.asarray(image, dtype=np.float64), 0.0, 1.0)
    if data.ndim == 2:
        data = data[..., None]
    if bits not in (8, 16) or data.ndim != 3 or data.shape[2] not in (1, 3, 4):
        raise ImageFileError(f"{path}: cannot write shape {np.shape(image)} as a {bits}-bit PNG")
    h, w, c = data.shape
    top = 2**bits - 1
    rows = np.round(data * top).astype(np.uint16 if bits == 16 else np.uint8).reshape(h, w * c)
    writer = png.Writer(w, h, greyscale=c == 1, alpha=c == 4, bitdepth=bits, compression=6)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        writer.write(f, rows)


def read_png(path: str | Path) -> np.ndarray:
    """Read an 8/16-bit PNG as float32 in [0, 1], (H, W, C); no colour decoding."""
    import png

    path = Path(path)
    if not path.is_file():
        raise ImageFileError(f"{path}: no such file")
    try:
        w, h, rows, info = png.Reader(filename=str(path)).asDirect()
        data = np.vstack([np.asarray(r, dtype=np.uint16) for r in rows])
    except Exception as err:
        raise ImageFileError(f"{path}: not a readable PNG ({err})") from err
    c = info["planes"]
    return (data.reshape(h, w, c).astype(np.float32) / (2 ** info["bitdepth"] - 1)).astype(
        np.float32
    )
