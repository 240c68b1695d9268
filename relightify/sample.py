"""``python -m relightify.sample``: complete a partial UV texture, or sample the prior.

Completion (texture completion and channel-wise reflectance prediction, Relightify Sec. 3.3)::

    python -m relightify.sample --checkpoint CKPT --partial TEXTURE.png --known-mask MASK.png \\
        --algorithm {mcg,mcg_ddim,score_sde,repaint} --out DIR

writes ``texture.png``, ``diffuse_albedo.png``, ``specular_albedo.png``, ``normals.png`` (the
four maps, encoded as on disk: T sRGB as a camera records it, Ad sRGB-encoded, As, normals as
(n + 1) / 2), ``known_mask.png``, ``contact_sheet.png`` and ``config.json`` (the resolved
config, the sampler's parameters, model calls, seconds and the residual per step).

The prior (the paper's Fig. 3)::

    python -m relightify.sample --checkpoint CKPT --unconditional N --out DIR

writes ``sample_000/`` ... with the four maps each, a contact sheet of all of them and
``config.json``. Inputs are checked before the model runs (``--out``, ``--device`` and a
non-empty ``--layout-mask`` before the model is even loaded); every file is written atomically.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from relightify.complete import DEFAULT_ALGORITHM, complete, default_params, sample_prior
from relightify.devices import torch_device
from relightify.inpaint import INPAINTING, UNCONDITIONAL, algorithm
from uvmaps.cli import cli_main, config_fields, write_record
from uvmaps.conventions import from_network
from uvmaps.figures import image_grid
from uvmaps.image_io import ImageFileError, output_folder_problem, read_png, write_png

__all__ = ["MAP_FILES", "SampleConfig", "main", "run"]

Algorithm = Literal["mcg", "mcg_ddim", "score_sde", "repaint", "ddpm", "ddim"]
MAP_FILES = {
    "texture": "texture.png",
    "diffuse_albedo": "diffuse_albedo.png",
    "specular_albedo": "specular_albedo.png",
    "normals": "normals.png",
}


@dataclass
class SampleConfig:
    out: Path
    """Output folder."""
    checkpoint: Path | None = None
    """A ``model.safetensors`` (or its run folder); default: the compact default model."""
    partial: Path | None = None
    """The partial UV texture (PNG, as a camera records it, res x res); needs --known-mask."""
    known_mask: Path | None = None
    """PNG, white (> 0.5) where the partial texture is observed, its size."""
    known_normals: Path | None = None
    """Optional normals map ((n + 1) / 2 PNG) observed everywhere, e.g. from a 3DMM fit."""
    layout_mask: Path | None = None
    """PNG, white on the UV layout's face region; holes are filled only inside it before
    encoding. Default: the shipped face model's layout at the model's size."""
    unconditional: int = 0
    """N > 0: write N samples of the prior instead of a completion."""
    algorithm: Algorithm | None = None
    """Sampler; default mcg_ddim for a completion (``relightify.complete.DEFAULT_ALGORITHM``; see
    docs/evaluation.md), ddpm for the prior."""
    steps: int | None = None
    """Reverse steps (levels); default: the algorithm's (T; 200 for ddim and mcg_ddim; 100 for
    repaint, ``relightify.complete.RECOMMENDED``)."""
    step_size: float | None = None
    """MCG's alpha (for norm l2: the step along the normalised gradient); default: the
    algorithm's."""
    norm: Literal["l2", "squared"] = "l2"
    """MCG's loss: l2 = ||r|| (official MCG code), squared = ||r||^2 (Eq. 9d)."""
    reflectance_step: float | None = None
    """MCG's step on the reflectance channels, as a multiple of alpha (1: Eq. 9 as written);
    default: the algorithm's (``relightify.complete.RECOMMENDED``)."""
    eta: float = 0.0
    """DDIM's eta (ddim, mcg_ddim)."""
    jump_length: int | None = None
    """RePaint, and MCG+DDIM with resampling: levels to go back up at each resampling point;
    default: the algorithm's (10)."""
    jump_n_sample: int | None = None
    """Passes through each resampling point; default: the algorithm's (RePaint 10, MCG+DDIM
    ``relightify.complete.RECOMMENDED``; 1 is no resampling)."""
    paste_known: bool = True
    """Paste the observed texels back into the decoded maps."""
    seamless: bool = True
    """Paste them seamlessly (``seamless_paste``: the completion's level matched to the observed
    texels, no colour step at the mask edge); --no-seamless: replace them plainly."""
    seed: int = 0
    """Seed of the start noise and of every step's noise."""
    device: str = "cpu"
    """torch device, e.g. cuda or cuda:1."""


