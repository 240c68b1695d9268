"""The trained latent diffusion model as the samplers use it: ``LatentModel``.

Code name -> paper symbol (Relightify Sec. 4.1, Eq. 5-6; LDM Sec. 3):

    maps      x = [T, Ad, As, N]   (B, 10, H, W) in [-1, 1]
    encode    z = [E_T(T), E_Ad(Ad), E_As(As), E_N(N)] * scale   (B, 12, h, w), h = H / f
    decode    x~ = D(z / scale), per map, clamped to [-1, 1]
    unet_eps  eps_theta(z_t, t), t in 0..T-1 (0-based, as ``relightify.schedule``)

The UNet's output F is turned into eps_theta by ``eps_from_output``: either F itself
(``"eps"``, DDPM/LDM) or, the default, ``"eps_skip"``: eps_theta = sqrt(1 - a_t) z_t +
sqrt(a_t) F, a_t = alpha_bar_t. For unit-variance latents sqrt(1 - a_t) z_t is the best linear
guess of eps, and F then learns v = sqrt(a_t) eps - sqrt(1 - a_t) z_0 (Salimans & Ho 2022,
"Progressive Distillation", Sec. 4 and App. D; the c_skip / c_out preconditioning of Karras et
al. 2022, "EDM", Sec. 5). The training loss stays DDPM's eps MSE; near t = T, where eps is
almost z_t itself, the network no longer has to reproduce its input to three digits (plain
"eps" against "eps_skip", measured: docs/training.md).

Each autoencoder's latent is its posterior mean times its own scale factor, 1 / std of that
autoencoder's posterior means over the training split (LDM's ``scale_by_std``, taken over the
whole split rather than the first batch), so that every map's latents have unit variance.

A checkpoint (``model.safetensors`` of a ``relightify.train diffusion`` run) holds everything:
the four autoencoders' and the UNet's EMA weights, their diffusers constructor arguments, the
scale factors, the schedule and the dataset manifest's sha256. ``LatentModel.from_checkpoint``
rebuilds the model from that one file.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import torch
from torch import nn

from relightify.checkpoint import (
    CheckpointError,
    load_module,
    read_checkpoint,
    require,
    write_checkpoint,
)
from relightify.networks import autoencoder_kwargs, build_autoencoder, build_unet, unet_kwargs
from relightify.presets import get_preset
from relightify.schedule import NoiseSchedule, linear_schedule
from uvmaps.conventions import MAP_CHANNELS, MAP_NAMES

__all__ = [
    "AUTOENCODERS_FORMAT",
    "DEFAULT_CHECKPOINT",
    "MODEL_FORMAT",
    "UNET_OUTPUTS",
    "Autoencoders",
    "LatentModel",
    "eps_from_output",
]

DEFAULT_CHECKPOINT = (
    Path(__file__).resolve().parents[1] / "checkpoints" / "compact_long" / "model.safetensors"
)
"""The checkpoint every command loads unless told otherwise: ``compact_long`` (the compact
preset's autoencoders and a 6,000-step diffusion stage): ahead of the 60-minute preset's
``checkpoints/compact_60min`` on the test protocol's hidden texture at every yaw and on its
one-draw reflectance (docs/training.md)."""
AUTOENCODERS_FORMAT = "relightify-autoencoders"
MODEL_FORMAT = "relightify-latent-model"
FORMAT_VERSION = 1
UNET_OUTPUTS = ("eps", "eps_skip")


def eps_from_output(
    output: torch.Tensor, z_t: torch.Tensor, t: torch.Tensor, schedule: NoiseSchedule, kind: str
) -> torch.Tensor:
    """eps_theta (B, C, h, w) from the UNet's output (B, C, h, w) at z_t, levels t (B,) long:
    ``"eps"``: the output; ``"eps_skip"``: sqrt(1 - a_t) z_t + sqrt(a_t) output."""
    if kind == "eps":
        return output
    if kind != "eps_skip":
        raise ValueError(f"unknown UNet output {kind!r}; expected one of {UNET_OUTPUTS}")
    a = schedule.alpha_bar(t, z_t)
    return (1.0 - a).sqrt() * z_t + a.sqrt() * output


def _resolve(path: str | Path, filename: str) -> Path:
    path = Path(path)
    return path / filename if path.is_dir() else path


class Autoencoders(nn.Module):
    """The four per-map KL autoencoders and their latent scale factors.

    ``nets[name]`` is a diffusers ``AutoencoderKL`` for the map's channels of ``MAP_CHANNELS``;
    ``arch[name]`` its constructor arguments; ``scale_factors[name]`` the factor its latents
    are multiplied by (1.0 until measured).
    """

    def __init__(
        self,
        nets: dict[str, nn.Module],
        arch: dict[str, dict],
        res: int,
        scale_factors: dict[str, float] | None = None,
    ) -> None:
        super().__init__()
        if set(nets) != set(MAP_NAMES):
            raise ValueError(f"need one autoencoder per map {MAP_NAMES}, got {sorted(nets)}")
        self.nets = nn.ModuleDict({name: nets[name] for name in MAP_NAMES})
        self.arch = {name: dict(arch[name]) for name in MAP_NAMES}
        self.res = res
        self.scale_factors = dict(scale_factors or dict.fromkeys(MAP_NAMES, 1.0))
        self.latent_channels: dict[str, tuple[int, int]] = {}
        start = 0
        for name in MAP_NAMES:
            c = self.arch[name]["latent_channels"]
            self.latent_channels[name] = (start, start + c)
            start += c
        factor = 2 ** (len(self.arch[MAP_NAMES[0]]["block_out_channels"]) - 1)
        self.latent_shape = (start, res // factor, res // factor)

    @classmethod
    def build(cls, preset: str, seed: int = 0) -> Autoencoders:
        """Untrained autoencoders of a preset, initialised from ``seed``."""
        p = get_preset(preset)
        arch = {
            name: autoencoder_kwargs(p.autoencoder, b - a, p.res)
            for name, (a, b) in MAP_CHANNELS.items()
        }
        nets = {name: build_autoencoder(arch[name], seed=seed * 16 + i) for i, name in
                enumerate(MAP_NAMES)}  # fmt: skip
        return cls(nets, arch, p.res)

    def check_maps(self, maps: torch.Tensor) -> None:
        if maps.ndim != 4 or tuple(maps.shape[1:]) != (10, self.res, self.res):
            raise ValueError(
                f"maps must be (B, 10, {self.res}, {self.res}), got {tuple(maps.shape)}; resize "
                "with relightify.data.resize_maps"
            )

    def posterior(self, name: str, maps_of_one: torch.Tensor):
        """diffusers ``DiagonalGaussianDistribution`` of one map (B, c, H, W) in [-1, 1]."""
        return self.nets[name].encode(maps_of_one).latent_dist

    def encode(self, maps: torch.Tensor, scaled: bool = True) -> torch.Tensor:
        """maps (B, 10, res, res) in [-1, 1] -> posterior means (B, 12, h, w), times each
        map's scale factor when ``scaled``."""
        self.check_maps(maps)
        zs = []
        for name, (a, b) in MAP_CHANNELS.items():
            z = self.posterior(name, maps[:, a:b]).mean
            zs.append(z * self.scale_factors[name] if scaled else z)
        return torch.cat(zs, 1)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Scaled latents (B, 12, h, w) -> maps (B, 10, res, res), clamped to [-1, 1]."""
        if z.ndim != 4 or tuple(z.shape[1:]) != self.latent_shape:
            raise ValueError(f"z must be (B, *{self.latent_shape}), got {tuple(z.shape)}")
        out = []
        for name, (a, b) in self.latent_channels.items():
            out.append(self.nets[name].decode(z[:, a:b] / self.scale_factors[name]).sample)
        return torch.cat(out, 1).clamp(-1.0, 1.0)

    def tensors(self) -> dict[str, torch.Tensor]:
        return {f"autoencoders.{k}": v for k, v in self.nets.state_dict().items()}

    def meta(self) -> dict:
        return {"autoencoders": self.arch, "res": self.res, "scale_factors": self.scale_factors}

    @classmethod
    def from_tensors(cls, tensors: dict, meta: dict, path: str | Path) -> Autoencoders:
        arch = require(meta, "autoencoders", path)
        res = int(require(meta, "res", path))
        scales = require(meta, "scale_factors", path)
        for name in MAP_NAMES:
            for key in (f"autoencoders.{name}", f"scale_factors.{name}"):
                require(meta, key, path)
        nets = {name: build_autoencoder(arch[name]) for name in MAP_NAMES}
        for name in MAP_NAMES:
            load_module(nets[name], tensors, f"autoencoders.{name}", path)
        return cls(nets, arch, res, {k: float(scales[k]) for k in MAP_NAMES})

    def save(self, path: str | Path, extra_meta: dict) -> None:
        """An autoencoders checkpoint: weights, constructor arguments, res, scale factors,
        plus ``extra_meta`` (config, manifest hash, validation figures, ...)."""
        meta = {"format": AUTOENCODERS_FORMAT, "format_version": FORMAT_VERSION, **extra_meta}
        write_checkpoint(path, self.tensors(), {**meta, **self.meta()})

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> tuple[Autoencoders, dict]:
        """(autoencoders, metadata) of an ``autoencoders.safetensors`` (or its run folder)."""
        path = _resolve(path, "autoencoders.safetensors")
        tensors, meta = read_checkpoint(path, AUTOENCODERS_FORMAT)
        model = cls.from_tensors(tensors, meta, path).eval().requires_grad_(False)
        return model, meta


class LatentModel(nn.Module):
    """Four autoencoders, the latent UNet, the noise schedule and the latent scale factors.

    Attributes: ``schedule`` (``NoiseSchedule``), ``res`` (map size), ``latent_shape`` (12, h,
    w), ``map_channels`` and ``latent_channels`` (name -> channel slice of the 10-channel maps
    and of the 12-channel latents), ``scale_factors``, ``meta`` (the checkpoint's metadata).
    Parameters have ``requires_grad`` off; gradients with respect to inputs (MCG) still flow.
    """

    map_channels: ClassVar[dict[str, tuple[int, int]]] = dict(MAP_CHANNELS)

    def __init__(
        self, autoencoders: Autoencoders, unet: nn.Module, unet_arch: dict,
        schedule: NoiseSchedule, schedule_spec: dict, meta: dict | None = None,
        unet_output: str = "eps_skip",
    ) -> None:  # fmt: skip
        super().__init__()
        if unet_output not in UNET_OUTPUTS:
            raise ValueError(f"unet_output must be one of {UNET_OUTPUTS}, got {unet_output!r}")
        self.unet_output = unet_output
        self.autoencoders = autoencoders
        self.unet = unet
        self.unet_arch = dict(unet_arch)
        self.schedule = schedule
        self.schedule_spec = dict(schedule_spec)
        self.meta = dict(meta or {})
        self.set_memory_format(torch.channels_last)
        self.requires_grad_(False)
        self.eval()

    def set_memory_format(self, memory_format: torch.memory_format) -> LatentModel:
        """The layout the UNet runs in: ``torch.channels_last`` (NHWC, the default) or
        ``torch.contiguous_format``. On CPU, NHWC sends the batch-1 convolutions of the compact
        UNet to oneDNN instead of im2col; ``benchmarks/bench_samplers.py`` measures both.
        Checkpoints are written contiguous either way."""
        self.memory_format = memory_format
        self.unet.to(memory_format=memory_format)
        return self

    @property
    def res(self) -> int:
        return self.autoencoders.res

    @property
    def latent_shape(self) -> tuple[int, int, int]:
        return self.autoencoders.latent_shape

    @property
    def latent_channels(self) -> dict[str, tuple[int, int]]:
        return dict(self.autoencoders.latent_channels)

    @property
    def scale_factors(self) -> dict[str, float]:
        return dict(self.autoencoders.scale_factors)

    def encode(self, maps: torch.Tensor) -> torch.Tensor:
        """maps (B, 10, res, res) in [-1, 1] -> z (B, 12, h, w): scaled posterior means."""
        return self.autoencoders.encode(maps)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """z (B, 12, h, w) scaled latents -> maps (B, 10, res, res) in [-1, 1] (clamped)."""
        return self.autoencoders.decode(z)

    def unet_eps(self, z_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Predicted noise eps (B, 12, h, w) of z_t (B, 12, h, w) at levels t (B,) long
        (0-based)."""
        t = torch.as_tensor(t, device=z_t.device, dtype=torch.long)
        if t.ndim == 0:
            t = t.expand(z_t.shape[0])
        out = self.unet(z_t.contiguous(memory_format=self.memory_format), t).sample
        return eps_from_output(out.contiguous(), z_t, t, self.schedule, self.unet_output)

    # ------------------------------------------------------------------ construction and I/O

    @classmethod
    def random(cls, preset: str = "tiny", seed: int = 0) -> LatentModel:
        """An untrained model of a preset (scale factors 1), initialised from ``seed``; no
        data or training needed (for tests)."""
        p = get_preset(preset)
        autoencoders = Autoencoders.build(preset, seed)
        arch = unet_kwargs(p.unet, autoencoders.latent_shape[0], p.latent_res)
        unet = build_unet(arch, seed=seed * 16 + 15)
        spec = {"num_steps": p.schedule.num_steps, "beta_start": p.schedule.beta_start,
                "beta_end": p.schedule.beta_end}  # fmt: skip
        meta = {"preset": p.to_dict(), "trained": False}
        return cls(autoencoders, unet, arch, linear_schedule(**spec), spec, meta)

    def save(self, path: str | Path, extra_meta: dict | None = None) -> None:
        """Write the self-contained checkpoint that ``from_checkpoint`` reads."""
        meta = {**self.meta, **(extra_meta or {})}
        meta.update(
            format=MODEL_FORMAT, format_version=FORMAT_VERSION, unet=self.unet_arch,
            unet_output=self.unet_output, schedule=self.schedule_spec,
            **self.autoencoders.meta(),
        )  # fmt: skip
        tensors = {**self.autoencoders.tensors()}
        tensors.update({f"unet.{k}": v for k, v in self.unet.state_dict().items()})
        write_checkpoint(path, tensors, meta)

    @classmethod
    def from_checkpoint(cls, path: str | Path = DEFAULT_CHECKPOINT) -> LatentModel:
        """Rebuild from a ``model.safetensors`` (or the diffusion run folder holding it)."""
        path = _resolve(path, "model.safetensors")
        tensors, meta = read_checkpoint(path, MODEL_FORMAT)
        autoencoders = Autoencoders.from_tensors(tensors, meta, path)
        unet_arch = require(meta, "unet", path)
        unet_output = require(meta, "unet_output", path)
        if unet_output not in UNET_OUTPUTS:
            raise CheckpointError(f"{path}: metadata 'unet_output' is {unet_output!r}")
        spec = require(meta, "schedule", path)
        for key in ("num_steps", "beta_start", "beta_end"):
            require(meta, f"schedule.{key}", path)
        unet = build_unet(unet_arch)
        load_module(unet, tensors, "unet", path)
        if unet_arch.get("in_channels") != autoencoders.latent_shape[0]:
            raise CheckpointError(
                f"{path}: unet.in_channels {unet_arch.get('in_channels')} != latent channels "
                f"{autoencoders.latent_shape[0]}"
            )
        return cls(autoencoders, unet, unet_arch, linear_schedule(**spec), spec, meta, unet_output)
