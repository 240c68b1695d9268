"""A UVDB-style folder of your own: the Table 1 protocol on real partial textures.

Layout (one folder per identity; UV maps are PNGs in this toolkit's UV layout, square,
sRGB-encoded as a camera records them, any size that is a multiple of the model's 64 px)::

    UVDB/
        <identity>/
            texture.png                 the ground-truth UV texture (e.g. fused from many cameras)
            photo_<deg>.jpg             a photo of the face at that yaw (.png, .jpg, .jpeg, ...,
                                        any size), unwrapped here through the fitted geometry
            yaw_<deg>.png               or: a partial texture already unwrapped from that photo
            yaw_<deg>_known_mask.png    white where that partial texture is observed

``<deg>`` is an integer, negative for the other side (``photo_-30.jpg``); one yaw is either a
photo or an unwrapped partial texture, not both. A photo is unwrapped by the chain of
``relightify.reconstruct`` (dlib's landmarks, the morphable-model fit, the unwrap through the
fitted mesh: ``evaluation.fitted.fitted_view``) at the protocol's unwrap resolution (128 px,
then the model's 64 px, a texel known when all of its sub-texels are) and ``min_cos``; the
result is cached under ``<cache>/uvdb-photos/``, keyed by the photo's bytes and those settings.
A photo in which no face is detected (or whose fit observes no texel) is named in a
:class:`UVDBWarning` and skipped; an identity left without a view is skipped the same way.
Scored region: the layout's face region where the ground truth is not black. With
``--uvdb-paper-split`` only the last 137 identities in sorted order are used, as the paper's
UVDB-MP test split (the last 137 of 337).
"""

from __future__ import annotations

import hashlib
import json
import re
import warnings
from dataclasses import asdict
from pathlib import Path

import numpy as np

from evaluation.protocol import ProtocolConfig, ProtocolError, ProtocolInputs, area_downsample

__all__ = ["PAPER_TEST_IDENTITIES", "UVDBWarning", "load_uvdb"]

PAPER_TEST_IDENTITIES = 137
_VIEW = re.compile(r"^yaw_(-?\d+)\.png$")
_PHOTO = re.compile(r"^photo_(-?\d+)\.[a-z]+$", re.IGNORECASE)
FIGURE_SIDE = 256
"""A photo is kept for the examples figure downscaled to at most this many pixels across."""


class UVDBWarning(UserWarning):
    """A photo or an identity of a UVDB folder that was skipped; the message names it."""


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


def _photo_view(path: Path, protocol: ProtocolConfig, cache: Path | None, detector):
    """A photo's fitted view (``evaluation.fitted.FittedView``), from the cache when there,
    and the photo downscaled for figures (sRGB float32 [0, 1])."""
    from evaluation.fitted import FittedView, fitted_view
    from relightify.reconstruct.photo import PhotoError, fitting_image, read_photo
    from uvmaps.image_io import atomic_path

    try:
        photo = read_photo(path)
    except PhotoError as err:
        raise ProtocolError(str(err)) from None
    small = fitting_image(photo.image, FIGURE_SIDE)[0].astype(np.float32) / 255.0
    settings = {k: asdict(protocol)[k] for k in ("res", "unwrap_res", "min_cos",
                                                 "depth_tolerance")}  # fmt: skip
    digest = hashlib.sha256(path.read_bytes())
    digest.update(json.dumps(settings, sort_keys=True).encode())
    cached = None if cache is None else cache / "uvdb-photos" / f"{digest.hexdigest()[:20]}.npz"
    if cached is not None and cached.is_file():
        with np.load(cached, allow_pickle=False) as z:
            info = json.loads(bytes(z["info"]).decode())
            return FittedView(z["partial"], z["known"], z["normals"], info), small
    view = fitted_view(photo.image, protocol.res, protocol.unwrap_res, protocol.min_cos,
                       protocol.depth_tolerance, detector)  # fmt: skip
    if cached is not None:
        info = np.frombuffer(json.dumps(view.info).encode(), np.uint8)
        with atomic_path(cached) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, partial=view.partial, known=view.known, normals=view.normals,
                                info=info)  # fmt: skip
    return view, small


def load_uvdb(
    root: Path, res: int, layout_mask: np.ndarray, paper_split: bool = False,
    cache: Path | None = None, protocol: ProtocolConfig | None = None, detector=None,
) -> list[ProtocolInputs]:  # fmt: skip
    """Every identity of a UVDB-style folder (see the module notes) as protocol inputs at
    ``res``; reflectance truth is unknown there, so those scores are left out. Photos are
    unwrapped with ``protocol``'s unwrap settings (default ``ProtocolConfig``) and
    ``detector`` (default dlib's), their views cached under ``cache`` (None: not cached)."""
    root = Path(root)
    protocol = ProtocolConfig(**{**asdict(protocol or ProtocolConfig()), "res": res})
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
        partial, known, normals, fits, photos = {}, {}, {}, {}, {}
        for path in sorted(folder.iterdir()):
            match = _PHOTO.match(path.name)
            if match is None:
                continue
            yaw = int(match.group(1))
            if (folder / f"yaw_{yaw}.png").is_file() or yaw in fits:
                raise ProtocolError(f"{path}: yaw {yaw} has another photo or a yaw_{yaw}.png; "
                                    "give each yaw one view")  # fmt: skip
            if detector is None:
                from datagen.face_detect import DlibDetector

                detector = DlibDetector()
            view, photos[yaw] = _photo_view(path, protocol, cache, detector)
            fits[yaw] = view.info
            if not view.fitted:
                warnings.warn(f"{path}: {view.info['reason']}; skipped", UVDBWarning,
                              stacklevel=2)  # fmt: skip
                continue
            partial[yaw], known[yaw], normals[yaw] = view.partial, view.known, view.normals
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
            photos[yaw] = partial[yaw]
        if not partial:
            if not fits:
                raise ProtocolError(f"{folder}: no photo_<deg> photo or yaw_<deg>.png partial "
                                    "texture")  # fmt: skip
            warnings.warn(f"{folder}: no photo with a fitted face; identity skipped",
                          UVDBWarning, stacklevel=2)  # fmt: skip
            continue
        truth = np.zeros((res, res, 10), np.float32)
        truth[..., :3] = texture
        out.append(ProtocolInputs(
            folder.name, folder.name, "uvdb", partial, known, truth, texture, face,
            np.zeros((res, res, 3), np.float32), photos, has_reflectance=False, fits=fits,
            view_normals=normals,
        ))  # fmt: skip
    if not out:
        raise ProtocolError(f"--uvdb {root}: no identity with a usable view")
    return out
