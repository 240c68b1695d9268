"""Reading a photo for reconstruction: any common image file to an sRGB uint8 (H, W, 3) array.

What a user's folder of photos holds: JPEG with an EXIF orientation (turned upright, as a
viewer shows it), grayscale (replicated to three channels), RGBA or palette images (composited
over white: a transparent background is not part of the face), 16-bit PNG or TIFF (scaled to 8
bits), and files that are not images at all (:class:`PhotoError`, naming the file). A photo
larger than ``max_side`` is kept at full resolution for the unwrap and downscaled for detection
and fitting (:func:`fitting_scale`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["PHOTO_SUFFIXES", "Photo", "PhotoError", "fitting_image", "list_photos", "read_photo"]

PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp")


class PhotoError(ValueError):
    """A file that is not a readable photo; the message names it."""


@dataclass
class Photo:
    """image: sRGB uint8 (H, W, 3), upright; path: where it came from; notes: what was done
    to read it (EXIF rotation, alpha, bit depth), for ``fit.json``."""

    image: np.ndarray
    path: Path
    notes: list[str]

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.image.shape[1], self.image.shape[0]


def _to_uint8(array: np.ndarray, mode: str, notes: list[str]) -> np.ndarray:
    if array.dtype == np.uint8:
        return array
    if array.dtype == bool:
        return array.astype(np.uint8) * 255
    if np.issubdtype(array.dtype, np.integer):
        peak = 65535.0 if array.max(initial=0) > 255 or mode.startswith("I;16") else 255.0
        notes.append(f"{mode} ({array.dtype}) scaled to 8 bits")
        return np.clip(np.round(array.astype(np.float64) * 255.0 / peak), 0, 255).astype(np.uint8)
    notes.append(f"floating-point {mode} clipped to [0, 1] and scaled to 8 bits")
    return np.clip(np.round(np.nan_to_num(array) * 255.0), 0, 255).astype(np.uint8)


def read_photo(path: str | Path) -> Photo:
    """Read ``path`` into an upright sRGB uint8 (H, W, 3) :class:`Photo` (module notes)."""
    from PIL import Image, ImageOps, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise PhotoError(f"{path}: no such file")
    notes: list[str] = []
    try:
        with Image.open(path) as im:
            im.load()
            orientation = im.getexif().get(0x0112, 1)
            upright = ImageOps.exif_transpose(im)
            if orientation not in (1, None):
                notes.append(f"EXIF orientation {orientation} applied")
            mode = upright.mode
            if mode in ("P", "PA"):
                upright = upright.convert("RGBA")
                mode = "RGBA"
            if mode in ("RGBA", "LA", "La", "RGBa"):
                rgba = upright.convert("RGBA")
                white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
                upright = Image.alpha_composite(white, rgba).convert("RGB")
                notes.append(f"{mode}: alpha composited over white")
                mode = "RGB"
            if mode not in ("RGB", "L", "1") and not mode.startswith(("I", "F")):
                upright = upright.convert("RGB")
                notes.append(f"{mode} converted to RGB")
                mode = "RGB"
            array = np.asarray(upright)
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as err:
        raise PhotoError(f"{path}: not a readable image ({err})") from None
    if array.ndim == 2:
        array = _to_uint8(array, mode, notes)
        array = np.repeat(array[..., None], 3, axis=2)
        notes.append("grayscale: replicated to three channels")
    else:
        array = _to_uint8(array[..., :3], mode, notes)
    if min(array.shape[:2]) < 16:
        raise PhotoError(f"{path}: {array.shape[1]}x{array.shape[0]} is too small for a face")
    return Photo(np.ascontiguousarray(array), path, notes)


def fitting_image(image: np.ndarray, max_side: int) -> tuple[np.ndarray, float]:
    """The photo for detection and fitting, at most ``max_side`` pixels on its longer side
    (area-resampled), and the scale s (fitting pixels = s * photo pixels; 1 when kept)."""
    from PIL import Image

    h, w = image.shape[:2]
    if max(h, w) <= max_side:
        return image, 1.0
    s = max_side / max(h, w)
    size = (max(1, round(w * s)), max(1, round(h * s)))
    small = np.asarray(Image.fromarray(image).resize(size, Image.Resampling.BOX))
    return small, size[0] / w


def list_photos(inputs: list[Path]) -> list[Path]:
    """Files and folders -> photo files (a folder gives its files with a photo suffix, sorted;
    a file is kept whatever its suffix, so that a wrong file is reported, not skipped)."""
    out: list[Path] = []
    for item in inputs:
        item = Path(item)
        if item.is_dir():
            found = sorted(p for p in item.iterdir() if p.suffix.lower() in PHOTO_SUFFIXES)
            if not found:
                raise PhotoError(f"{item}: a folder with no photos ({', '.join(PHOTO_SUFFIXES)})")
            out += found
        else:
            out.append(item)
    return out
