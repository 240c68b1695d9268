"""The identity of a dataset folder as training reads it: ``dataset_sha256``.

``manifest.json`` carries a ``code_version`` stamp (the git commit that merged it), so the sha256
of its bytes changes whenever a finished dataset is merged again at another commit, although its
samples are the same bytes (``datagen.render_uv`` is bitwise repeatable for a config and seed).
``dataset_sha256`` leaves that stamp out and hashes what training reads: the rest of the manifest
as canonical JSON, then the bytes of every packed array that the manifest lists.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

__all__ = ["DATASET_HASH_EXCLUDES", "dataset_sha256"]

DATASET_HASH_EXCLUDES = ("code_version",)
"""Manifest keys that say how a dataset was made, not what it holds."""

_CHUNK = 1 << 22


def dataset_sha256(root: str | Path) -> str:
    """sha256 (hex) of ``root``'s manifest without ``code_version`` (sorted keys, compact
    separators) followed, split by split in the manifest's order, by the bytes of each split's
    packed ``data`` and ``face_mask`` files. ``ValueError`` naming the file when the manifest or
    a packed file it lists is missing or unreadable."""
    root = Path(root)
    path = root / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: cannot read the dataset manifest ({err})") from err
    if not isinstance(manifest, dict):
        raise ValueError(f"{path}: not a JSON object")
    content = {k: v for k, v in manifest.items() if k not in DATASET_HASH_EXCLUDES}
    h = hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":")).encode())
    splits = (manifest.get("packed") or {}).get("splits") or {}
    for split, entry in splits.items():
        for key in ("data", "face_mask"):
            name = entry.get(key) if isinstance(entry, dict) else None
            if name is None:
                continue
            file = root / name
            h.update(f"\0{split}/{key}\0".encode())
            try:
                with open(file, "rb") as f:
                    while chunk := f.read(_CHUNK):
                        h.update(chunk)
            except OSError as err:
                raise ValueError(f"{file}: listed in {path} but cannot be read ({err})") from err
    return h.hexdigest()
