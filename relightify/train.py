"""``python -m relightify.train {autoencoders,diffusion}``: train the latent diffusion model.

    python -m relightify.train autoencoders --data data/default --out out/ae
    python -m relightify.train diffusion --data data/default --autoencoders out/ae --out out/ldm

The first trains the four map autoencoders, the second the UNet on their latents; the
diffusion run's ``model.safetensors`` is the whole model (``relightify.model.LatentModel``).
Both resume when started again with the same command, and run data-parallel under
``torchrun --nproc_per_node N -m relightify.train ...`` (the batch size is global). Settings
left unset take the preset's values (``--preset compact``, the default, or ``paper``); the
resolved config is saved as ``config.json`` in the run folder.
"""

from __future__ import annotations

import dataclasses
import sys

import tyro

from relightify.checkpoint import CheckpointError
from relightify.data import DataError, dataset_meta, dataset_sha256, manifest_sha256, read_manifest
from relightify.devices import torch_device
from relightify.presets import get_preset
from relightify.training.autoencoders import AutoencoderStage, AutoencoderTrainConfig
from relightify.training.diffusion import DiffusionStage, DiffusionTrainConfig
from relightify.training.loop import ConfigMismatchError, run_loop
from relightify.training.runtime import Runtime

__all__ = [
    "AutoencoderTrainConfig",
    "DiffusionTrainConfig",
    "check_device",
    "main",
    "resolve",
    "train",
]


def resolve(cfg: AutoencoderTrainConfig | DiffusionTrainConfig):
    """A copy with every unset (None) setting taken from the preset, checked."""
    d = get_preset(cfg.preset).train
    ae = isinstance(cfg, AutoencoderTrainConfig)
    defaults = {
        "steps": d.ae_steps if ae else d.diffusion_steps,
        "batch_size": d.ae_batch_size if ae else d.diffusion_batch_size,
        "lr": d.ae_lr if ae else d.diffusion_lr,
        "checkpoint_every": d.ae_checkpoint_every if ae else d.diffusion_checkpoint_every,
        "warmup_steps": d.warmup_steps,
    }
    cfg = dataclasses.replace(cfg, **{k: v for k, v in defaults.items() if getattr(cfg, k) is None})
    for name in ("steps", "batch_size", "checkpoint_every", "log_every"):
        if getattr(cfg, name) < 1:
            raise ValueError(
                f"--{name.replace('_', '-')} must be positive, got {getattr(cfg, name)}"
            )
    if cfg.lr <= 0:
        raise ValueError(f"--lr must be positive, got {cfg.lr}")
    if not 0.0 <= cfg.mirror_augment <= 1.0:
        raise ValueError(f"--mirror-augment must be a probability in [0, 1], got "
                         f"{cfg.mirror_augment}")  # fmt: skip
    if not ae and (cfg.autoencoders is None) == (cfg.init_from is None):
        raise ValueError("give the autoencoders to train on with --autoencoders, or a whole "
                         "model to fine-tune with --init-from (not both)")  # fmt: skip
    if cfg.threads is not None and cfg.threads < 1:
        raise ValueError(f"--threads must be positive, got {cfg.threads}")
    check_device(cfg.device)
    return cfg


def check_device(device: str) -> None:
    """``ValueError`` naming ``--device`` unless it is auto, cpu, or cuda with CUDA present."""
    if device not in ("auto", "cpu", "cuda"):
        raise ValueError(f"--device {device}: not a device; use auto, cpu or cuda")
    if device != "auto":
        torch_device(device)


def train(cfg: AutoencoderTrainConfig | DiffusionTrainConfig) -> dict:
    """Run (or resume) one stage; returns a summary (steps, seconds, resumed_from)."""
    cfg = resolve(cfg)
    read_manifest(cfg.data)  # a missing or unreadable manifest fails before any work
    rt = Runtime.start(cfg.device, cfg.precision, cfg.threads)
    try:
        rt.local_slice(cfg.batch_size)  # fail before any work if the batch does not split
        stage_cls = AutoencoderStage if isinstance(cfg, AutoencoderTrainConfig) else DiffusionStage
        dataset = dataset_meta(manifest_sha256(cfg.data), dataset_sha256(cfg.data))
        stage = stage_cls(cfg, rt, dataset)
        summary = run_loop(stage, cfg, rt, cfg.out, cfg.steps, cfg.checkpoint_every)
    finally:
        rt.stop()
    return summary


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.extras.subcommand_cli_from_dict(
        {"autoencoders": AutoencoderTrainConfig, "diffusion": DiffusionTrainConfig},
        args=argv, description=__doc__.splitlines()[0],
    )  # fmt: skip
    try:
        summary = train(cfg)
    except (DataError, CheckpointError, ConfigMismatchError, ValueError) as err:
        print(f"relightify.train: error: {err}", file=sys.stderr)
        return 2
    print(
        f"relightify.train: {summary['steps']} steps in {cfg.out} (resumed from step "
        f"{summary['resumed_from']}); {summary['train_seconds']:.1f} s training, "
        f"{summary['wall_seconds']:.1f} s with validation and checkpoints"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
