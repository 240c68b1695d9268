"""The training data: one split of a dataset's packed arrays, as the networks see it.

``datagen.render_uv`` writes ``packed/<split>.npy``, float16 (N, H, W, 10) in model space
[0, 1] (:mod:`uvmaps.conventions`: [T camera-encoded (3), Ad sRGB (3), As (1), N as
(n + 1) / 2 (3)]), and
``packed/<split>_face_mask.npy`` (N, H, W) uint8. The networks take (B, 10, res, res) float32
in [-1, 1] (``x * 2 - 1``), resized to the preset's ``res`` by area averaging (an exact box
mean when ``H`` is a multiple of ``res``; normals are then no longer exactly unit length, as in
any filtered normal map). The face mask is resized the same way and thresholded at 1/2.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from uvmaps.conventions import (
    NUM_CHANNELS,
    channel_mismatches,
    from_network,
    to_network,
)

__all__ = [
    "DataError",
    "PackedSplit",
    "manifest_sha256",
    "resize_maps",
    "to_unit",
]


class DataError(ValueError):
    """A dataset folder that cannot be read for training; the message names the file."""


def manifest_sha256(root: str | Path) -> str:
    """sha256 (hex) of the bytes of ``root/manifest.json``: the dataset's identity."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise DataError(f"{path}: no manifest.json (is {root} a dataset folder?)")
    return hashlib.sha256(path.read_bytes()).hexdigest()


def resize_maps(x: torch.Tensor, res: int) -> torch.Tensor:
    """(B, C, H, W) -> (B, C, res, res) by area averaging (antialiased bilinear when H is not
    a multiple of res, bilinear when enlarging). Values keep their range."""
    if x.shape[-2:] == (res, res):
        return x
    if x.shape[-1] % res == 0 and x.shape[-2] % res == 0:
        return F.adaptive_avg_pool2d(x, res)
    return F.interpolate(x, size=(res, res), mode="bilinear", antialias=True, align_corners=False)


def to_unit(x: torch.Tensor) -> torch.Tensor:
    """Network space [-1, 1] -> the dataset's [0, 1] (clamped)."""
    return from_network(x).clamp(0.0, 1.0)


class PackedSplit:
    """One split of a dataset's packed arrays, memory-mapped, served in network space.

    ``batch(indices)`` -> (maps (B, 10, res, res) float32 in [-1, 1], face_mask (B, 1, res,
    res) float32 in {0, 1}), in the order of ``indices`` (positions in ``ids``).
    """

    def __init__(self, root: str | Path, split: str, res: int) -> None:
        self.root = Path(root)
        manifest_path = self.root / "manifest.json"
        self.manifest_sha256 = manifest_sha256(self.root)
        manifest = json.loads(manifest_path.read_text())
        try:
            info = manifest["packed"]["splits"][split]
            self.ids: list[str] = list(info["ids"])
            data_path = self.root / info["data"]
            mask_path = self.root / info["face_mask"]
        except KeyError as err:
            raise DataError(
                f"{manifest_path}: no packed split {split!r} (missing key {err})"
            ) from None
        problems = channel_mismatches(manifest)
        if problems:
            raise DataError(
                f"{manifest_path}: the dataset's maps are not encoded as this code expects: "
                + "; ".join(problems)
            )
        self.split, self.res = split, res
        self.data = _load_array(data_path, ndim=4)
        self.face_mask = _load_array(mask_path, ndim=3)
        n, h, w, c = self.data.shape
        if c != NUM_CHANNELS or self.face_mask.shape != (n, h, w) or n != len(self.ids):
            raise DataError(
                f"{data_path}: shape {self.data.shape} with face mask {self.face_mask.shape} and "
                f"{len(self.ids)} ids; expected (N, H, W, {NUM_CHANNELS}), (N, H, W), N = ids"
            )
        self.source_res = (h, w)

    def __len__(self) -> int:
        return len(self.ids)

    def batch(self, indices) -> tuple[torch.Tensor, torch.Tensor]:
        idx = np.asarray(indices, dtype=np.int64)
        order = np.argsort(idx, kind="stable")  # sorted reads are faster on a memory map
        data = np.empty((len(idx), *self.data.shape[1:]), np.float32)
        mask = np.empty((len(idx), *self.face_mask.shape[1:]), np.float32)
        data[order] = self.data[idx[order]]
        mask[order] = self.face_mask[idx[order]]
        maps = torch.from_numpy(data).permute(0, 3, 1, 2)
        maps = to_network(resize_maps(maps, self.res))
        face = (resize_maps(torch.from_numpy(mask)[:, None], self.res) >= 0.5).float()
        return maps.contiguous(), face


def _load_array(path: Path, ndim: int) -> np.ndarray:
    if not path.is_file():
        raise DataError(f"{path}: packed array missing (re-run datagen.render_uv to pack)")
    array = np.load(path, mmap_mode="r", allow_pickle=False)
    if array.ndim != ndim:
        raise DataError(f"{path}: {array.ndim}-D array, expected {ndim}-D")
    return array
