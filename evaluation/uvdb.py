"""A UVDB-style folder of your own: the Table 1 protocol on real partial textures.

Layout (one folder per identity; PNGs in this toolkit's UV layout, square, sRGB-encoded as a
camera records them, any size that is a multiple of the model's 64 px)::

    UVDB/
        <identity>/
            texture.png                 the ground-truth UV texture (e.g. fused from many cameras)
            yaw_<deg>.png               a partial texture unwrapped from one photo at that yaw
            yaw_<deg>_known_mask.png    white where that partial texture is observed

``<deg>`` is an integer, negative for the other side (``yaw_-30.png``). Photos are not read
directly: unwrapping a photo needs a fitted geometry (``relightify.reconstruct``, which will
write these files); until then the partial textures come unwrapped. Scored region: the layout's
face region where the ground truth is not black. With ``--uvdb-paper-split`` only the last 137
identities in sorted order are used, as the paper's UVDB-MP test split (the last 137 of 337).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from evaluation.protocol import ProtocolError, ProtocolInputs, area_downsample

__all__ = ["PAPER_TEST_IDENTITIES", "load_uvdb"]

PAPER_TEST_IDENTITIES = 137
_VIEW = re.compile(r"^yaw_(-?\d+)\.png$")


def _read(path: Path, res: int, what: str) -> np.ndarray:
    from uvmaps.image_io import read_png

    image = read_png(path)
    h, w = image.shape[:2]
    if h != w or h % res:
        raise ProtocolError(f"{path}: {what} is {w}x{h}; expected a square multiple of {res} px")
    return image


def _mask(path: Path, res: int) -> np.ndarray:
    m = _read(path, res, "known mask")
    grey = m[..., :1] if m.shape[2] <= 2 else m[..., :3].max(-1, keepdims=True)
    known = grey[..., 0] > 0.5
    return area_downsample(known.astype(np.float32), res) >= 1.0 - 1e-6


def load_uvdb(root: Path, res: int, layout_mask: np.ndarray, paper_split: bool = False
              ) -> list[ProtocolInputs]:  # fmt: skip
    """Every identity of a UVDB-style folder (see the module notes) as protocol inputs at
    ``res``; reflectance truth is unknown there, so those scores are left out."""
    root = Path(root)
    if not root.is_dir():
        raise ProtocolError(f"--uvdb {root}: no such folder")
    identities = sorted(p for p in root.iterdir() if p.is_dir() and (p / "texture.png").is_file())
    if not identities:
        raise ProtocolError(f"--uvdb {root}: no identity folder with a texture.png inside")
    if paper_split:
        identities = identities[-PAPER_TEST_IDENTITIES:]
    out = []
    for folder in identities:
        gt = _read(folder / "texture.png", res, "ground-truth texture")[..., :3]
        texture = area_downsample(gt, res).astype(np.float32)
        face = layout_mask & (texture.max(-1) > 0)
        partial, known = {}, {}
        for view in sorted(folder.glob("yaw_*.png")):
            match = _VIEW.match(view.name)
            if match is None:
                continue
            yaw = int(match.group(1))
            mask_path = folder / f"yaw_{yaw}_known_mask.png"
            if not mask_path.is_file():
                raise ProtocolError(f"{mask_path}: missing (each yaw_<deg>.png needs its mask)")
            known[yaw] = _mask(mask_path, res)
            image = _read(view, res, "partial texture")[..., :3]
            if image.shape != gt.shape:
                raise ProtocolError(f"{view}: {image.shape[1]} px, the texture is {gt.shape[1]}")
            partial[yaw] = area_downsample(image, res).astype(np.float32) * known[yaw][..., None]
        if not partial:
            raise ProtocolError(f"{folder}: no yaw_<deg>.png partial texture")
        truth = np.zeros((res, res, 10), np.float32)
        truth[..., :3] = texture
        out.append(ProtocolInputs(
            folder.name, folder.name, "uvdb", partial, known, truth, texture, face,
            np.zeros((res, res, 3), np.float32), dict(partial), has_reflectance=False,
        ))  # fmt: skip
    return out
