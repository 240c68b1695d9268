"""The training data: one split of a dataset's packed arrays, as the networks see it.

``datagen.render_uv`` writes ``packed/<split>.npy``, float16 (N, H, W, 10) in model space
[0, 1] (:mod:`uvmaps.conventions`: [T camera-encoded (3), Ad sRGB (3), As (1), N as
(n + 1) / 2 (3)]), and
``packed/<split>_face_mask.npy`` (N, H, W) uint8. The networks take (B, 10, res, res) float32
in [-1, 1] (``x * 2 - 1``), resized to the preset's ``res`` by area averaging (an exact box
mean when ``H`` is a multiple of ``res``; normals are then no longer exactly unit length, as in
any filtered normal map). The face mask is resized the same way and thresholded at 1/2.

Mirror augmentation (``mirror_maps``, ``PackedSplit.batch(..., mirror=flags)``): the UV layout
is left-right symmetric, so a sample's maps with the column axis reversed (u -> 1 - u) and the
normals' tangent-space x negated (n_x -> -n_x, i.e. x01 -> 1 - x01 in model space) are a sample
of the same distribution, its lighting mirrored with it. The face mask flips with the maps.

Opening a split checks what it reads and raises ``DataError`` naming the file: a
``manifest.json`` that is not a JSON object, a packed array that is missing, truncated (shorter
than its ``.npy`` header says) or not an array, and maps with NaN, infinite or out-of-range
(outside [0, 1]) values, counted in chunks of about 32 MB over the memory map (float16 on
its bits, so that the check costs little beside a training run).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from uvmaps.conventions import (
    MAP_CHANNELS,
    PACKED_CHANNELS,
    channel_mismatches,
    decode_normals,
    encode_normals,
    from_network,
    to_network,
)
from uvmaps.dataset_id import dataset_sha256 as _dataset_sha256
from uvmaps.packed import (
    DataError,
    check_packed_shapes,
    load_packed_array,
    packed_split_files,
    read_manifest,
)

__all__ = [
    "DataError",
    "PackedSplit",
    "check_model_space",
    "dataset_meta",
    "dataset_mismatch",
    "dataset_sha256",
    "manifest_sha256",
    "mirror_maps",
    "read_manifest",
    "resize_maps",
    "to_unit",
]


def manifest_sha256(root: str | Path) -> str:
    """sha256 (hex) of the bytes of ``root/manifest.json``. It changes when a finished dataset
    is merged again at another commit (the ``code_version`` stamp); ``dataset_sha256`` does not."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise DataError(f"{path}: no manifest.json (is {root} a dataset folder?)")
    return hashlib.sha256(path.read_bytes()).hexdigest()


def dataset_sha256(root: str | Path) -> str:
    """``uvmaps.dataset_id.dataset_sha256`` (the manifest without its ``code_version``, then
    the packed arrays), raising ``DataError``: the identity that a rebuild can be checked by."""
    try:
        return _dataset_sha256(root)
    except ValueError as err:
        raise DataError(str(err)) from err


def dataset_meta(manifest_sha256: str, dataset_sha256: str | None = None) -> dict[str, str]:
    """The dataset's identity as a checkpoint's metadata records it."""
    meta = {"manifest_sha256": manifest_sha256}
    if dataset_sha256 is not None:
        meta["dataset_sha256"] = dataset_sha256
    return meta


def dataset_mismatch(meta: dict, dataset: dict[str, str]) -> str | None:
    """Why the checkpoint metadata ``meta`` was not made from ``dataset`` (``dataset_meta``), or
    None. The content hash decides when both have one (a dataset merged again at another commit
    is the same dataset); a checkpoint without one (the shipped checkpoints) is judged by the
    manifest's bytes."""
    key = "dataset_sha256" if meta.get("dataset_sha256") and dataset.get("dataset_sha256") else (
        "manifest_sha256"
    )  # fmt: skip
    if meta.get(key) == dataset.get(key):
        return None
    return f"{key} {meta.get(key)} in the checkpoint, {dataset.get(key)} in the dataset"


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


# The normals' tangent-space x component (the one a left-right mirror negates).
_NORMAL_X = PACKED_CHANNELS.index("N_x01")
if not MAP_CHANNELS["normals"][0] <= _NORMAL_X < MAP_CHANNELS["normals"][1]:
    raise ImportError("uvmaps.conventions: N_x01 is not a channel of the normals")


