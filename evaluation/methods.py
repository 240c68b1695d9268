"""The completion methods compared on the protocol's inputs, all with one batched interface.

``run_method(name, batch, context, seed)`` takes a ``Batch`` of partial textures (N, res,
res, 3) in model space with their known masks (N, res, res) and face masks, and returns the
completed quadruples (N, res, res, 10) in model space [0, 1] (observed texels kept), with the
model calls and seconds of the work. Classical methods complete the texture only and return
the context's mean reflectance maps; the samplers predict all four maps in one pass.

    mean        the train split's mean texture, scaled per channel to the observed colour
    mean_sh     the same mean texture relit: linear, times a 9-coefficient spherical-harmonics
                shading per channel on the views' normals, fitted by ridge least squares so
                that it matches the observed texels (``mean_sh_texture``)
    mirror      hidden texels take their mirror texel (u -> 1 - u) where that is observed; the
                rest is filled smoothly (pull-push)
    biharmonic  scikit-image's ``inpaint_biharmonic`` of the hidden texels
    score_sde, repaint, mcg, mcg_ddim   the model's samplers (``relightify.complete``): the
                observed texels put back seamlessly (``Context.seamless``), optionally the
                per-texel mean of several draws (``Context.posterior_samples``)

Reflectance baselines (``reflectance_baselines``): the train split's mean maps, a classical
delighting of the partial texture (diffuse albedo), and the flat normal (0, 0, 1).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from relightify.spherical_harmonics import fit_sh_lstsq, fit_sh_ridge, sh_basis
from uvmaps.conventions import (
    MAP_CHANNELS,
    encode_normals,
    linear_to_srgb,
    srgb_to_linear,
    to_network,
)

__all__ = [
    "CLASSICAL",
    "SAMPLERS",
    "Batch",
    "Context",
    "MethodResult",
    "delight",
    "mean_sh_texture",
    "parse_sampler_overrides",
    "run_method",
    "sampler_draws",
    "sampler_params",
    "sh_shading_fit",
]

CLASSICAL = ("mean", "mirror", "biharmonic", "mean_sh")
MEAN_SH_RIDGE = 0.01
"""``mean_sh``'s ridge weight on SH bands 1-2, per observed texel: it keeps the fit from
extrapolating to the normals a view does not see; chosen on the val split's hidden texture
among the weights 0-100 (``experiments/hidden_texture_face_or_light/oracle_ceiling.md``)."""
SAMPLERS = ("score_sde", "repaint", "mcg", "mcg_ddim")


@dataclass
class Batch:
    partial: np.ndarray  # (N, res, res, 3) model space, 0 where unknown
    known: np.ndarray  # (N, res, res) bool
    face_mask: np.ndarray  # (N, res, res) bool
    normals: np.ndarray | None = None
    """(N, res, res, 3) world-space unit normals of the geometry each view was unwrapped
    through (``ProtocolInputs.normals``); only ``mean_sh`` needs them."""

    def __len__(self) -> int:
        return len(self.partial)


@dataclass
class Context:
    """What the methods may use besides the inputs: the train split's mean maps (res, res, 10)
    in model space, the layout's face mask (res, res), and the model (for the samplers)."""

    mean_maps: np.ndarray
    layout_mask: np.ndarray
    model: object | None = None
    quick: bool = False
    repaint_levels: int = 100
    seamless: bool = True
    """Samplers: observed texels put back with ``seamless_paste`` (else a plain paste)."""
    posterior_samples: int = 1
    """Samplers: completions per input, averaged per texel (the posterior mean); 1: one draw."""
    sampler_overrides: dict = field(default_factory=dict)
    """Samplers: ``Params`` fields set on top of the evaluation's settings (each applied to
    the samplers that have the field), e.g. ``{"step_size": 4.0}``."""


@dataclass
class MethodResult:
    maps: np.ndarray  # (N, res, res, 10) model space
    model_calls: int
    seconds: float


