"""relightify.train on a tiny synthetic dataset: what a run writes, the latent scale factors,
the self-contained diffusion model, the schedule's pure functions, refusal to resume with other
settings. (Resume after SIGKILL: test_train_resume.py; DDP: test_train_ddp.py.)"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from relightify.checkpoint import CheckpointError
from relightify.data import PackedSplit, dataset_sha256, manifest_sha256
from relightify.model import Autoencoders, LatentModel
from relightify.train import train
from relightify.training.loop import ConfigMismatchError, batch_indices, lr_factor
from tests.train_helpers import ae_cfg, diff_cfg, train_state, write_packed_dataset
from uvmaps.conventions import MAP_CHANNELS


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return write_packed_dataset(tmp_path_factory.mktemp("data"), res=16, counts=(16, 8, 4))


@pytest.fixture(scope="module")
def ae_run(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ae")
    train(ae_cfg(dataset, out, steps=6, checkpoint_every=3))
    return out


def test_autoencoder_run_writes_config_checkpoint_and_logs(ae_run, dataset):
    config = json.loads((ae_run / "config.json").read_text())
    assert config["steps"] == 6 and config["batch_size"] == 4 and config["preset"] == "tiny"
    _, meta = Autoencoders.from_checkpoint(ae_run)
    assert meta["manifest_sha256"] == manifest_sha256(dataset) and meta["step"] == 6
    assert meta["config"]["kl_weight"] == config["kl_weight"]
    val = (ae_run / "val.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in val[1:]] == ["3", "6"]  # one row per checkpoint
    for name in MAP_CHANNELS:
        assert f"psnr_{name}" in val[0] and f"ssim_{name}" in val[0]
    log = (ae_run / "log.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in log[1:]] == ["2", "4", "6"]
    assert (ae_run / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_scale_factors_make_the_training_latents_unit_std(ae_run, dataset):
    aes, meta = Autoencoders.from_checkpoint(ae_run)
    maps, _ = PackedSplit(dataset, "train", aes.res).batch(range(16))
    with torch.no_grad():
        z = aes.encode(maps).double()
        raw = aes.encode(maps, scaled=False).double()
    for name, (a, b) in aes.latent_channels.items():
        assert abs(float(z[:, a:b].std()) - 1.0) < 1e-5
        assert aes.scale_factors[name] == pytest.approx(1.0 / float(raw[:, a:b].std()), rel=1e-5)
        assert meta["latent_stats"][name]["std"] == pytest.approx(float(raw[:, a:b].std()))


def test_diffusion_run_gives_a_self_contained_model(ae_run, dataset, tmp_path):
    out = tmp_path / "ldm"
    train(diff_cfg(dataset, ae_run, out, steps=4, checkpoint_every=2))
    model = LatentModel.from_checkpoint(out)
    aes, _ = Autoencoders.from_checkpoint(ae_run)
    assert model.scale_factors == aes.scale_factors
    assert model.meta["manifest_sha256"] == manifest_sha256(dataset)
    assert np.isfinite(model.meta["val"]["val_loss"]) and model.meta["step"] == 4
    assert (out / "config.json").is_file() and (out / "val.csv").is_file()
    maps, _ = PackedSplit(dataset, "val", model.res).batch([0, 1])
    with torch.no_grad():
        assert torch.equal(model.encode(maps), aes.encode(maps))
    rows = [r.split(",") for r in (out / "val.csv").read_text().splitlines()]
    col = rows[0].index("val_loss")
    best_step = min(rows[1:], key=lambda r: float(r[col]))[0]
    best = LatentModel.from_checkpoint(out / "model_best.safetensors")
    assert best.meta["step"] == int(best_step)


def test_diffusion_accepts_its_dataset_merged_again_and_refuses_another(ae_run, dataset, tmp_path):
    """The autoencoders' dataset with a new code_version stamp (a re-merge at another commit)
    is the same dataset; the same files with one packed byte changed are not."""
    _, meta = Autoencoders.from_checkpoint(ae_run)
    assert meta["dataset_sha256"] == dataset_sha256(dataset)
    restamped = tmp_path / "restamped"
    shutil.copytree(dataset, restamped)
    manifest = json.loads((restamped / "manifest.json").read_text())
    (restamped / "manifest.json").write_text(json.dumps({**manifest, "code_version": "x (1)"}))
    assert manifest_sha256(restamped) != manifest_sha256(dataset)
    train(diff_cfg(restamped, ae_run, tmp_path / "ldm", steps=1, checkpoint_every=1))
    model = LatentModel.from_checkpoint(tmp_path / "ldm")
    assert model.meta["dataset_sha256"] == dataset_sha256(dataset)
    assert model.meta["manifest_sha256"] == manifest_sha256(restamped)
    data = restamped / "packed" / "train.npy"
    changed = bytearray(data.read_bytes())
    changed[-1] ^= 1
    data.write_bytes(bytes(changed))
    with pytest.raises(CheckpointError, match=r"trained on another dataset.*dataset_sha256"):
        train(diff_cfg(restamped, ae_run, tmp_path / "ldm2", steps=1, checkpoint_every=1))


def test_init_from_fine_tunes_a_whole_model_on_another_dataset(ae_run, dataset, tmp_path):
    """--init-from: the model's autoencoders and scale factors are kept bit for bit, and the
    UNet starts from its weights: after one AdamW step (whose update is at most lr per weight,
    m / sqrt(v) = g / |g| on the first step) no weight moved further than lr, while a fresh
    UNet (of another seed) is far from it; the metadata names the model and both datasets."""
    from relightify.checkpoint import file_sha256

    source = tmp_path / "ldm"
    train(diff_cfg(dataset, ae_run, source, steps=4, checkpoint_every=4))
    other = write_packed_dataset(tmp_path / "other", res=16, counts=(12, 4, 4), seed=5)
    assert dataset_sha256(other) != dataset_sha256(dataset)
    lr = 1e-4
    out = tmp_path / "tuned"
    train(diff_cfg(other, None, out, steps=1, checkpoint_every=1, lr=lr,
                   warmup_steps=1, init_from=source / "model.safetensors"))  # fmt: skip
    a, b = LatentModel.from_checkpoint(source), LatentModel.from_checkpoint(out)
    assert b.scale_factors == a.scale_factors
    for (name, x), (_, y) in zip(a.autoencoders.state_dict().items(),
                                 b.autoencoders.state_dict().items(), strict=True):  # fmt: skip
        assert torch.equal(x, y), name
    moved = [
        float((y - x).abs().max())
        for x, y in zip(a.unet.state_dict().values(), b.unet.state_dict().values(), strict=True)
    ]
    assert 0 < max(moved) <= lr * 1.001
    fresh = tmp_path / "fresh"
    train(
        diff_cfg(dataset, ae_run, fresh, steps=1, checkpoint_every=1, lr=lr, warmup_steps=1, seed=1)
    )  # another initialisation
    c = LatentModel.from_checkpoint(fresh)
    far = max(
        float((y - x).abs().max())
        for x, y in zip(a.unet.state_dict().values(), c.unet.state_dict().values(), strict=True)
    )
    assert far > 100 * lr
    assert b.meta["dataset_sha256"] == dataset_sha256(other)
    assert b.meta["init_from"] == {
        "sha256": file_sha256(source / "model.safetensors"),
        "dataset_sha256": dataset_sha256(dataset),
        "manifest_sha256": manifest_sha256(dataset),
        "step": 4,
    }
    assert json.loads((out / "config.json").read_text())["autoencoders"] is None
    with pytest.raises(CheckpointError):
        train(diff_cfg(other, None, tmp_path / "bad", steps=1, checkpoint_every=1,
                       init_from=ae_run / "autoencoders.safetensors"))  # fmt: skip


@pytest.mark.parametrize("both", [True, False])
def test_diffusion_needs_exactly_one_of_autoencoders_and_init_from(dataset, tmp_path, both):
    """Neither --autoencoders nor --init-from, or both: refused before anything is written."""
    cfg = diff_cfg(dataset, tmp_path / "ae" if both else None, tmp_path / "ldm", steps=1,
                   init_from=tmp_path / "model.safetensors" if both else None)  # fmt: skip
    with pytest.raises(ValueError, match=r"--autoencoders.*--init-from"):
        train(cfg)
    assert not (tmp_path / "ldm").exists()


def test_lr_schedule_and_batches_are_pure_functions_of_the_step():
    assert lr_factor(0, 100, 10, 0.1) == pytest.approx(0.1)
    assert lr_factor(9, 100, 10, 0.1) == pytest.approx(1.0)
    assert lr_factor(99, 100, 10, 0.1) == pytest.approx(0.1, abs=1e-3)
    epoch0 = np.concatenate([batch_indices(0, s, 10, 3) for s in range(3)])
    assert len(set(epoch0)) == 9  # one epoch: no repeats, the remainder dropped
    assert np.array_equal(batch_indices(0, 4, 10, 3), batch_indices(0, 4, 10, 3))


def test_resume_with_other_settings_is_refused(ae_run, dataset):
    with pytest.raises(ConfigMismatchError, match="lr"):
        train(ae_cfg(dataset, ae_run, steps=6, checkpoint_every=3, lr=0.5))


def test_the_patch_discriminator_trains_from_disc_start(dataset, tmp_path):
    train(ae_cfg(dataset, tmp_path, steps=2, checkpoint_every=2, disc_start=1))
    header = (tmp_path / "log.csv").read_text().splitlines()[0].split(",")
    assert {"d_texture", "g_adv_normals"} <= set(header)
    state = train_state(tmp_path)
    assert any(k.startswith("optim.disc_texture.") for k in state)
    assert any(k.startswith("model.disc_normals.") for k in state)


@pytest.mark.slow
def test_paper_preset_builds_and_trains_one_step_at_batch_1(tmp_path):
    """512 x 512 maps, f = 8 (64 x 64 x 12 latents), the LDM-sized UNet; one step each."""
    data = write_packed_dataset(tmp_path / "data", res=512, counts=(1, 1, 1))
    train(ae_cfg(data, tmp_path / "ae", preset="paper", steps=1, batch_size=1, stats_batch=1))
    aes, _ = Autoencoders.from_checkpoint(tmp_path / "ae")
    assert aes.latent_shape == (12, 64, 64)
    assert aes.arch["texture"]["block_out_channels"] == [128, 256, 512, 512]
    train(diff_cfg(data, tmp_path / "ae", tmp_path / "ldm", preset="paper", steps=1,
                   batch_size=1, stats_batch=1, val_draws=1))  # fmt: skip
    model = LatentModel.from_checkpoint(tmp_path / "ldm")
    assert model.unet_arch["block_out_channels"] == [224, 448, 672, 896]
    assert model.res == 512 and model.latent_shape == (12, 64, 64)
    assert np.isfinite(model.meta["val"]["val_loss"])


def test_texture_augmentation_scales_only_the_texture_and_clips():
    from relightify.training.autoencoders import augment_texture

    maps = torch.zeros(1, 10, 2, 2)  # 0.5 in [0, 1]
    gains = torch.tensor([1.0, 1.5, 3.0]).view(1, 3, 1, 1)
    out = augment_texture(maps, gains)
    torch.testing.assert_close(out[0, :3, 0, 0], torch.tensor([0.0, 0.5, 1.0]))  # 0.5, .75, 1
    assert torch.equal(out[:, 3:], maps[:, 3:])
