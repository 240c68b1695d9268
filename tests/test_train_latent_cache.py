"""relightify.training.latent_cache: the diffusion stage takes the autoencoder stage's latents
only when they are bit for bit its own encoding, and trains the same weights either way."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from relightify.data import PackedSplit, dataset_meta, dataset_sha256, manifest_sha256
from relightify.model import Autoencoders, LatentModel
from relightify.train import train
from relightify.training.diffusion import encode_split
from relightify.training.latent_cache import (
    autoencoder_hashes,
    encoding_context,
    latents_file,
    load_latents,
    save_latents,
    scaled_latents,
    weights_sha256,
)
from tests.train_helpers import ae_cfg, diff_cfg, write_packed_dataset

BATCH = 3  # not a divisor of the split sizes: the last batch is short


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return write_packed_dataset(tmp_path_factory.mktemp("data"), res=16, counts=(16, 8, 4))


def _context(data: Path, batch: int = BATCH) -> dict:
    meta = dataset_meta(manifest_sha256(data), dataset_sha256(data))
    counts = {s: len(PackedSplit(data, s, 16)) for s in ("train", "val")}
    torch.set_num_threads(1)  # the tests' runs use --threads 1
    return encoding_context(torch.device("cpu"), batch, meta, counts)


def _assert_fresh_encoding(run: Path, data: Path) -> None:
    """The run's latents file holds exactly the final file's encoding of train and val."""
    aes, _ = Autoencoders.from_checkpoint(run)
    cached = load_latents(latents_file(run / "autoencoders.safetensors"), autoencoder_hashes(aes),
                          _context(data))  # fmt: skip
    assert cached is not None
    for split in ("train", "val"):
        fresh = encode_split(aes, PackedSplit(data, split, aes.res), BATCH, "cpu")
        assert torch.equal(scaled_latents(aes, cached[split]), fresh), split


def test_last_weights_latents_are_the_final_files_encoding(dataset, tmp_path):
    run = tmp_path / "ae"
    train(ae_cfg(dataset, run, steps=4, checkpoint_every=2, stats_batch=BATCH))
    _assert_fresh_encoding(run, dataset)


def test_best_per_map_latents_follow_each_maps_chosen_step(dataset, tmp_path):
    run = tmp_path / "ae"
    train(ae_cfg(dataset, run, steps=10, checkpoint_every=2, lr=0.02, stats_batch=BATCH,
                 keep_best_autoencoders=True))  # fmt: skip
    _, meta = Autoencoders.from_checkpoint(run)
    assert len(set(meta["best_steps"].values())) > 1, meta["best_steps"]  # maps of two steps
    assert not latents_file(run / "autoencoders_last.safetensors").exists()
    _assert_fresh_encoding(run, dataset)


def test_diffusion_trains_the_same_weights_with_and_without_the_latents(dataset, tmp_path):
    run = tmp_path / "ae"
    train(ae_cfg(dataset, run, steps=4, checkpoint_every=2, stats_batch=BATCH,
                 mirror_augment=0.5))  # fmt: skip
    plain = tmp_path / "ae_plain"
    shutil.copytree(run, plain)
    latents_file(plain / "autoencoders.safetensors").unlink()
    other_batch = {"stats_batch": 4}  # another batch size: the cache is not taken either
    for name, aes, kw in (("cached", run, {}), ("plain", plain, {}), ("batch", run, other_batch)):
        train(diff_cfg(dataset, aes, tmp_path / name, steps=4, checkpoint_every=2,
                       mirror_augment=0.5, **{"stats_batch": BATCH, **kw}))  # fmt: skip
    metas = {n: LatentModel.from_checkpoint(tmp_path / n).meta for n in ("cached", "plain",
                                                                        "batch")}  # fmt: skip
    assert metas["cached"]["latents_from"] == "autoencoder stage"
    assert metas["plain"]["latents_from"] == metas["batch"]["latents_from"] == "encoded"
    a, b = (load_file(str(tmp_path / n / "model.safetensors")) for n in ("cached", "plain"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert metas["cached"]["val"] == metas["plain"]["val"]


def test_load_refuses_latents_made_otherwise(dataset, tmp_path):
    aes = Autoencoders.build("tiny", seed=0).eval()
    context, hashes = _context(dataset), autoencoder_hashes(aes)
    z = {s: torch.randn(context["counts"][s], *aes.latent_shape) for s in ("train", "val")}
    path = tmp_path / "x_latents.safetensors"
    save_latents(path, z, hashes, context)
    got = load_latents(path, hashes, context)
    assert got is not None and all(torch.equal(got[s], z[s]) for s in z)
    other_weights = autoencoder_hashes(Autoencoders.build("tiny", seed=1))
    assert other_weights["texture"] != hashes["texture"]
    assert load_latents(path, other_weights, context) is None
    assert load_latents(path, hashes, {**context, "threads": context["threads"] + 1}) is None
    assert load_latents(path, hashes, {**context, "batch": BATCH + 1}) is None
    assert load_latents(path, hashes, {**context, "device": "cuda"}) is None
    other_data = {**context["dataset"], "dataset_sha256": "0" * 64}
    assert load_latents(path, hashes, {**context, "dataset": other_data}) is None
    short = {s: v[:-1] for s, v in z.items()}  # a file whose tensors are not the split sizes
    save_latents(path, short, hashes, context)
    assert load_latents(path, hashes, context) is None
    path.write_bytes(b"not a safetensors file")
    assert load_latents(path, hashes, context) is None
    assert load_latents(tmp_path / "missing.safetensors", hashes, context) is None
    with pytest.raises(ValueError, match="need latents"):
        save_latents(path, {"train": z["train"]}, hashes, context)
    assert json.loads(json.dumps(context)) == context  # the context is plain JSON


def test_weights_hash_changes_with_any_weight() -> None:
    net = Autoencoders.build("tiny", seed=0).nets["specular_albedo"]
    before = weights_sha256(net)
    with torch.no_grad():
        p = next(iter(net.parameters()))
        p.view(-1)[0] = torch.nextafter(p.view(-1)[0], torch.tensor(float("inf")))
    assert weights_sha256(net) != before
