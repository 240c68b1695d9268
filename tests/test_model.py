"""LatentModel: the interface the samplers use, its checkpoint round trip and the loader's
refusals (pickles, missing tensors, missing metadata)."""

from __future__ import annotations

import json
import pickle

import pytest
import torch
from safetensors.torch import load_file, save_file

from relightify.checkpoint import META_KEY, CheckpointError
from relightify.model import LatentModel

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model() -> LatentModel:
    return LatentModel.random(preset="tiny", seed=0)


def _maps(res: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand((2, 10, res, res), generator=g) * 2 - 1


def test_interface_shapes_ranges_and_channels(model):
    assert model.map_channels == {"texture": (0, 3), "diffuse_albedo": (3, 6),
                                  "specular_albedo": (6, 7), "normals": (7, 10)}  # fmt: skip
    assert model.latent_channels == {"texture": (0, 3), "diffuse_albedo": (3, 6),
                                     "specular_albedo": (6, 9), "normals": (9, 12)}  # fmt: skip
    assert model.res == 16 and model.latent_shape == (12, 8, 8)
    assert model.schedule.num_steps == 1000
    with torch.no_grad():
        z = model.encode(_maps(model.res))
        assert z.shape == (2, *model.latent_shape)
        x = model.decode(z * 10.0)
        assert x.shape == (2, 10, 16, 16) and x.min() >= -1 and x.max() <= 1
        eps = model.unet_eps(z, torch.tensor([0, 999]))
        assert eps.shape == z.shape
    with pytest.raises(ValueError, match=r"\(B, 10, 16, 16\)"):
        model.encode(torch.zeros(1, 10, 32, 32))


def test_encode_is_the_scaled_posterior_mean(model):
    maps = _maps(model.res, 1)
    with torch.no_grad():
        z = model.encode(maps)
        ae = model.autoencoders.nets["specular_albedo"]
        mean = ae.encode(maps[:, 6:7]).latent_dist.mean
    scale = model.scale_factors["specular_albedo"]
    torch.testing.assert_close(z[:, 6:9], mean * scale)


def test_gradient_reaches_the_noisy_latent_not_the_weights(model):
    z_t = torch.randn(1, *model.latent_shape, requires_grad=True)
    model.unet_eps(z_t, torch.tensor([500])).square().sum().backward()
    assert z_t.grad is not None and z_t.grad.abs().sum() > 0
    assert all(p.grad is None for p in model.parameters())


def test_checkpoint_round_trip_in_a_fresh_object(model, tmp_path):
    path = tmp_path / "model.safetensors"
    model.save(path, {"note": "round trip"})
    loaded = LatentModel.from_checkpoint(tmp_path)  # the folder finds model.safetensors
    assert loaded is not model and loaded.meta["note"] == "round trip"
    assert loaded.scale_factors == model.scale_factors
    assert loaded.schedule.betas.tolist() == model.schedule.betas.tolist()
    maps = _maps(model.res, 2)
    t = torch.tensor([3, 700])
    with torch.no_grad():
        z = model.encode(maps)
        assert torch.equal(loaded.encode(maps), z)
        assert torch.equal(loaded.decode(z), model.decode(z))
        assert torch.equal(loaded.unet_eps(z, t), model.unet_eps(z, t))


def test_random_models_are_seeded():
    a, b = LatentModel.random("tiny", seed=3), LatentModel.random("tiny", seed=3)
    c = LatentModel.random("tiny", seed=4)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)


@pytest.mark.parametrize("kind", ["torch_save", "pickle"])
def test_loader_refuses_pickles(tmp_path, kind):
    path = tmp_path / "model.safetensors"
    if kind == "torch_save":
        torch.save({"unet.weight": torch.zeros(2)}, path)
    else:
        path.write_bytes(pickle.dumps({"unet.weight": [0.0]}))
    with pytest.raises(CheckpointError, match="pickle") as err:
        LatentModel.from_checkpoint(path)
    assert str(path) in str(err.value)


def _rewrite(path, drop_tensor=None, drop_meta=None):
    tensors = load_file(str(path))
    from safetensors import safe_open

    with safe_open(str(path), "pt") as f:
        meta = json.loads(f.metadata()[META_KEY])
    if drop_tensor:
        del tensors[drop_tensor]
    if drop_meta:
        node = meta
        *parents, last = drop_meta.split(".")
        for p in parents:
            node = node[p]
        del node[last]
    save_file(tensors, str(path), metadata={META_KEY: json.dumps(meta)})


def test_loader_names_the_file_and_the_missing_tensor(model, tmp_path):
    path = tmp_path / "model.safetensors"
    model.save(path)
    key = next(k for k in load_file(str(path)) if k.startswith("unet."))
    _rewrite(path, drop_tensor=key)
    with pytest.raises(CheckpointError) as err:
        LatentModel.from_checkpoint(path)
    assert str(path) in str(err.value) and key in str(err.value)


@pytest.mark.parametrize("key", ["scale_factors.normals", "schedule.beta_end", "unet"])
def test_loader_names_the_file_and_the_missing_metadata_key(model, tmp_path, key):
    path = tmp_path / "model.safetensors"
    model.save(path)
    _rewrite(path, drop_meta=key)
    with pytest.raises(CheckpointError) as err:
        LatentModel.from_checkpoint(path)
    assert str(path) in str(err.value) and repr(key) in str(err.value)


def test_loader_refuses_a_file_of_another_kind(tmp_path):
    path = tmp_path / "other.safetensors"
    save_file({"x": torch.zeros(1)}, str(path), metadata={"foo": "bar"})
    with pytest.raises(CheckpointError, match="missing metadata key 'relightify'"):
        LatentModel.from_checkpoint(path)


def test_eps_skip_output_of_the_v_target_is_the_true_noise(model):
    """eps = sqrt(1 - a) z_t + sqrt(a) v with v = sqrt(a) eps - sqrt(1 - a) z0 (closed form)."""
    from relightify.model import eps_from_output

    g = torch.Generator().manual_seed(5)
    z0, eps = torch.randn((2, 3, 8, 4, 4), generator=g, dtype=torch.float64)
    t = torch.tensor([0, 500, 999])
    a = model.schedule.alpha_bar(t, z0)
    z_t = model.schedule.q_sample(z0, t, eps)
    v = a.sqrt() * eps - (1 - a).sqrt() * z0
    torch.testing.assert_close(eps_from_output(v, z_t, t, model.schedule, "eps_skip"), eps)
    assert eps_from_output(v, z_t, t, model.schedule, "eps") is v


def test_unet_layouts_agree_and_checkpoints_do_not_depend_on_them(tmp_path):
    """NHWC (the default) and NCHW are the same network: eps and its input gradient agree to
    float rounding, and the written checkpoint is byte-identical."""
    model = LatentModel.random(preset="tiny", seed=3)
    g = torch.Generator().manual_seed(1)
    z = torch.randn((2, *model.latent_shape), generator=g)
    out = {}
    for name, fmt in (("nhwc", torch.channels_last), ("nchw", torch.contiguous_format)):
        model.set_memory_format(fmt)
        zz = z.clone().requires_grad_(True)
        eps = model.unet_eps(zz, torch.tensor([10, 900]))
        (grad,) = torch.autograd.grad(eps.pow(2).sum(), zz)
        model.save(tmp_path / f"{name}.safetensors")
        out[name] = eps.detach(), grad
    for a, b in zip(out["nhwc"], out["nchw"], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    files = [(tmp_path / f"{name}.safetensors").read_bytes() for name in out]
    assert files[0] == files[1]
