"""Is a rebuilt ``data/compact`` the dataset that the shipped checkpoints were trained on?

The checkpoints record the sha256 of the training run's ``manifest.json``, whose bytes hold the
commit that merged it (``code_version``), so a rebuild cannot match it byte for byte. They also
record, per map, the mean and std of the autoencoder's latents over the whole training split
(``autoencoders_latent_stats``, computed at training time). This script encodes the rebuilt
training split with the checkpoint's own autoencoders and compares those statistics: equal
data gives equal figures (to float rounding), a change to any training sample moves them.
It also prints the rebuilt dataset's content hash (``uvmaps.dataset_id.dataset_sha256``).

    python -m experiments.rebuilt_dataset_identity.check --data data/compact \
        --checkpoint checkpoints/compact_60min/model.safetensors
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from relightify.data import PackedSplit, dataset_sha256, manifest_sha256
from relightify.model import LatentModel
from relightify.training.autoencoders import latent_statistics


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/compact"))
    ap.add_argument("--checkpoint", type=Path,
                    default=Path("checkpoints/compact_60min/model.safetensors"))  # fmt: skip
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    ap.add_argument("--tolerance", type=float, default=1e-6, help="relative, per figure")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    t0 = time.perf_counter()
    model = LatentModel.from_checkpoint(args.checkpoint)
    recorded = model.meta["autoencoders_latent_stats"]
    split = PackedSplit(args.data, "train", model.res)
    with torch.no_grad():
        rebuilt = latent_statistics(model.autoencoders, split, 64, "cpu")
    rows, worst = [], 0.0
    for name, rec in recorded.items():
        for key in ("mean", "std"):
            a, b = rec[key], rebuilt[name][key]
            rel = abs(a - b) / max(abs(a), 1e-12)
            worst = max(worst, rel)
            rows.append({"map": name, "figure": key, "recorded": a, "rebuilt": b, "rel": rel})
    result = {
        "data": str(args.data),
        "checkpoint": str(args.checkpoint),
        "train_samples": len(split),
        "recorded_manifest_sha256": model.meta.get("manifest_sha256"),
        "rebuilt_manifest_sha256": manifest_sha256(args.data),
        "rebuilt_dataset_sha256": dataset_sha256(args.data),
        "latent_stats": rows,
        "worst_relative_difference": worst,
        "same_training_data": worst <= args.tolerance,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    for r in rows:
        print(f"{r['map']:>16} {r['figure']:>4}  recorded {r['recorded']:.9g}  rebuilt "
              f"{r['rebuilt']:.9g}  rel {r['rel']:.2e}")  # fmt: skip
    print(
        f"worst relative difference {worst:.2e}; dataset sha256 {result['rebuilt_dataset_sha256']}"
    )
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0 if result["same_training_data"] else 1


if __name__ == "__main__":
    sys.exit(main())
