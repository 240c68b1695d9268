"""The maps' conventions: round trips of every encoding, the channel layout, and a dataset
whose manifest disagrees with them being refused with the difference named."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from relightify.data import DataError, PackedSplit
from tests.train_helpers import write_packed_dataset
from uvmaps import conventions as cv


def test_channel_slices_tile_the_quadruple() -> None:
    spans = list(cv.MAP_CHANNELS.values())
    assert spans[0][0] == 0 and spans[-1][1] == cv.NUM_CHANNELS == 10
    assert all(a[1] == b[0] for a, b in itertools.pairwise(spans))
    assert len(cv.PACKED_CHANNELS) == cv.NUM_CHANNELS
    x = np.arange(2 * 3 * 10).reshape(2, 3, 10)
    parts = cv.split_maps(x)
    assert np.array_equal(np.concatenate(list(parts.values()), -1), x)
    t = torch.arange(10.0).reshape(1, 10, 1, 1)
    assert cv.split_maps(t, axis=1)["specular_albedo"].flatten().tolist() == [6.0]


def test_encodings_round_trip_and_match_their_definitions() -> None:
    rng = np.random.default_rng(0)
    x = rng.random(1000).astype(np.float32)
    assert np.allclose(cv.srgb_to_linear(cv.linear_to_srgb(x)), x, atol=1e-6)
    # IEC 61966-2-1 at two points: the linear toe and 0.5 -> 0.7354
    assert cv.linear_to_srgb(np.float32(0.001)) == pytest.approx(0.01292, rel=1e-5)
    assert cv.linear_to_srgb(np.float32(0.5)) == pytest.approx(0.735357, rel=1e-5)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.allclose(cv.decode_normals(cv.encode_normals(n)), n)
    assert np.allclose(cv.from_network(cv.to_network(x)), x, atol=1e-7)
    assert cv.luminance(np.ones(3)) == pytest.approx(1.0)


def test_model_space_of_stored_maps() -> None:
    h = w = 4
    t = np.full((h, w, 3), 0.5, np.float32)
    ad = np.full((h, w, 3), 0.25, np.float32)
    spec = np.full((h, w, 1), 1.5, np.float32)  # out of range: clipped
    n = np.zeros((h, w, 3), np.float32)
    n[..., 2] = 1.0
    q = cv.model_space(t, ad, spec, n)
    assert q.shape == (h, w, 10)
    parts = cv.split_maps(q)
    assert np.allclose(parts["texture"], cv.linear_to_srgb(t))
    assert np.allclose(parts["diffuse_albedo"], cv.linear_to_srgb(ad))
    assert np.allclose(parts["specular_albedo"], 1.0)
    assert np.allclose(parts["normals"], [0.5, 0.5, 1.0])


def test_packed_split_names_what_differs_in_the_manifest(tmp_path: Path) -> None:
    root = write_packed_dataset(tmp_path / "ds", res=8, counts=(2, 1, 1))
    PackedSplit(root, "train", 8)  # agrees: loads
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["packed"]["channels"][7] = "N_x"
    manifest["channels"][1]["colour_space"] = "sRGB-encoded"
    (root / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DataError) as err:
        PackedSplit(root, "train", 8)
    text = str(err.value)
    assert "manifest.json" in text and "packed channel 7 is 'N_x'" in text
    assert "diffuse_albedo.colour_space" in text
    assert "packed channel" not in text.split("diffuse_albedo")[1]  # only what differs
