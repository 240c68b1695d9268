"""The networks, built from maintained parts: diffusers ``AutoencoderKL`` and ``UNet2DModel``.

Why diffusers: its ``AutoencoderKL`` is the CompVis KL autoencoder (the same Encoder/Decoder
blocks, ``DiagonalGaussianDistribution`` posterior) and ``UNet2DModel`` the ADM/LDM UNet, both
used by many trained models and maintained; they rebuild from a plain dict of constructor
arguments, which the checkpoints store. The only hand-written network is the optional patch
discriminator (pix2pix's "NLayerDiscriminator" layout, Isola et al. 2017, Sec. 3.2.2), which
diffusers does not provide.

Every builder takes the constructor arguments as a JSON-able dict (``*_kwargs`` make them from
a preset), so that a checkpoint's metadata is enough to rebuild its networks.
"""

from __future__ import annotations

import torch
from torch import nn

from relightify.presets import AutoencoderSpec, UNetSpec

__all__ = [
    "PatchDiscriminator",
    "autoencoder_kwargs",
    "build_autoencoder",
    "build_unet",
    "count_parameters",
    "unet_kwargs",
]


def autoencoder_kwargs(spec: AutoencoderSpec, channels: int, res: int) -> dict:
    """``AutoencoderKL`` arguments for one map of ``channels`` channels at ``res`` px."""
    n = len(spec.block_out_channels)
    return {
        "in_channels": channels,
        "out_channels": channels,
        "down_block_types": ["DownEncoderBlock2D"] * n,
        "up_block_types": ["UpDecoderBlock2D"] * n,
        "block_out_channels": list(spec.block_out_channels),
        "layers_per_block": spec.layers_per_block,
        "latent_channels": spec.latent_channels,
        "norm_num_groups": spec.norm_num_groups,
        "sample_size": res,
        "mid_block_add_attention": spec.mid_block_attention,
    }


def unet_kwargs(spec: UNetSpec, channels: int, latent_res: int) -> dict:
    """``UNet2DModel`` arguments for (channels, latent_res, latent_res) latents."""
    down = ["AttnDownBlock2D" if a else "DownBlock2D" for a in spec.attention]
    up = ["AttnUpBlock2D" if a else "UpBlock2D" for a in reversed(spec.attention)]
    return {
        "sample_size": latent_res,
        "in_channels": channels,
        "out_channels": channels,
        "down_block_types": down,
        "up_block_types": up,
        "block_out_channels": list(spec.block_out_channels),
        "layers_per_block": spec.layers_per_block,
        "attention_head_dim": spec.attention_head_dim,
        "norm_num_groups": spec.norm_num_groups,
    }


def _seeded(build, seed: int | None):
    if seed is None:
        return build()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return build()


def build_autoencoder(kwargs: dict, seed: int | None = None):
    """A diffusers ``AutoencoderKL`` from ``autoencoder_kwargs``; initialised from ``seed``
    (the global torch generator is left untouched) or, without one, from the global one."""
    from diffusers.models.autoencoders.autoencoder_kl import AutoencoderKL

    return _seeded(lambda: AutoencoderKL(**_tuples(kwargs)), seed)


def build_unet(kwargs: dict, seed: int | None = None):
    """A diffusers ``UNet2DModel`` from ``unet_kwargs`` (seeded as ``build_autoencoder``)."""
    from diffusers.models.unets.unet_2d import UNet2DModel

    return _seeded(lambda: UNet2DModel(**_tuples(kwargs)), seed)


def _tuples(kwargs: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()}


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


class PatchDiscriminator(nn.Module):
    """A 70 x 70 PatchGAN (pix2pix, 3 strided layers): (B, C, H, W) in [-1, 1] -> (B, 1,
    H / 8 - 2, W / 8 - 2) real/fake logits, one per overlapping patch. GroupNorm instead of
    BatchNorm, so that a sample's logits do not depend on the rest of its batch (nor on how a
    batch is split across data-parallel processes)."""

    def __init__(self, channels: int, width: int = 64, layers: int = 3) -> None:
        super().__init__()
        seq: list[nn.Module] = [nn.Conv2d(channels, width, 4, 2, 1), nn.LeakyReLU(0.2)]
        c = width
        for i in range(1, layers + 1):
            c_out = width * min(2**i, 8)
            stride = 2 if i < layers else 1
            seq += [
                nn.Conv2d(c, c_out, 4, stride, 1, bias=False),
                nn.GroupNorm(min(32, c_out // 4), c_out),
                nn.LeakyReLU(0.2),
            ]
            c = c_out
        seq.append(nn.Conv2d(c, 1, 4, 1, 1))
        self.net = nn.Sequential(*seq)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)
