"""Model and training presets: ``tiny`` (tests), ``compact`` (this 2-core CPU), ``paper``.

``paper`` follows the Relightify paper (Sec. 5: "a KL-regularized latent diffusion model with
the default hyper-parameters" of LDM, f = 8, T = 1000) at 512 x 512: per map the CompVis kl-f8
autoencoder (ch 128, ch_mult [1, 2, 4, 4], 2 res blocks, attention in the middle block only,
latent 3 channels), and the LDM UNet for 64 x 64 latents (224 channels, mult [1, 2, 3, 4],
attention at 32, 16 and 8 px, 2 res blocks, 32 channels per head), linear betas
0.0015-0.0195 over T = 1000 (LDM's ``configs/latent-diffusion/celebahq-ldm-vq-4.yaml``).

``compact`` keeps the structure and shrinks every size so that both stages train on two CPU
cores in under an hour (docs/training.md): maps area-downsampled from the dataset's 128 to
64 px, f = 4 (16 x 16 x 12 latents), no attention in the autoencoders' middle block.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

__all__ = [
    "PRESETS",
    "AutoencoderSpec",
    "Preset",
    "PresetName",
    "ScheduleSpec",
    "TrainDefaults",
    "UNetSpec",
    "get_preset",
]

PresetName = Literal["tiny", "compact", "paper"]


@dataclass(frozen=True)
class AutoencoderSpec:
    """One diffusers ``AutoencoderKL`` per map; f = 2 ** (len(block_out_channels) - 1)."""

    block_out_channels: tuple[int, ...]
    layers_per_block: int
    latent_channels: int = 3
    norm_num_groups: int = 32
    mid_block_attention: bool = True

    @property
    def factor(self) -> int:
        return 2 ** (len(self.block_out_channels) - 1)


@dataclass(frozen=True)
class UNetSpec:
    """A diffusers ``UNet2DModel``; ``attention[i]``: self-attention at level i (level 0 at
    the latent resolution, each next level half as large)."""

    block_out_channels: tuple[int, ...]
    layers_per_block: int
    attention: tuple[bool, ...]
    attention_head_dim: int = 32
    norm_num_groups: int = 32


@dataclass(frozen=True)
class ScheduleSpec:
    """``relightify.schedule.linear_schedule`` arguments."""

    num_steps: int = 1000
    beta_start: float = 0.0015
    beta_end: float = 0.0195


@dataclass(frozen=True)
class TrainDefaults:
    """What ``relightify.train`` uses where its config leaves a value unset (None)."""

    ae_steps: int
    ae_batch_size: int
    ae_lr: float
    ae_checkpoint_every: int
    diffusion_steps: int
    diffusion_batch_size: int
    diffusion_lr: float
    diffusion_checkpoint_every: int
    warmup_steps: int


@dataclass(frozen=True)
class Preset:
    name: str
    res: int
    """Square size of every map the autoencoders see (the dataset is resized to it)."""
    autoencoder: AutoencoderSpec
    unet: UNetSpec
    schedule: ScheduleSpec
    train: TrainDefaults

    @property
    def latent_res(self) -> int:
        return self.res // self.autoencoder.factor

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


PRESETS: dict[str, Preset] = {
    "tiny": Preset(
        name="tiny",
        res=16,
        autoencoder=AutoencoderSpec((8, 16), 1, norm_num_groups=4, mid_block_attention=False),
        unet=UNetSpec((16, 32), 1, (False, True), attention_head_dim=8, norm_num_groups=8),
        schedule=ScheduleSpec(),
        train=TrainDefaults(
            ae_steps=8,
            ae_batch_size=4,
            ae_lr=1e-3,
            ae_checkpoint_every=4,
            diffusion_steps=8,
            diffusion_batch_size=4,
            diffusion_lr=1e-3,
            diffusion_checkpoint_every=4,
            warmup_steps=2,
        ),
    ),
    "compact": Preset(
        name="compact",
        res=64,
        autoencoder=AutoencoderSpec((16, 32, 64), 1, norm_num_groups=8, mid_block_attention=False),
        unet=UNetSpec((64, 128, 128), 1, (False, True, True), attention_head_dim=32),
        schedule=ScheduleSpec(),
        train=TrainDefaults(
            # 3,000 steps: the texture autoencoder still gains there (measured on the default
            # dataset: docs/training.md;
            # checkpoints/compact_60min/autoencoder_val.csv).
            ae_steps=3000,
            ae_batch_size=8,
            ae_lr=1e-3,
            ae_checkpoint_every=250,
            diffusion_steps=2000,
            diffusion_batch_size=32,
            diffusion_lr=5e-4,
            diffusion_checkpoint_every=250,
            warmup_steps=100,
        ),
    ),
    "paper": Preset(
        name="paper",
        res=512,
        autoencoder=AutoencoderSpec((128, 256, 512, 512), 2),
        unet=UNetSpec((224, 448, 672, 896), 2, (False, True, True, True), attention_head_dim=32),
        schedule=ScheduleSpec(),
        train=TrainDefaults(
            ae_steps=100_000,
            ae_batch_size=8,
            ae_lr=4.5e-6 * 8,
            ae_checkpoint_every=5000,
            diffusion_steps=400_000,
            diffusion_batch_size=48,
            diffusion_lr=2e-6 * 48,
            diffusion_checkpoint_every=5000,
            warmup_steps=1000,
        ),
    ),
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}") from None
