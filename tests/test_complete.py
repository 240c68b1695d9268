"""The one completion function: it is the samplers' own loop plus encode/decode/paste, so its
output equals running those pieces by hand; several samples per input differ only by noise."""

from __future__ import annotations

from pathlib import Path

import torch

from relightify.complete import complete, default_params, sample_prior
from relightify.denoiser import EpsDenoiser
from relightify.inpaint import algorithm
from relightify.inpaint.latent_constraint import encode_partial, paste_observed, seamless_paste
from relightify.model import LatentModel


def _problem(model):
    g = torch.Generator().manual_seed(1)
    maps = torch.rand(2, 10, model.res, model.res, generator=g) * 2 - 1
    known = torch.zeros(1, 1, model.res, model.res)
    known[..., : model.res // 2] = 1.0
    return maps, {"texture": known}


def test_complete_equals_the_pieces_by_hand() -> None:
    torch.manual_seed(0)
    model = LatentModel.random("tiny")
    maps, observed = _problem(model)
    # With the recommended resampling (jump_n_sample 4): 4 levels, one resampling point at the
    # clean end, walked 3 levels back up 3 more times: 4 + 3 * 3 = 13 model calls.
    params = default_params("mcg_ddim", num_steps=4, jump_length=3)
    result = complete(model, maps, observed, algorithm="mcg_ddim", params=params, seed=5)
    constraint = encode_partial(model, maps, observed)
    g = torch.Generator().manual_seed(5)
    z_T = torch.randn(2, *model.latent_shape, generator=g)
    den = EpsDenoiser(model.unet_eps, model.schedule)
    z0 = algorithm("mcg_ddim").sample(den, z_T, model.schedule, constraint, params, generator=g)
    with torch.no_grad():
        raw = model.decode(z0)
    decoded = seamless_paste(raw, maps, observed, model.map_channels)
    assert torch.equal(result.latents, z0) and torch.equal(result.maps, decoded)
    plain = complete(model, maps, observed, algorithm="mcg_ddim", params=params, seed=5,
                     seamless=False)  # fmt: skip
    assert torch.equal(plain.maps, paste_observed(raw, maps, observed, model.map_channels))
    assert result.model_calls == 13 and len(result.step_seconds) == 13
    assert len(result.residuals) == 13
    a, b = model.map_channels["texture"]
    kept = observed["texture"].bool().expand(2, b - a, -1, -1)
    assert torch.equal(result.maps[:, a:b][kept], maps[:, a:b][kept])
    assert result.unit_maps().min() >= 0 and result.unit_maps().max() <= 1


def test_samples_per_input_share_the_constraint_not_the_noise() -> None:
    torch.manual_seed(0)
    model = LatentModel.random("tiny")
    maps, observed = _problem(model)
    params = default_params("score_sde", num_steps=3)
    result = complete(model, maps, observed, algorithm="score_sde", params=params, samples=3)
    assert result.maps.shape[0] == 6 and result.samples == 3
    known = result.constraint.known
    assert torch.equal(known[0], known[2]) and torch.equal(known[3], known[5])
    assert not torch.equal(result.latents[0], result.latents[1])


def test_prior_is_seeded() -> None:
    torch.manual_seed(0)
    model = LatentModel.random("tiny")
    params = default_params("ddim", num_steps=3)
    a = sample_prior(model, 2, algorithm="ddim", params=params, seed=3)
    b = sample_prior(model, 2, algorithm="ddim", params=params, seed=3)
    assert torch.equal(a.maps, b.maps) and a.constraint is None and a.model_calls == 3


def test_recommended_reflectance_step_and_its_overrides() -> None:
    """MCG+DDIM gets the measured reflectance step unless told otherwise; the sampler module
    keeps Eq. 9 as written; relightify.sample's --reflectance-step reaches the Params."""
    from relightify.inpaint import algorithm as sampler_module
    from relightify.sample import SampleConfig, _params

    assert sampler_module("mcg_ddim").Params().reflectance_step == 1.0
    assert default_params("mcg_ddim").reflectance_step == 2.0
    assert default_params("mcg_ddim", reflectance_step=1.0).reflectance_step == 1.0
    assert default_params("mcg").reflectance_step == 1.0
    given = SampleConfig(out=Path("unused"), reflectance_step=0.5)
    assert _params(given, "mcg_ddim").reflectance_step == 0.5
    assert _params(SampleConfig(out=Path("unused")), "mcg_ddim").reflectance_step == 2.0
    # and the measured resampling, which relightify.sample's RePaint options can override
    assert sampler_module("mcg_ddim").Params().jump_n_sample == 1
    assert default_params("mcg_ddim").jump_n_sample == 4
    assert _params(SampleConfig(out=Path("unused")), "mcg_ddim").jump_n_sample == 4
    assert _params(SampleConfig(out=Path("unused"), jump_n_sample=1), "mcg_ddim").jump_n_sample == 1
    assert _params(SampleConfig(out=Path("unused")), "repaint").jump_n_sample == 10
