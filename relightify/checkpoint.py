"""Checkpoint files: safetensors tensors plus one JSON document in the header's metadata.

A file holds flat tensors named ``<group>.<parameter>`` and, under the metadata key
``relightify``, a JSON object with at least ``format`` (what the file is) and
``format_version``; the rest (network constructor arguments, scale factors, the dataset
manifest's sha256, configs, validation figures) is up to the writer. Reading never unpickles:
safetensors stores raw little-endian arrays, and a file that is not safetensors (a
``torch.save`` zip or a bare pickle) is refused with an error naming the file. Writes are
atomic (a temporary file renamed into place), so a process killed while saving leaves the
previous file intact.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from torch import nn

from uvmaps.image_io import atomic_path

__all__ = [
    "META_KEY",
    "CheckpointError",
    "file_sha256",
    "load_module",
    "read_checkpoint",
    "require",
    "split_prefix",
    "write_checkpoint",
]

META_KEY = "relightify"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file and the key."""


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_checkpoint(path: str | Path, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    """Write tensors (contiguous CPU copies are made) and the JSON-able ``meta`` atomically."""
    from safetensors.torch import save_file

    flat = {k: v.detach().to("cpu").contiguous() for k, v in tensors.items()}
    with atomic_path(path) as tmp:
        mode = tmp.stat().st_mode
        save_file(flat, str(tmp), metadata={META_KEY: json.dumps(meta, sort_keys=True)})
        tmp.chmod(mode)  # save_file re-creates the file; keep atomic_path's permissions


def _sniff_pickle(path: Path) -> str | None:
    with open(path, "rb") as f:
        head = f.read(8)
    if head.startswith(b"PK\x03\x04"):
        return "a zip archive (torch.save's format, which holds pickles)"
    if head[:1] == b"\x80" and head[1:2] in {bytes([p]) for p in range(2, 6)}:
        return "a Python pickle"
    return None


def read_checkpoint(
    path: str | Path, expect_format: str | tuple[str, ...]
) -> tuple[dict[str, torch.Tensor], dict]:
    """(tensors on CPU, meta) of a file written by ``write_checkpoint`` with
    ``meta["format"] == expect_format`` (or one of them). Raises ``CheckpointError`` naming
    the file."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file, safe_open

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    kind = _sniff_pickle(path)
    if kind is not None:
        raise CheckpointError(
            f"{path}: is {kind}, not safetensors; pickled checkpoints are refused because "
            "loading them can run arbitrary code"
        )
    try:
        with safe_open(str(path), framework="pt") as f:
            header = f.metadata() or {}
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as err:
        raise CheckpointError(f"{path}: not a readable safetensors file ({err})") from None
    if META_KEY not in header:
        raise CheckpointError(f"{path}: missing metadata key {META_KEY!r} (not a relightify file)")
    try:
        meta = json.loads(header[META_KEY])
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path}: metadata {META_KEY!r} is not JSON ({err})") from None
    found = meta.get("format")
    expected = (expect_format,) if isinstance(expect_format, str) else tuple(expect_format)
    if found not in expected:
        want = " or ".join(repr(f) for f in expected)
        raise CheckpointError(f"{path}: metadata 'format' is {found!r}, expected {want}")
    return tensors, meta


def require(meta: dict, dotted_key: str, path: str | Path):
    """meta["a"]["b"] for "a.b", or ``CheckpointError`` naming the file and the key."""
    node = meta
    for part in dotted_key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise CheckpointError(f"{path}: missing metadata key {dotted_key!r}")
        node = node[part]
    return node


def split_prefix(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    """The tensors named ``prefix.<rest>``, keyed by ``<rest>``."""
    p = prefix + "."
    return {k[len(p) :]: v for k, v in tensors.items() if k.startswith(p)}


def load_module(
    module: nn.Module, tensors: dict[str, torch.Tensor], prefix: str, path: str | Path
) -> None:
    """Copy ``prefix.<name>`` tensors into ``module``'s state, strictly: a missing, extra or
    wrongly shaped tensor raises ``CheckpointError`` naming the file and the tensor."""
    state = split_prefix(tensors, prefix)
    expected = module.state_dict()
    for name, value in expected.items():
        if name not in state:
            raise CheckpointError(f"{path}: missing tensor {prefix}.{name}")
        if state[name].shape != value.shape:
            raise CheckpointError(
                f"{path}: tensor {prefix}.{name} has shape {tuple(state[name].shape)}, the "
                f"network expects {tuple(value.shape)}"
            )
    extra = sorted(set(state) - set(expected))
    if extra:
        raise CheckpointError(
            f"{path}: unexpected tensor {prefix}.{extra[0]} (and {len(extra) - 1} more)"
        )
    module.load_state_dict(state, strict=True)
