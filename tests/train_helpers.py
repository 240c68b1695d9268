"""Helpers of the training tests: a synthetic dataset in ``datagen.render_uv``'s packed format
(seconds instead of a render: smooth random maps in [0, 1], an elliptic face mask, a manifest
with the keys the trainer reads), tiny-preset configs and the command lines that run them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import load_file

from relightify.checkpoint import META_KEY
from relightify.train import AutoencoderTrainConfig, DiffusionTrainConfig
from uvmaps.conventions import PACKED_CHANNELS, manifest_channels

ROOT = Path(__file__).resolve().parents[1]


def smooth_maps(rng: np.random.Generator, n: int, res: int) -> np.ndarray:
    """(n, res, res, 10) float16 in [0, 1]: per channel a sum of three random plane waves."""
    y, x = np.mgrid[0:res, 0:res] / res
    out = np.empty((n, res, res, 10), np.float32)
    for i in range(n):
        for c in range(10):
            f = rng.uniform(0.5, 3.0, (3, 2))
            ph = rng.uniform(0, 2 * np.pi, 3)
            wave = sum(np.sin(2 * np.pi * (f[k, 0] * x + f[k, 1] * y) + ph[k]) for k in range(3))
            out[i, ..., c] = 0.5 + 0.15 * wave
    return np.clip(out, 0.0, 1.0).astype(np.float16)


def write_packed_dataset(root: Path, res: int = 16, counts=(16, 8, 4), seed: int = 0) -> Path:
    """Write ``root/manifest.json`` and ``root/packed/<split>.npy`` (+ face masks)."""
    rng = np.random.default_rng(seed)
    (root / "packed").mkdir(parents=True, exist_ok=True)
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    face = (((x - 0.5) / 0.4) ** 2 + ((y - 0.5) / 0.45) ** 2 <= 1.0).astype(np.uint8)
    packed = {}
    for split, n in zip(("train", "val", "test"), counts, strict=True):
        np.save(root / "packed" / f"{split}.npy", smooth_maps(rng, n, res))
        np.save(root / "packed" / f"{split}_face_mask.npy", np.repeat(face[None], n, 0))
        packed[split] = {
            "data": f"packed/{split}.npy",
            "face_mask": f"packed/{split}_face_mask.npy",
            "ids": [f"{split}_{i:04d}" for i in range(n)],
        }
    manifest = {
        "schema_version": 1,
        "uv_size": [res, res],
        "synthetic": True,
        "channels": manifest_channels(),
        "packed": {"dtype": "float16", "channels": PACKED_CHANNELS, "splits": packed},
    }
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return root


def ae_cfg(data: Path, out: Path, **kw) -> AutoencoderTrainConfig:
    kw = {"preset": "tiny", "threads": 1, "progress": False, "log_every": 2, **kw}
    return AutoencoderTrainConfig(data=data, out=out, **kw)


def diff_cfg(data: Path, aes: Path | None, out: Path, **kw) -> DiffusionTrainConfig:
    kw = {"preset": "tiny", "threads": 1, "progress": False, "log_every": 2, **kw}
    return DiffusionTrainConfig(data=data, autoencoders=aes, out=out, **kw)


def cli_args(cfg) -> list[str]:
    """The ``relightify.train`` arguments that run ``cfg`` (the fields these tests set)."""
    stage = "autoencoders" if isinstance(cfg, AutoencoderTrainConfig) else "diffusion"
    args = [stage, "--data", str(cfg.data), "--out", str(cfg.out), "--preset", cfg.preset,
            "--threads", "1", "--no-progress", "--log-every", str(cfg.log_every)]  # fmt: skip
    for name in ("steps", "batch_size", "checkpoint_every"):
        if getattr(cfg, name) is not None:
            args += [f"--{name.replace('_', '-')}", str(getattr(cfg, name))]
    if stage == "diffusion" and cfg.autoencoders is not None:
        args += ["--autoencoders", str(cfg.autoencoders)]
    return args


def train_state(run: Path) -> dict[str, torch.Tensor]:
    return load_file(str(run / "train_state.safetensors"))


def step_of(path: Path) -> int:
    """The step a checkpoint file was written at."""
    with safe_open(str(path), "pt") as f:
        return json.loads(f.metadata()[META_KEY])["step"]


def extra_cli_args(cfg) -> list[str]:
    """The arguments beside ``cli_args`` for the settings of ``cfg`` these tests may also set:
    the learning rate and the optional training features (mirror augmentation, per-map best
    autoencoders)."""
    args = [] if cfg.lr is None else ["--lr", str(cfg.lr)]
    if cfg.mirror_augment:
        args += ["--mirror-augment", str(cfg.mirror_augment)]
    if getattr(cfg, "keep_best_autoencoders", False):
        args += ["--keep-best-autoencoders"]
    return args