def mirror_maps(
    maps: torch.Tensor, face: torch.Tensor, flip: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Left-right mirror of the samples where ``flip`` (B,) bool is set: maps (B, 10, H, W) in
    model space [0, 1] get their column axis reversed (u -> 1 - u) and the normals' x
    component negated (``decode_normals`` / ``encode_normals``: x01 -> 1 - x01, exact for
    float16 data); the face mask (B, ..., W) is reversed along its columns too. Other samples
    are returned unchanged (bit for bit)."""
    flip = torch.as_tensor(flip, dtype=torch.bool)
    if flip.shape != (maps.shape[0],):
        raise ValueError(f"flip must be ({maps.shape[0]},) bool, got {tuple(flip.shape)}")
    if not bool(flip.any()):
        return maps, face
    mirrored = maps.flip(-1)
    nx = slice(_NORMAL_X, _NORMAL_X + 1)
    mirrored = torch.cat(
        [mirrored[:, :_NORMAL_X], encode_normals(-decode_normals(mirrored[:, nx])),
         mirrored[:, _NORMAL_X + 1 :]], 1,
    )  # fmt: skip
    sel = flip.view(-1, *([1] * (maps.ndim - 1)))
    out_maps = torch.where(sel, mirrored, maps)
    out_face = torch.where(flip.view(-1, *([1] * (face.ndim - 1))), face.flip(-1), face)
    return out_maps, out_face


class PackedSplit:
    """One split of a dataset's packed arrays, memory-mapped, served in network space.

    ``batch(indices, mirror=None)`` -> (maps (B, 10, res, res) float32 in [-1, 1], face_mask
    (B, 1, res, res) float32 in {0, 1}), in the order of ``indices`` (positions in ``ids``);
    ``mirror`` (B,) bool mirrors those samples (``mirror_maps``, before resizing).
    """

    def __init__(self, root: str | Path, split: str, res: int) -> None:
        self.root = Path(root)
        manifest_path = self.root / "manifest.json"
        manifest = read_manifest(self.root)
        self.manifest_sha256 = manifest_sha256(self.root)
        self.ids, data_path, mask_path = packed_split_files(self.root, manifest, split)
        problems = channel_mismatches(manifest)
        if problems:
            raise DataError(
                f"{manifest_path}: the dataset's maps are not encoded as this code expects: "
                + "; ".join(problems)
            )
        self.split, self.res = split, res
        self.data = load_packed_array(data_path, ndim=4)
        self.face_mask = load_packed_array(mask_path, ndim=3)
        check_packed_shapes(self.data, self.face_mask, self.ids, data_path)
        self.source_res = self.data.shape[1:3]
        check_model_space(self.data, data_path, self.ids)

    def __len__(self) -> int:
        return len(self.ids)

    def batch(self, indices, mirror=None) -> tuple[torch.Tensor, torch.Tensor]:
        idx = np.asarray(indices, dtype=np.int64)
        order = np.argsort(idx, kind="stable")  # sorted reads are faster on a memory map
        data = np.empty((len(idx), *self.data.shape[1:]), np.float32)
        mask = np.empty((len(idx), *self.face_mask.shape[1:]), np.float32)
        data[order] = self.data[idx[order]]
        mask[order] = self.face_mask[idx[order]]
        maps = torch.from_numpy(data).permute(0, 3, 1, 2)
        mask_t = torch.from_numpy(mask)[:, None]
        if mirror is not None:
            maps, mask_t = mirror_maps(maps, mask_t, torch.as_tensor(np.asarray(mirror, bool)))
        maps = to_network(resize_maps(maps, self.res))
        face = (resize_maps(mask_t, self.res) >= 0.5).float()
        return maps.contiguous(), face


_CHUNK_BYTES = 32 << 20


def check_model_space(data: np.ndarray, path: str | Path, ids: list[str] | None = None) -> None:
    """Raise ``DataError`` naming ``path`` unless every value of ``data`` (a packed array,
    possibly memory-mapped, samples along axis 0) is finite and in [0, 1]: model space. Read
    in chunks of about 32 MB; float16 is tested on its bits (finite and in [0, 1] is exactly
    bit pattern <= 0x3C00, or 0x8000 for -0)."""
    if not np.issubdtype(data.dtype, np.floating):
        raise DataError(f"{path}: dtype {data.dtype}, expected floating point (float16)")
    n = data.shape[0] if data.ndim else 1
    rows = max(1, _CHUNK_BYTES // max(1, data[:1].nbytes))
    nonfinite = outside = 0
    first = None
    for start in range(0, n, rows):
        chunk = np.asarray(data[start : start + rows])
        if chunk.size == 0:
            continue
        if chunk.dtype == np.float16:
            bits = chunk.view(np.uint16)
            if bits.max() <= 0x3C00:
                continue
            bad = (bits > 0x3C00) & (bits != 0x8000)
            if not bad.any():
                continue
        else:
            low, high = chunk.min(), chunk.max()
            if low >= 0 and high <= 1:  # False for NaN
                continue
            bad = ~((chunk >= 0) & (chunk <= 1))
        finite = np.isfinite(chunk)
        nonfinite += int(chunk.size - np.count_nonzero(finite))
        outside += int(np.count_nonzero(bad & finite))
        if first is None:
            first = start + int(np.argmax(bad.reshape(len(chunk), -1).any(1)))
    if first is None:
        return
    where = f"sample {first}" + (f" ({ids[first]})" if ids is not None and first < len(ids) else "")
    raise DataError(
        f"{path}: {nonfinite} NaN or infinite value(s) and {outside} outside [0, 1] of "
        f"{data.size} (first in {where}); packed arrays must hold model space [0, 1] "
        "(re-run datagen.render_uv to pack)"
    )