def _params(cfg: SampleConfig, name: str):
    """The algorithm's Params from the config: only the fields it has."""
    return default_params(
        name,
        num_steps=cfg.steps,
        step_size=cfg.step_size,
        norm=cfg.norm,
        reflectance_step=cfg.reflectance_step,
        eta=cfg.eta,
        jump_length=cfg.jump_length,
        jump_n_sample=cfg.jump_n_sample,
    )


def _check_config(cfg: SampleConfig) -> str:
    """Validate the mode and return the algorithm's name."""
    if cfg.unconditional < 0:
        raise ValueError(f"--unconditional must be >= 0, got {cfg.unconditional}")
    if cfg.unconditional and (
        cfg.partial or cfg.known_mask or cfg.known_normals or cfg.layout_mask
    ):
        raise ValueError("--unconditional samples the prior; it takes no --partial/--known-mask")
    if not cfg.unconditional and (cfg.partial is None or cfg.known_mask is None):
        raise ValueError("give --partial and --known-mask (a completion) or --unconditional N")
    name = cfg.algorithm or ("ddpm" if cfg.unconditional else DEFAULT_ALGORITHM)
    algorithm(name)  # a clear error for a name the command line did not check
    if not cfg.unconditional and name in UNCONDITIONAL:
        raise ValueError(
            f"--algorithm {name} samples the prior; a completion needs one of"
            f" {', '.join(INPAINTING)}"
        )
    return name


def _check_out(out: Path) -> None:
    problem = output_folder_problem(out)
    if problem:
        raise ValueError(problem)


def _check_layout_mask(path: Path) -> None:
    """An all-black ``--layout-mask`` leaves no face region to fill: refused up front."""
    if not Path(path).is_file():
        raise ValueError(f"--layout-mask {path}: no such file")
    data = read_png(path)
    grey = data[..., :1] if data.shape[2] <= 2 else data[..., :3].max(-1, keepdims=True)
    if not (grey > 0.5).any():
        raise ValueError(
            f"--layout-mask {path}: empty (no texel above 0.5); it must be white on the UV"
            " layout's face region"
        )


def _read_rgb(path: Path, res: int, what: str) -> np.ndarray:
    data = read_png(path)
    if data.shape[:2] != (res, res) or data.shape[2] not in (3, 4):
        raise ValueError(
            f"{path}: {what} is {data.shape[1]}x{data.shape[0]} with {data.shape[2]} channels;"
            f" the model expects {res}x{res} RGB"
        )
    return data[..., :3]


def _read_mask(path: Path, res: int, what: str = "known mask") -> np.ndarray:
    data = read_png(path)
    if data.shape[:2] != (res, res):
        raise ValueError(
            f"{path}: {what} is {data.shape[1]}x{data.shape[0]}; the partial texture and"
            f" the model are {res}x{res}"
        )
    grey = data[..., :1] if data.shape[2] <= 2 else data[..., :3].max(-1, keepdims=True)
    return grey[..., 0] > 0.5


def _layout(cfg: SampleConfig, res: int) -> np.ndarray:
    if cfg.layout_mask is not None:
        return _read_mask(cfg.layout_mask, res, "layout mask")
    from datagen.face_model import FaceModel

    return FaceModel.default().face_mask_texture(res)


def _to_model(image: np.ndarray) -> torch.Tensor:
    """(H, W, C) in [0, 1] -> (1, C, H, W) in [-1, 1]."""
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None] * 2.0 - 1.0


def _to_disk(maps: torch.Tensor, channels: dict[str, tuple[int, int]]) -> dict[str, np.ndarray]:
    """(10, H, W) in [-1, 1] -> {map name: (H, W, C) in [0, 1]}."""
    arr = from_network(maps.detach().cpu().float().numpy()).clip(0.0, 1.0)
    return {name: arr[a:b].transpose(1, 2, 0) for name, (a, b) in channels.items()}


