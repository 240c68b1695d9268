"""A complete dataset's packed arrays (model space, per split) and its ``manifest.json``."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np

from datagen.dataset.config import RenderUVConfig
from datagen.dataset.plan import NAMED_TEST, SAMPLE_SPLITS, Plan
from datagen.dataset.sample import is_done, sample_dir
from uvmaps.conventions import (
    CAMERA_GAIN,
    FACE_MASK_CHANNEL,
    MAPS,
    PACKED_CHANNELS,
    manifest_channels,
    model_space,
)
from uvmaps.image_io import atomic_path, read_exr

__all__ = ["SCHEMA_VERSION", "code_version", "merge", "pack_sample"]

SCHEMA_VERSION = 1


def code_version() -> str:
    """The package version and the git commit of this checkout (``unknown`` outside git)."""
    from importlib.metadata import version

    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"],
            capture_output=True, text=True, check=True, timeout=10,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    return f"relightify-toolkit {version('relightify-toolkit')} ({commit})"


def pack_sample(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 10) float32 in model space, and the face mask.

    Model space: T as a camera records it (:func:`uvmaps.conventions.camera_encode`: fixed gain,
    sRGB, clipped to [0, 1]); Ad sRGB-encoded; As as is; N as (n + 1) / 2. All in [0, 1].
    """
    from uvmaps.image_io import read_png

    face_mask = read_png(folder / FACE_MASK_CHANNEL["file"])[..., 0] > 0.5
    maps = {name: read_exr(folder / spec.file) for name, spec in MAPS.items()}
    return model_space(**maps), face_mask


def merge(cfg: RenderUVConfig, plan: Plan) -> dict | None:
    """Write packed arrays and manifest.json if every planned sample exists, else None."""
    if not all(is_done(cfg.out, s.id) for s in plan.samples):
        return None
    records, subjects = [], {}
    for s in plan.samples:
        folder = sample_dir(cfg.out, s.id)
        records.append(json.loads((folder / "record.json").read_text()))
        subjects.setdefault(s.subject, json.loads((folder / "subject.json").read_text()))
    packed_info = {}
    for split in SAMPLE_SPLITS:
        ids = [r for r in records if r["split"] == split]
        if not ids:
            continue
        data = np.zeros((len(ids), cfg.res, cfg.res, len(PACKED_CHANNELS)), np.float16)
        masks = np.zeros((len(ids), cfg.res, cfg.res), np.uint8)
        for i, r in enumerate(ids):
            data[i], masks[i] = pack_sample(sample_dir(cfg.out, r["id"]))
        for name, array in ((f"{split}.npy", data), (f"{split}_face_mask.npy", masks)):
            with atomic_path(cfg.out / "packed" / name) as tmp, open(tmp, "wb") as f:
                np.save(f, array)
        packed_info[split] = {
            "data": f"packed/{split}.npy",
            "face_mask": f"packed/{split}_face_mask.npy",
            "ids": [r["id"] for r in ids],
        }
    manifest = {
        "schema_version": SCHEMA_VERSION,
        "code_version": code_version(),
        "config": cfg.content(),
        "uv_size": [cfg.res, cfg.res],
        "channels": manifest_channels(),
        "packed": {
            "dtype": "float16",
            "layout": "(N, H, W, C), row 0 = top of the texture",
            "channels": PACKED_CHANNELS,
            "notes": f"T: radiance times the camera gain {CAMERA_GAIN}, sRGB-encoded, clipped "
            "to [0, 1] (maps are normalised to mean radiance 1 before their exposure factor). "
            "Ad: sRGB-encoded. As: linear. N: (n + 1) / 2.",
            "splits": packed_info,
        },
        "splits": {
            split: {
                "subjects": sorted(
                    s
                    for s, sp in plan.subject_split.items()
                    if sp == ("test" if split == NAMED_TEST else split)
                ),
                "envmaps": plan.envmap_split[split],
            }
            for split in SAMPLE_SPLITS
            if split in plan.envmap_split
        },
        "envmaps_shared_between_splits": plan.envmaps_shared,
        "subjects": [subjects[name] for name in plan.subjects],
        "samples": records,
    }
    with atomic_path(cfg.out / "manifest.json") as tmp:
        tmp.write_text(json.dumps(manifest, indent=1))
    return manifest
