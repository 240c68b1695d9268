"""One completion: partial maps and known masks in; the four maps, their latents, the model
calls, the seconds and the per-step report out. Every caller (``relightify.sample``, the
benchmarks, reconstruction, evaluation) goes through ``complete`` (or ``sample_prior`` for the
unconditional prior), so that encoding, start noise, sampling, decoding and the paste-back of
observed texels are done one way.

The steps (Relightify Sec. 3.3; ``relightify.inpaint.latent_constraint`` says why each is
needed): the observed maps are hole-filled inside the UV layout and encoded into a latent
constraint; ``samples`` start noises per input are drawn from one ``torch.Generator`` seeded
with ``seed``; the sampler completes the latents of every map; the latents are decoded; the
observed texels are pasted back.

    result = complete(model, maps, {"texture": known_mask}, layout_mask=face_mask)
    result.maps            # (B * samples, 10, H, W), network space [-1, 1]
    result.unit_maps()     # the same in model space [0, 1] (clipped)
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import torch

from relightify.denoiser import CountingDenoiser, EpsDenoiser
from relightify.inpaint import algorithm as sampler_module
from relightify.inpaint.constraint import Constraint
from relightify.inpaint.latent_constraint import encode_partial, paste_observed, seamless_paste
from uvmaps.conventions import from_network

__all__ = ["DEFAULT_ALGORITHM", "RECOMMENDED", "Completion", "complete", "default_params",
           "sample_prior"]  # fmt: skip

DEFAULT_ALGORITHM = "mcg_ddim"
"""The completion algorithm by default, chosen on the held-out test tables
(docs/evaluation.md and experiments/seamless_paste/: its hidden texture against RePaint's, its
cost, and how little its draws vary; RePaint's diffuse albedo is higher on average but varies widely
from draw to draw, and its hidden texture is lower at ±90 degrees; ``--algorithm repaint`` for
it)."""

RECOMMENDED: dict[str, dict] = {
    "repaint": {"num_steps": 100},
    "mcg_ddim": {"reflectance_step": 2.0, "jump_n_sample": 4},
}
"""Settings a sampler gets unless told otherwise, on top of its ``Params`` defaults: RePaint
visits 100 of the 1,000 levels (910 model calls with its 10 x 10 jumps, the setting the
evaluation measured) instead of all of them (9,640 calls); MCG+DDIM takes twice its step on
the reflectance channels (``reflectance_step`` 2 of 0, 1, 2, 4 and 8, chosen on 8 val samples
of ``data/compact`` by the mean margin of the three reflectance maps over the train mean maps,
then measured on the test split: experiments/seamless_paste/; ``experiments/reflectance_step/``)
and resamples RePaint-style on its DDIM levels, 10 levels back 3 more times at every 10th
(``jump_n_sample`` 4 of 1, 2 and 4: 770 model calls instead of 200; chosen on the same val
samples by the same rule, the cost bounded by ``relightify.reconstruct``'s 60 s per photo;
``experiments/mcg_ddim_resampling/``). The sampler modules keep Eq. 9 as written, unresampled."""


@dataclass
class Completion:
    """What one call produced; row ``i * samples + k`` is sample ``k`` of input ``i``.

    maps: (N, 10, H, W) decoded maps in [-1, 1] (observed texels pasted back when asked);
    latents: (N, 12, h, w) the sampler's z0; constraint: what was held fixed (None for the
    prior); model_calls: denoiser calls; seconds: wall time of the sampling loop alone;
    residuals: per step, the mean over the batch of the known-region residual (samplers that
    report one: MCG, MCG+DDIM); step_seconds: the wall time of each step (the callback's
    time included: a callback that synchronises a GPU makes these exact)."""

    maps: torch.Tensor
    latents: torch.Tensor
    constraint: Constraint | None
    algorithm: str
    params: object
    model_calls: int
    seconds: float
    samples: int = 1
    residuals: list[float] = field(default_factory=list)
    step_seconds: list[float] = field(default_factory=list)

    def unit_maps(self) -> torch.Tensor:
        """maps in model space [0, 1], clipped: (N, 10, H, W)."""
        return from_network(self.maps).clamp(0.0, 1.0)


def default_params(name: str, **given):
    """The sampler's ``Params`` with ``RECOMMENDED`` and then the given fields set; fields it
    does not have and None values are ignored (one set of command-line options serves every
    sampler)."""
    mod = sampler_module(name)
    names = {f.name for f in dataclasses.fields(mod.Params)}
    values = {**RECOMMENDED.get(name, {}), **{k: v for k, v in given.items() if v is not None}}
    return mod.Params(**{k: v for k, v in values.items() if k in names})


def _run(model, name: str, params, constraint, batch: int, seed: int, device, callback):
    generator = torch.Generator(device=device).manual_seed(seed)
    z_T = torch.randn(batch, *model.latent_shape, generator=generator, device=device)
    counter = CountingDenoiser(EpsDenoiser(model.unet_eps, model.schedule))
    residuals: list[float] = []
    marks = [time.perf_counter()]

    def report(info: dict) -> None:
        if info.get("residual") is not None:
            residuals.append(float(info["residual"].mean()))
        if callback is not None:
            callback(info)
        marks.append(time.perf_counter())

    marks[0] = time.perf_counter()
    z0 = sampler_module(name).sample(
        counter, z_T, model.schedule, constraint, params, generator=generator, callback=report
    )
    seconds = time.perf_counter() - marks[0]
    step_seconds = [b - a for a, b in itertools.pairwise(marks)]
    with torch.no_grad():
        decoded = model.decode(z0)
    return decoded, z0, counter.calls, seconds, residuals, step_seconds


def _paste_back(
    model,
    decoded: torch.Tensor,
    maps: torch.Tensor,
    observed: Mapping[str, torch.Tensor],
    layout: torch.Tensor | None,
    samples: int,
    seamless: bool,
) -> torch.Tensor:
    """``complete``'s paste: the observed texels of ``maps`` (B, 10, res, res) put back into
    ``decoded`` (B * samples, ...: each input's completions in a row), with ``seamless_paste``
    inside ``layout`` or by plain replacement (``paste_observed``)."""
    partial = maps.repeat_interleave(samples, 0) if samples > 1 else maps
    known = {
        k: (v.repeat_interleave(samples, 0) if samples > 1 and v.shape[0] > 1 else v)
        for k, v in observed.items()
    }
    if not seamless:
        return paste_observed(decoded, partial.to(decoded), known, model.map_channels)
    region = layout
    if region is not None and samples > 1 and region.shape[0] > 1:
        region = region.repeat_interleave(samples, 0)
    return seamless_paste(decoded, partial.to(decoded), known, model.map_channels, region)


def complete(
    model,
    maps: torch.Tensor,
    observed: Mapping[str, torch.Tensor],
    *,
    layout_mask: torch.Tensor | None = None,
    algorithm: str = DEFAULT_ALGORITHM,
    params=None,
    samples: int = 1,
    seed: int = 0,
    paste_known: bool = True,
    seamless: bool = True,
    callback: Callable[[dict], None] | None = None,
) -> Completion:
    """Complete partial maps with one of ``relightify.inpaint``'s samplers.

    model: a ``relightify.model.LatentModel`` (its device is used); maps: (B, 10, res, res) in
    [-1, 1], meaningful where observed; observed: {map name: known_mask (B|1, 1, res, res)}, 1
    where that map is observed (``{"texture": m}`` for the paper's setting); layout_mask: (B|1,
    1, res, res) the UV layout's face region (holes are filled only inside it; pass it whenever
    the layout has a background); params: the sampler's ``Params`` (default:
    ``default_params(algorithm)``); samples: completions per input, each from its own start
    noise; seed: of the start noise and every step's noise; paste_known: put the observed texels
    back into the decoded maps; seamless: do it with ``seamless_paste`` (the completion's level
    matched to the observed texels around each hole, no colour step at the mask edge;
    docs/samplers.md) instead of a plain replacement; callback: gets every step's report."""
    if samples < 1:
        raise ValueError(f"samples must be at least 1, got {samples}")
    params = params if params is not None else default_params(algorithm)
    device = next(model.parameters()).device
    maps = maps.to(device)
    observed = {k: v.to(device) for k, v in observed.items()}
    layout = layout_mask.to(device) if layout_mask is not None else None
    constraint = encode_partial(model, maps, observed, layout)
    batch = maps.shape[0] * samples
    if samples > 1:
        constraint = Constraint(
            constraint.known.repeat_interleave(samples, 0),
            constraint.known_mask.repeat_interleave(samples, 0),
        )
    decoded, z0, calls, seconds, residuals, step_seconds = _run(
        model, algorithm, params, constraint, batch, seed, device, callback
    )
    if paste_known:
        decoded = _paste_back(model, decoded, maps, observed, layout, samples, seamless)
    return Completion(
        decoded,
        z0,
        constraint,
        algorithm,
        params,
        calls,
        seconds,
        samples,
        residuals,
        step_seconds,
    )


def sample_prior(
    model,
    n: int,
    *,
    algorithm: str = "ddpm",
    params=None,
    seed: int = 0,
    callback: Callable[[dict], None] | None = None,
) -> Completion:
    """``n`` unconditional samples of the prior (the paper's Fig. 3), decoded."""
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    params = params if params is not None else default_params(algorithm)
    device = next(model.parameters()).device
    decoded, z0, calls, seconds, residuals, step_seconds = _run(
        model, algorithm, params, None, n, seed, device, callback
    )
    return Completion(
        decoded, z0, None, algorithm, params, calls, seconds, 1, residuals, step_seconds
    )