def _write_maps(folder: Path, maps: dict[str, np.ndarray]) -> None:
    for name, image in maps.items():
        write_png(folder / MAP_FILES[name], image)


def _load_model(cfg: SampleConfig):
    from relightify.model import DEFAULT_CHECKPOINT, LatentModel

    return LatentModel.from_checkpoint(cfg.checkpoint or DEFAULT_CHECKPOINT)


def _complete(cfg: SampleConfig, model, name: str, params) -> dict:
    res = model.res
    texture = _read_rgb(cfg.partial, res, "partial texture")
    known = _read_mask(cfg.known_mask, res)
    maps = torch.zeros(1, 10, res, res)
    a, b = model.map_channels["texture"]
    maps[:, a:b] = _to_model(texture)
    observed = {"texture": torch.from_numpy(known)[None, None].float()}
    if cfg.known_normals is not None:
        a, b = model.map_channels["normals"]
        maps[:, a:b] = _to_model(_read_rgb(cfg.known_normals, res, "normals map"))
        observed["normals"] = torch.ones(1, 1, res, res)
    layout = torch.from_numpy(_layout(cfg, res))[None, None].float()
    result = complete(
        model, maps, observed, layout_mask=layout, algorithm=name, params=params,
        seed=cfg.seed, paste_known=cfg.paste_known, seamless=cfg.seamless,
    )  # fmt: skip
    out_maps = _to_disk(result.maps[0], model.map_channels)
    _write_maps(cfg.out, out_maps)
    write_png(cfg.out / "known_mask.png", known.astype(np.float32))
    shown = {"partial T": texture * known[..., None], "known mask": known.astype(np.float32)}
    image_grid(cfg.out / "contact_sheet.png", [{**shown, **out_maps}], panel_size=(2.6, 2.8))
    return {
        "model_calls": result.model_calls,
        "seconds": round(result.seconds, 3),
        "known_latent_cells": int(
            result.constraint.known_mask[:, model.latent_channels["texture"][0]].sum()
        ),
        "residual_per_step": result.residuals,
    }


def _prior(cfg: SampleConfig, model, name: str, params) -> dict:
    result = sample_prior(model, cfg.unconditional, algorithm=name, params=params, seed=cfg.seed)
    rows = []
    for i in range(cfg.unconditional):
        out_maps = _to_disk(result.maps[i], model.map_channels)
        _write_maps(cfg.out / f"sample_{i:03d}", out_maps)
        rows.append({f"{i}: {k}": v for k, v in out_maps.items()})
    image_grid(cfg.out / "contact_sheet.png", rows, panel_size=(2.6, 2.8))
    return {"model_calls": result.model_calls, "seconds": round(result.seconds, 3)}


def run(cfg: SampleConfig, model=None) -> dict:
    """Do what the config says; ``model`` (a ``LatentModel``) overrides the checkpoint."""
    name = _check_config(cfg)
    params = _params(cfg, name)
    _check_out(cfg.out)
    device = torch_device(cfg.device)
    for path in (cfg.partial, cfg.known_mask, cfg.known_normals):
        if path is not None and not Path(path).is_file():
            raise ValueError(f"{path}: no such file")
    if cfg.layout_mask is not None:
        _check_layout_mask(cfg.layout_mask)
    model = model if model is not None else _load_model(cfg)
    model = model.to(device)
    mode = _prior if cfg.unconditional else _complete
    summary = mode(cfg, model, name, params)
    record = {
        "config": config_fields(cfg),
        "algorithm": name,
        "params": dataclasses.asdict(params),
        "model": {"res": model.res, "latent_shape": list(model.latent_shape)},
        **summary,
    }
    write_record(cfg.out / "config.json", record)
    return record


def _report(cfg: SampleConfig, record: dict) -> str:
    return (
        f"{record['algorithm']} with {record['model_calls']} model calls in"
        f" {record['seconds']} s; wrote {cfg.out}/"
    )


def main(argv: list[str] | None = None) -> int:
    errors = (ValueError, ImageFileError)
    return cli_main("relightify.sample", SampleConfig, run, _report, errors, argv)


if __name__ == "__main__":
    raise SystemExit(main())
