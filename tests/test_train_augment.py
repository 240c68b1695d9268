"""Optional training features: mirror augmentation (``--mirror-augment``) and each map's best
autoencoder weights (``--keep-best-autoencoders``). (Their resume after SIGKILL:
test_train_resume.py.)"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import relightify.training.loop as loop
from relightify.data import PackedSplit, dataset_meta, mirror_maps
from relightify.model import Autoencoders
from relightify.train import resolve, train
from relightify.training.autoencoders import AutoencoderStage
from relightify.training.loop import batch_indices, mirror_flags
from relightify.training.runtime import Runtime
from tests.train_helpers import ae_cfg, diff_cfg, train_state, write_packed_dataset
from uvmaps.conventions import MAP_CHANNELS, MAP_NAMES, PACKED_CHANNELS

NX = PACKED_CHANNELS.index("N_x01")
CPU = Runtime(0, 1, 0, torch.device("cpu"), None)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return write_packed_dataset(tmp_path_factory.mktemp("data"), res=16, counts=(16, 8, 4))


def test_mirror_swaps_a_texel_and_its_mirror_and_negates_the_normals_x():
    w = 4
    maps = torch.arange(2 * 10 * 2 * w, dtype=torch.float32).view(2, 10, 2, w) / 256.0
    face = torch.zeros(2, 1, 2, w)
    face[:, :, 0, 0] = 1.0  # the top-left texel only
    out, out_face = mirror_maps(maps, face, torch.tensor([True, False]))
    for c in range(10):
        for u in range(w):
            got, src = out[0, c, 1, u], maps[0, c, 1, w - 1 - u]  # texel u <- its mirror
            assert float(got) == (1.0 - float(src) if c == NX else float(src)), (c, u)
    a, b = MAP_CHANNELS["normals"]
    assert a == NX  # x, then y and z kept (only flipped)
    assert torch.equal(out[0, a + 1 : b], maps[0, a + 1 : b].flip(-1))
    assert torch.equal(out[1], maps[1]) and torch.equal(out_face[1], face[1])
    assert out_face[0, 0, 0, w - 1] == 1.0 and out_face[0].sum() == 1.0
    n01 = torch.tensor([0.25, 0.5, 1.0])  # n = (-0.5, 0, 1) -> (0.5, 0, 1)
    m = torch.zeros(1, 10, 1, 1)
    m[0, a:b, 0, 0] = n01
    flipped, _ = mirror_maps(m, torch.ones(1, 1, 1, 1), torch.tensor([True]))
    assert flipped[0, a:b, 0, 0].tolist() == [0.75, 0.5, 1.0]


def test_mirroring_twice_is_the_identity():
    rng = np.random.default_rng(1)
    maps = torch.from_numpy(rng.random((3, 10, 8, 8)).astype(np.float16).astype(np.float32))
    face = torch.from_numpy((rng.random((3, 1, 8, 8)) > 0.5).astype(np.float32))
    flip = torch.tensor([True, False, True])
    once = mirror_maps(maps, face, flip)
    twice = mirror_maps(*once, flip)
    assert not torch.equal(once[0], maps)
    assert torch.equal(twice[0], maps) and torch.equal(twice[1], face)


def test_a_mirrored_batch_is_the_mirror_of_the_batch_in_network_space(dataset):
    split = PackedSplit(dataset, "train", 8)  # resized from 16 px after mirroring
    plain, face = split.batch([3, 5])
    mirrored, mface = split.batch([3, 5], mirror=[True, False])
    expect = plain[0].flip(-1)
    expect[NX] = -expect[NX]  # x in [-1, 1] -> -x
    torch.testing.assert_close(mirrored[0], expect, rtol=0, atol=1e-6)
    assert torch.equal(mirrored[1], plain[1]) and torch.equal(mface[0], face[0].flip(-1))


def _stage(dataset, tmp_path, **kw) -> AutoencoderStage:
    cfg = resolve(ae_cfg(dataset, tmp_path, **kw))
    return AutoencoderStage(cfg, CPU, dataset_meta("sha"))


def test_with_p0_training_batches_are_bit_identical(dataset, tmp_path):
    stage = _stage(dataset, tmp_path, mirror_augment=0.0)
    for step in range(6):
        idx = batch_indices(0, step, len(stage.train), 4)
        assert torch.equal(stage.train_batch(step)[0], stage.train.batch(idx)[0])
        assert not mirror_flags(0, step, 4, 0.0).any()
    assert not any(mirror_flags(0, s, 4, 0.0).any() for s in range(100))


def test_with_p1_every_training_sample_is_mirrored(dataset, tmp_path):
    stage = _stage(dataset, tmp_path, mirror_augment=1.0)
    for step in range(6):
        idx = batch_indices(0, step, len(stage.train), 4)
        maps, face = stage.train_batch(step)
        want, want_face = stage.train.batch(idx, mirror=[True] * 4)
        assert torch.equal(maps, want) and torch.equal(face, want_face)
        assert not torch.equal(maps, stage.train.batch(idx)[0])
    flags = torch.stack([mirror_flags(0, s, 64, 0.5) for s in range(4)])
    assert torch.equal(flags, torch.stack([mirror_flags(0, s, 64, 0.5) for s in range(4)]))
    assert 0.3 < float(flags.float().mean()) < 0.7  # a mix, the same on every call


def test_mirror_augment_must_be_a_probability(dataset, tmp_path):
    with pytest.raises(ValueError, match="mirror-augment"):
        resolve(ae_cfg(dataset, tmp_path, mirror_augment=1.5))


def test_new_settings_at_their_defaults_stay_out_of_config_and_checkpoints(dataset, tmp_path):
    train(ae_cfg(dataset, tmp_path / "ae", steps=2, checkpoint_every=2))
    config = json.loads((tmp_path / "ae" / "config.json").read_text())
    _, meta = Autoencoders.from_checkpoint(tmp_path / "ae")
    for key in ("mirror_augment", "keep_best_autoencoders"):
        assert key not in config and key not in meta["config"]
    assert not (tmp_path / "ae" / "autoencoders_best.json").exists()


def test_augmented_runs_are_deterministic(dataset, tmp_path):
    for run in ("a", "b"):
        train(ae_cfg(dataset, tmp_path / run, steps=4, checkpoint_every=2, mirror_augment=0.5))
        train(diff_cfg(dataset, tmp_path / run, tmp_path / f"ldm_{run}", steps=4,
                       checkpoint_every=2, mirror_augment=0.5))  # fmt: skip
    for stage in ("a", "ldm_a"):
        a, b = train_state(tmp_path / stage), train_state(tmp_path / stage.replace("a", "b"))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    for f in ("a/autoencoders.safetensors", "ldm_a/model.safetensors"):  # their metadata
        a, b = (load_file(str(tmp_path / g)) for g in (f, f.replace("a", "b", 1)))  # has times
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    config = json.loads((tmp_path / "ldm_a" / "config.json").read_text())
    assert config["mirror_augment"] == 0.5
    plain = tmp_path / "plain"
    train(ae_cfg(dataset, plain, steps=4, checkpoint_every=2))
    key = "model.texture.encoder.conv_in.weight"
    assert not torch.equal(train_state(plain)[key], train_state(tmp_path / "a")[key])


def test_best_autoencoder_per_map_is_the_argmax_of_its_val_psnr(dataset, tmp_path, monkeypatch):
    saved = {}
    original = loop.save_train_state

    def keep_copies(path, state, step, meta):  # the EMA weights saved at each checkpoint
        original(path, state, step, meta)
        saved[step] = train_state(path.parent)

    monkeypatch.setattr(loop, "save_train_state", keep_copies)
    out = tmp_path / "ae"
    train(ae_cfg(dataset, out, steps=10, checkpoint_every=2, lr=0.02,
                 keep_best_autoencoders=True))  # fmt: skip
    with open(out / "val.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    aes, meta = Autoencoders.from_checkpoint(out)  # the file the diffusion stage reads
    chosen = json.loads((out / "autoencoders_best.json").read_text())["maps"]
    last, last_meta = Autoencoders.from_checkpoint(out / "autoencoders_last.safetensors")
    assert last_meta["step"] == 10 and meta["weights"] == "ema_best_val_psnr_per_map"
    steps = {}
    for name in MAP_NAMES:
        psnr = [float(r[f"psnr_{name}"]) for r in rows]
        steps[name] = int(rows[int(np.argmax(psnr))]["step"])
        assert meta["best_steps"][name] == chosen[name]["step"] == steps[name]
        assert chosen[name]["psnr"] == pytest.approx(max(psnr), rel=1e-5)
        ema = saved[steps[name]]
        for key, value in aes.nets[name].state_dict().items():
            assert torch.equal(value, ema[f"ema.{name}.{key}"]), (name, key)
        assert meta["val"][f"psnr_{name}"] == pytest.approx(max(psnr), rel=1e-5)
        for key, value in last.nets[name].state_dict().items():  # the last EMA weights
            assert torch.equal(value, saved[10][f"ema.{name}.{key}"]), (name, key)
    # the diffusion stage trains on the chosen autoencoders
    train(diff_cfg(dataset, out, tmp_path / "ldm", steps=2, checkpoint_every=2))
