"""The diffusion stage trained on a whole model's autoencoders (``--autoencoders
model.safetensors``, e.g. a shipped checkpoint's), and the dataset check for autoencoders
without a dataset content hash (as the shipped checkpoints record theirs): such a checkpoint's
dataset is recognised by its training split's recorded latent statistics, and one changed
training sample is refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from relightify.checkpoint import CheckpointError, file_sha256, read_checkpoint, write_checkpoint
from relightify.model import AUTOENCODERS_FORMAT, LatentModel
from relightify.train import train
from relightify.training.diffusion import load_autoencoders
from tests.train_helpers import ae_cfg, diff_cfg, write_packed_dataset


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Path, Path, Path]:
    """(dataset, autoencoder run, diffusion run on it)."""
    data = write_packed_dataset(tmp_path_factory.mktemp("data"), res=16, counts=(16, 8, 4))
    ae = tmp_path_factory.mktemp("ae")
    train(ae_cfg(data, ae, steps=2, checkpoint_every=2))
    ldm = tmp_path_factory.mktemp("ldm")
    train(diff_cfg(data, ae, ldm, steps=2, checkpoint_every=2))
    return data, ae, ldm


def _states_equal(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_a_model_file_gives_its_autoencoders_and_their_record(runs, tmp_path):
    data, ae, ldm = runs
    from_ae, meta_ae, sha_ae = load_autoencoders(ae / "autoencoders.safetensors")
    from_model, meta_model, sha_model = load_autoencoders(ldm / "model.safetensors")
    assert _states_equal(from_ae, from_model) and from_ae.scale_factors == from_model.scale_factors
    assert sha_model == sha_ae == file_sha256(ae / "autoencoders.safetensors")
    for key in ("val", "latent_stats", "config", "dataset_sha256", "manifest_sha256"):
        assert json.dumps(meta_model[key]) == json.dumps(meta_ae[key]), key
    # a second UNet trained on the model's autoencoders equals one trained on their file
    for name, source in (("via_model", ldm / "model.safetensors"), ("via_file", ae)):
        train(diff_cfg(data, source, tmp_path / name, steps=2, checkpoint_every=2))
    a = LatentModel.from_checkpoint(tmp_path / "via_model")
    b = LatentModel.from_checkpoint(tmp_path / "via_file")
    assert _states_equal(a.unet, b.unet) and _states_equal(a.autoencoders, b.autoencoders)
    assert a.meta["autoencoders_sha256"] == b.meta["autoencoders_sha256"] == sha_ae
    # a fine-tuned model's autoencoders are refused (their dataset is not its UNet's)
    tuned = tmp_path / "tuned"
    train(diff_cfg(data, None, tuned, steps=1, checkpoint_every=1,
                   init_from=ldm / "model.safetensors"))  # fmt: skip
    with pytest.raises(CheckpointError, match="fine-tuned"):
        load_autoencoders(tuned / "model.safetensors")
    with pytest.raises(CheckpointError, match="format"):
        load_autoencoders(ae / "train_state.safetensors")


def _copy_without_content_hash(ae: Path, out: Path) -> Path:
    """The autoencoders file as a checkpoint without a content hash records it: no
    dataset_sha256, and the manifest hash of another merge of the dataset."""
    tensors, meta = read_checkpoint(ae / "autoencoders.safetensors", AUTOENCODERS_FORMAT)
    meta = {k: v for k, v in meta.items() if k != "dataset_sha256"}
    meta["manifest_sha256"] = "0" * 64
    out.mkdir()
    write_checkpoint(out / "autoencoders.safetensors", tensors, meta)
    return out


def test_autoencoders_without_a_content_hash_are_judged_by_their_latent_statistics(runs, tmp_path):
    data, ae, _ = runs
    unhashed = _copy_without_content_hash(ae, tmp_path / "unhashed_ae")
    train(diff_cfg(data, unhashed, tmp_path / "ok", steps=1, checkpoint_every=1))
    model = LatentModel.from_checkpoint(tmp_path / "ok")
    assert model.meta["dataset_identity"] == "latent statistics"
    assert model.meta["latents_from"] == "encoded"
    # with its dataset_sha256 the same check is the content hash's (no such record)
    train(diff_cfg(data, ae, tmp_path / "hashed", steps=1, checkpoint_every=1))
    assert "dataset_identity" not in LatentModel.from_checkpoint(tmp_path / "hashed").meta
    # one training sample's texture brightened on a 4 x 4 patch
    changed = tmp_path / "changed"
    shutil.copytree(data, changed)
    train_file = changed / "packed" / "train.npy"
    arr = np.load(train_file)
    arr[3, 4:8, 4:8, 0:3] = np.clip(arr[3, 4:8, 4:8, 0:3] + 0.1, 0, 1)
    np.save(train_file, arr)
    with pytest.raises(CheckpointError, match=r"latent statistics differ"):
        train(diff_cfg(changed, unhashed, tmp_path / "bad", steps=1, checkpoint_every=1))
    # a checkpoint without a content hash or latent statistics is judged by its manifest alone
    tensors, meta = read_checkpoint(unhashed / "autoencoders.safetensors", AUTOENCODERS_FORMAT)
    bare = tmp_path / "bare"
    bare.mkdir()
    write_checkpoint(bare / "autoencoders.safetensors", tensors,
                     {k: v for k, v in meta.items() if k != "latent_stats"})  # fmt: skip
    with pytest.raises(
        CheckpointError,
        match=r"manifest_sha256 0{64} in the checkpoint, [0-9a-f]{64} in the dataset\)$",
    ):
        train(diff_cfg(data, bare, tmp_path / "bare_run", steps=1, checkpoint_every=1))