def _fill(image: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Pull-push fill of (res, res, C) from the known texels (relightify's hole filler)."""
    import torch

    from relightify.inpaint.latent_constraint import fill_holes

    x = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None].float()
    m = torch.from_numpy(known.astype(np.float32))[None, None]
    return fill_holes(x, m)[0].numpy().transpose(1, 2, 0)


def _with_reflectance(texture: np.ndarray, context: Context) -> np.ndarray:
    out = np.repeat(context.mean_maps[None], len(texture), 0).astype(np.float32)
    a, b = MAP_CHANNELS["texture"]
    out[..., a:b] = texture
    return out


def _mean_texture(batch: Batch, context: Context) -> np.ndarray:
    a, b = MAP_CHANNELS["texture"]
    mean = context.mean_maps[..., a:b]
    out = np.empty_like(batch.partial)
    for i in range(len(batch)):
        k = batch.known[i] & batch.face_mask[i]
        scale = batch.partial[i][k].mean(0) / np.maximum(mean[k].mean(0), 1e-6) if k.any() else 1.0
        fill = np.clip(mean * scale, 0.0, 1.0)
        out[i] = np.where(batch.known[i][..., None], batch.partial[i], fill)
    return out


def mean_sh_texture(
    partial: np.ndarray,
    known: np.ndarray,
    normals: np.ndarray,
    mean_texture: np.ndarray,
    ridge: float = MEAN_SH_RIDGE,
) -> np.ndarray:
    """The train mean texture relit to match one view -> (res, res, 3) sRGB in [0, 1].

    On the observed texels ``known`` the ratio r = lin(partial) / lin(mean texture) (sRGB
    decoded; the camera gain is 1) is fitted per channel by a 9-coefficient spherical-harmonics
    shading s(n) = sum_k c_k Y_k(n) of the world normals (``sh_basis``; Ramamoorthi and
    Hanrahan 2001), by least squares with ``ridge`` times the texel count on bands 1-2 (band 0,
    the level, is free; ``ridge`` 0 is plain least squares). Every texel then takes lin(mean) x
    max(s(n), 0), re-encoded and clipped; the observed texels are not put back here. With fewer
    than 9 observed texels the shading is the mean ratio (the ``mean`` fill)."""
    lin_mean = np.maximum(srgb_to_linear(mean_texture).astype(np.float64), 1e-6)
    ratio = srgb_to_linear(partial).astype(np.float64)[known] / lin_mean[known]
    if len(ratio) < 9:
        scale = ratio.mean(0) if len(ratio) else np.ones(3)
        return np.clip(linear_to_srgb(np.clip(lin_mean * scale, 0.0, 1.0)), 0.0, 1.0)
    shading = sh_shading_fit(normals, known, ratio, ridge)
    return np.clip(linear_to_srgb(np.clip(lin_mean * shading, 0.0, 1.0)), 0.0, 1.0)


def sh_shading_fit(
    normals: np.ndarray, known: np.ndarray, ratio: np.ndarray, ridge: float
) -> np.ndarray:
    """(res, res, 3) shading max(s(n), 0), s a 9-coefficient SH function per channel of the
    (res, res, 3) unit ``normals`` (``sh_basis``), fitted to ``ratio`` (M, 3) on the M texels
    ``known`` by least squares with ``ridge`` times M on bands 1-2 (band 0 free); needs M >= 9
    when ``ridge`` is 0."""
    basis = sh_basis(normals.astype(np.float64))
    a = basis[known]
    penalty = np.diag([0.0] + [ridge * len(a)] * 8)
    return np.maximum(basis @ fit_sh_ridge(a, ratio, penalty), 0.0)


def _mean_sh(batch: Batch, context: Context) -> np.ndarray:
    if batch.normals is None:
        raise ValueError("method mean_sh needs the views' normals (Batch.normals)")
    a, b = MAP_CHANNELS["texture"]
    mean = context.mean_maps[..., a:b]
    out = np.empty_like(batch.partial)
    for i in range(len(batch)):
        k = batch.known[i] & batch.face_mask[i]
        fill = mean_sh_texture(batch.partial[i], k, batch.normals[i], mean)
        out[i] = np.where(batch.known[i][..., None], batch.partial[i], fill)
    return out


def _mirror(batch: Batch, context: Context) -> np.ndarray:
    out = np.empty_like(batch.partial)
    for i in range(len(batch)):
        known = batch.known[i]
        mirrored, mknown = batch.partial[i][:, ::-1], known[:, ::-1]
        image = np.where(known[..., None], batch.partial[i], mirrored * mknown[..., None])
        have = known | mknown
        filled = np.where(have[..., None], image, _fill(image, have))
        out[i] = np.where(context.layout_mask[..., None], filled, image)
    return out


def _biharmonic(batch: Batch, context: Context) -> np.ndarray:
    from skimage.restoration import inpaint_biharmonic

    out = np.empty_like(batch.partial)
    for i in range(len(batch)):
        holes = ~batch.known[i]
        if not holes.any() or not batch.known[i].any():
            out[i] = batch.partial[i]
            continue
        filled = inpaint_biharmonic(batch.partial[i], holes, channel_axis=-1)
        out[i] = np.clip(filled, 0.0, 1.0)
    return out


def sampler_params(name: str, quick: bool, repaint_levels: int = 100,
                   overrides: Mapping[str, object] | None = None):  # fmt: skip
    """The samplers' settings in the evaluation: their defaults, except RePaint's level count
    (``repaint_levels``, jump 10 x 10, to bound its cost) and, with ``quick``, far fewer steps
    (for tests only: the figures then mean nothing); then ``overrides`` (fields the sampler
    does not have are ignored)."""
    from relightify.complete import default_params

    if quick:
        steps = {"score_sde": 20, "repaint": 10, "mcg": 20, "mcg_ddim": 10}[name]
        given = {"num_steps": steps}
        if name == "repaint":  # MCG+DDIM's resampling stays off, as by default
            given.update(jump_length=3, jump_n_sample=2)
    elif name == "repaint":
        given = {"num_steps": repaint_levels}
    else:
        given = {}
    return default_params(name, **{**given, **(overrides or {})})


def parse_sampler_overrides(items: Sequence[str], samplers: Sequence[str]) -> dict[str, object]:
    """``FIELD=VALUE`` strings into ``{field: value}``, each value converted to the type of
    that field in the ``Params`` of the samplers among ``samplers`` that have it; a field none
    of them has is an error (a typo would otherwise be ignored silently)."""
    from relightify.inpaint import algorithm as sampler_module

    fields = {}
    for name in samplers:
        if name in SAMPLERS:
            params = sampler_params(name, False)
            for f in dataclasses.fields(sampler_module(name).Params):
                fields.setdefault(f.name, getattr(params, f.name))
    out: dict[str, object] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise ValueError(f"--sampler-param {item!r}: expected FIELD=VALUE, e.g. step_size=4")
        if key not in fields:
            raise ValueError(f"--sampler-param {item!r}: none of the samplers {list(samplers)} "
                             f"has a field {key!r}; fields: {sorted(fields)}")  # fmt: skip
        current = fields[key]
        try:
            out[key] = type(current)(text) if current is not None else int(text)
        except ValueError as err:
            raise ValueError(f"--sampler-param {item!r}: {err}") from None
    return out


def sampler_draws(name: str, batch: Batch, context: Context, seed: int, samples: int = 1,
                  paste_known: bool = True):  # fmt: skip
    """(N, samples, res, res, 10) draws of sampler ``name`` in model space [0, 1] for every
    input of ``batch`` (observed texels put back as ``context.seamless`` says unless
    ``paste_known`` is False), and the ``relightify.complete.Completion`` that made them."""
    import torch

    from relightify.complete import complete

    model = context.model
    if model is None:
        raise ValueError(f"method {name} needs the model")
    res = model.res
    n = len(batch)
    maps = torch.zeros(n, 10, res, res)
    a, b = MAP_CHANNELS["texture"]
    maps[:, a:b] = to_network(torch.from_numpy(batch.partial).permute(0, 3, 1, 2))
    known = torch.from_numpy(batch.known.astype(np.float32))[:, None]
    layout = torch.from_numpy(context.layout_mask.astype(np.float32))[None, None]
    params = sampler_params(name, context.quick, context.repaint_levels, context.sampler_overrides)
    result = complete(model, maps, {"texture": known}, layout_mask=layout, algorithm=name,
                      params=params, seed=seed, samples=samples, paste_known=paste_known,
                      seamless=context.seamless)  # fmt: skip
    out = result.unit_maps().permute(0, 2, 3, 1).cpu().numpy().astype(np.float32)
    return out.reshape(n, samples, *out.shape[1:]), result  # row i * k + j: draw j of input i


def _sampler(name: str, batch: Batch, context: Context, seed: int) -> MethodResult:
    draws, result = sampler_draws(name, batch, context, seed, context.posterior_samples)
    return MethodResult(draws.mean(1), result.model_calls, result.seconds)


def run_method(name: str, batch: Batch, context: Context, seed: int = 0) -> MethodResult:
    """Complete every input of ``batch`` with method ``name`` (see the module notes)."""
    if name in SAMPLERS:
        return _sampler(name, batch, context, seed)
    fill = {"mean": _mean_texture, "mirror": _mirror, "biharmonic": _biharmonic,
            "mean_sh": _mean_sh}.get(name)  # fmt: skip
    if fill is None:
        raise ValueError(f"unknown method {name!r}; expected one of {CLASSICAL + SAMPLERS}")
    t0 = time.perf_counter()
    texture = fill(batch, context)
    return MethodResult(_with_reflectance(texture, context), 0, time.perf_counter() - t0)


# ----------------------------------------------------------------------------- reflectance


def delight(partial: np.ndarray, known: np.ndarray, normals: np.ndarray, face_mask: np.ndarray,
            mean_albedo: np.ndarray, layout_mask: np.ndarray) -> np.ndarray:  # fmt: skip
    """Classical delighting of one partial texture -> diffuse albedo (res, res, 3) sRGB.

    The observed texels are linearised (sRGB decoding; the camera gain is 1) and modelled as
    a Lambertian surface of one albedo lit by a 9-coefficient spherical-harmonics irradiance
    per channel, fitted by least squares on the true world normals; each texel's albedo is its
    radiance over the fitted shading, scaled so that its mean over the observed face matches
    the train split's mean albedo there (lighting and albedo scale cannot be told apart from
    one image). Hidden texels are mirror-filled, then pull-push filled; clipped to [0, 1]."""
    obs = known & face_mask
    linear = srgb_to_linear(partial)
    if obs.sum() < 9:
        return mean_albedo.copy()
    basis = sh_basis(normals)
    coef = fit_sh_lstsq(basis[obs], linear[obs])
    shading = np.maximum(basis @ coef, 1e-3)
    albedo = linear / shading
    target = srgb_to_linear(mean_albedo)[obs].mean(0)
    albedo *= target / np.maximum(albedo[obs].mean(0), 1e-6)
    albedo = np.clip(albedo, 0.0, 1.0) * obs[..., None]
    encoded = linear_to_srgb(albedo) * obs[..., None]
    batch = Batch(encoded[None], obs[None], face_mask[None])
    context = Context(np.zeros((*obs.shape, 10), np.float32), layout_mask)
    return _mirror(batch, context)[0]


def flat_normals(shape: tuple[int, int]) -> np.ndarray:
    """The geometry's own tangent-space normal (0, 0, 1) everywhere, encoded: (res, res, 3)."""
    n = np.zeros((*shape, 3), np.float32)
    n[..., 2] = 1.0
    return encode_normals(n)
