"""A dataset folder's manifest and packed arrays as files: read and checked, numpy only.

``datagen.render_uv`` writes ``manifest.json`` (its ``packed.splits`` entry lists, per split,
the sample ``ids`` and the ``data`` and ``face_mask`` arrays) and ``packed/<split>.npy``. The
readers here raise ``DataError`` naming the file: a manifest that is missing, unreadable, not
JSON or not an object; a split the manifest does not list; a packed array that is missing,
truncated (shorter than its ``.npy`` header says), not an array or of the wrong rank.
Training (``relightify.data``) and ``datagen.variety`` read datasets through them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from uvmaps.conventions import NUM_CHANNELS

__all__ = [
    "DataError",
    "check_packed_shapes",
    "load_packed_array",
    "packed_split_files",
    "read_manifest",
]


class DataError(ValueError):
    """A dataset folder that cannot be read; the message names the file."""


def read_manifest(root: str | Path) -> dict:
    """``root/manifest.json`` as a dict; ``DataError`` naming the file when it is missing,
    unreadable, not JSON (e.g. truncated) or not a JSON object."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise DataError(f"{path}: no manifest.json (is {root} a dataset folder?)")
    try:
        manifest = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as err:
        raise DataError(f"{path}: cannot read the manifest ({err.strerror or err})") from None
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a JSON manifest (not UTF-8 text)") from None
    except json.JSONDecodeError as err:
        raise DataError(
            f"{path}: not valid JSON ({err.msg} at line {err.lineno} column {err.colno}; "
            "truncated?)"
        ) from None
    if not isinstance(manifest, dict):
        raise DataError(
            f"{path}: the manifest is a JSON {type(manifest).__name__}, expected an object"
        )
    return manifest


def packed_split_files(root: Path, manifest: dict, split: str) -> tuple[list[str], Path, Path]:
    """(sample ids, data array path, face mask path) of ``split`` in ``manifest`` (read from
    ``root``); ``DataError`` when the manifest lists no such split or a malformed entry."""
    manifest_path = root / "manifest.json"
    try:
        info = manifest["packed"]["splits"][split]
        ids: list[str] = list(info["ids"])
        data_path = root / info["data"]
        mask_path = root / info["face_mask"]
    except KeyError as err:
        raise DataError(f"{manifest_path}: no packed split {split!r} (missing key {err})") from None
    except TypeError:
        raise DataError(
            f"{manifest_path}: packed.splits.{split} is not an object with 'ids', 'data' "
            "and 'face_mask'"
        ) from None
    return ids, data_path, mask_path


def _npy_data_size(path: Path) -> tuple[int, int] | None:
    """(header length, data bytes) that a ``.npy`` file's header declares, or None when the
    header cannot be read (``np.load`` then says why)."""
    fmt = np.lib.format
    try:
        with open(path, "rb") as f:
            version = fmt.read_magic(f)
            read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
            shape, _, dtype = read(f)
            offset = f.tell()
    except (ValueError, OSError, EOFError, SyntaxError):
        return None
    if dtype.hasobject:
        return None
    return offset, int(np.prod(shape, dtype=np.int64)) * dtype.itemsize


def load_packed_array(path: Path, ndim: int) -> np.ndarray:
    """The ``.npy`` array at ``path``, memory-mapped, checked to have ``ndim`` dimensions."""
    if not path.is_file():
        raise DataError(f"{path}: packed array missing (re-run datagen.render_uv to pack)")
    declared = _npy_data_size(path)
    size = path.stat().st_size
    if declared is not None and size < sum(declared):
        raise DataError(
            f"{path}: truncated packed array: the file is {size} bytes, its header says "
            f"{sum(declared)} (re-run datagen.render_uv to pack)"
        )
    try:
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as err:
        raise DataError(f"{path}: not a readable .npy array ({err}; truncated?)") from None
    if not isinstance(array, np.ndarray):
        raise DataError(f"{path}: not a .npy array")
    if array.ndim != ndim:
        raise DataError(f"{path}: {array.ndim}-D array, expected {ndim}-D")
    return array


def check_packed_shapes(
    data: np.ndarray, face_mask: np.ndarray, ids: list, data_path: Path
) -> None:
    """``DataError`` naming ``data_path`` unless ``data`` is (N, H, W, 10), ``face_mask``
    (N, H, W) and ``ids`` N long."""
    n, h, w, c = data.shape
    if c != NUM_CHANNELS or face_mask.shape != (n, h, w) or n != len(ids):
        raise DataError(
            f"{data_path}: shape {data.shape} with face mask {face_mask.shape} and "
            f"{len(ids)} ids; expected (N, H, W, {NUM_CHANNELS}), (N, H, W), N = ids"
        )
