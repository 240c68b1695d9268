"""datagen.variety: closed-form figures on tiny packed datasets written here, the blur against a
brute-force normalised convolution, the PSNRs against the evaluation's metrics, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from datagen.variety import blur_normals, main, measure
from uvmaps.conventions import MAP_CHANNELS, PACKED_CHANNELS, linear_to_srgb, srgb_to_linear

RES = 12
AD, AS, N, T = (slice(*MAP_CHANNELS[k]) for k in
                ("diffuse_albedo", "specular_albedo", "normals", "texture"))  # fmt: skip


def _face(res: int = RES) -> np.ndarray:
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    return ((x - 0.5) / 0.42) ** 2 + ((y - 0.5) / 0.45) ** 2 <= 1.0


def _write(root: Path, splits: dict[str, np.ndarray], masks: dict[str, np.ndarray] | None = None,
           dtype=np.float32) -> Path:  # fmt: skip
    """A packed dataset folder: manifest.json and packed/<split>.npy (+ face masks)."""
    (root / "packed").mkdir(parents=True)
    info = {}
    for split, maps in splits.items():
        mask = _face(maps.shape[1]) if masks is None or split not in masks else masks[split]
        mask = np.broadcast_to(mask, maps.shape[:3]).astype(np.uint8)
        np.save(root / "packed" / f"{split}.npy", maps.astype(dtype))
        np.save(root / "packed" / f"{split}_face_mask.npy", mask)
        info[split] = {"data": f"packed/{split}.npy", "face_mask": f"packed/{split}_face_mask.npy",
                       "ids": [f"{split}_{i}" for i in range(len(maps))]}  # fmt: skip
    manifest = {"schema_version": 1, "packed": {"channels": PACKED_CHANNELS, "splits": info}}
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


def _maps(n: int, rng: np.random.Generator, res: int = RES) -> np.ndarray:
    """(n, res, res, 10) random model-space maps with unit normals."""
    x = rng.uniform(0.1, 0.9, (n, res, res, 10))
    v = rng.normal(0, 0.15, (n, res, res, 3))
    v[..., 2] = 1.0
    x[..., N] = (v / np.linalg.norm(v, axis=-1, keepdims=True) + 1) / 2
    return x


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_a_gained_mean_albedo_scores_very_high_with_the_gain_and_known_psnr_without(
    tmp_path,
) -> None:
    rng = np.random.default_rng(0)
    base = _maps(1, rng)[0]
    base[..., AD] = rng.uniform(0.2, 0.6, (RES, RES, 3))
    train = np.repeat(base[None], 3, 0)  # the train mean is exactly `base`
    gains = np.array([[0.8, 1.1, 1.3], [1.2, 0.9, 0.7]])
    test = np.repeat(base[None], 2, 0)
    for i, g in enumerate(gains):
        test[i, ..., AD] = linear_to_srgb(srgb_to_linear(base[..., AD]) * g)
    test = test.astype(np.float32).astype(np.float64)
    r = measure(_write(tmp_path / "d", {"train": train, "test": test}))
    face = _face()
    expected = [10 * np.log10(1 / np.mean((test[i, ..., AD][face] - base[..., AD][face]) ** 2))
                for i in range(2)]  # fmt: skip
    assert r["per_sample"]["ad_psnr"] == pytest.approx(expected, rel=1e-6)
    assert r["figures"]["ad_psnr"] == pytest.approx(np.mean(expected), rel=1e-6)
    assert 15 < r["figures"]["ad_psnr"] < 40
    assert min(r["per_sample"]["ad_psnr_gain"]) > 100  # float32 rounding only
    # the other maps equal the mean exactly: infinite PSNR, 0 degrees from the mean
    assert r["figures"]["t_psnr"] == r["figures"]["as_psnr"] == r["figures"]["n_psnr"] == math.inf
    assert r["figures"]["n_deg_from_mean"] == pytest.approx(0.0, abs=1e-4)


def test_normals_rotated_by_a_known_angle_are_that_angle_from_the_mean_per_sample(
    tmp_path,
) -> None:
    y, x = (np.mgrid[0:RES, 0:RES] + 0.5) / RES
    n = _unit(np.stack([0.3 * np.sin(6 * x), 0.2 * np.cos(5 * y), np.ones_like(x)], -1))
    base = np.full((RES, RES, 10), 0.5)
    base[..., N] = (n + 1) / 2
    train = np.repeat(base[None], 2, 0)
    axis = _unit(np.cross(n, [1.0, 0.0, 0.0]))  # perpendicular to n everywhere
    thetas = (3.0, 7.0)
    test = np.repeat(base[None], 2, 0)
    for i, theta in enumerate(np.radians(thetas)):
        rotated = n * np.cos(theta) + np.cross(axis, n) * np.sin(theta)
        test[i, ..., N] = (rotated + 1) / 2
    r = measure(_write(tmp_path / "d", {"train": train, "test": test}))
    assert r["per_sample"]["n_deg_from_mean"] == pytest.approx(thetas, abs=1e-3)
    # averaged per sample (5), not pooled over the texels of both (sqrt((9 + 49) / 2) = 5.39)
    assert r["figures"]["n_deg_from_mean"] == pytest.approx(5.0, abs=1e-3)


def test_the_mean_normal_map_is_renormalised_and_its_psnr_is_the_closed_form(tmp_path) -> None:
    phi = np.radians(20.0)
    train = np.full((2, RES, RES, 10), 0.5)
    train[0, ..., N] = (np.array([0.0, np.sin(phi), np.cos(phi)]) + 1) / 2
    train[1, ..., N] = (np.array([0.0, -np.sin(phi), np.cos(phi)]) + 1) / 2
    test = np.full((1, RES, RES, 10), 0.5)
    test[0, ..., N] = (np.array([0.0, 0.0, 1.0]) + 1) / 2
    r = measure(_write(tmp_path / "d", {"train": train, "test": test}))
    f = r["figures"]
    assert f["n_deg_from_mean"] == pytest.approx(0.0, abs=1e-4)  # mean (0, 0, cos phi) -> +z
    assert f["n_deg_from_flat"] == pytest.approx(0.0, abs=1e-4)
    mse = ((1 - np.cos(phi)) / 2) ** 2 / 3  # only z differs, by (1 - cos phi) / 2
    assert f["n_psnr"] == pytest.approx(10 * np.log10(1 / mse), rel=1e-5)


def test_a_constant_normal_map_is_0_degrees_from_its_blur_whatever_lies_outside_the_face(
    tmp_path,
) -> None:
    rng = np.random.default_rng(1)
    tilt = _unit(np.array([0.3, 0.2, 1.0]))
    test = _maps(2, rng)
    test[:, ..., N] = (tilt + 1) / 2
    outside = ~_face()
    test[1][outside, N] = _maps(1, rng)[0][outside, N]  # noise outside the face region
    r = measure(_write(tmp_path / "d", {"train": _maps(3, rng), "test": test}))
    assert r["per_sample"]["n_deg_from_blur"] == pytest.approx([0, 0], abs=1e-4)
    flat = np.degrees(np.arctan(np.hypot(0.3, 0.2)))
    assert r["figures"]["n_deg_from_flat"] == pytest.approx(flat, abs=1e-4)


def test_blur_is_the_normalised_convolution_within_the_face() -> None:
    rng = np.random.default_rng(2)
    normals = _unit(rng.normal(0, 0.5, (1, RES, RES, 3)) + np.array([0.0, 0.0, 1.0]))
    face = _face()
    face[3, 2:5] = False  # a hole and a ragged edge
    sigma, radius = 1.5, 6  # scipy's window: int(4 sigma + 0.5)
    got = blur_normals(normals, face[None], sigma)[0]
    for i, j in zip(*np.nonzero(face), strict=True):
        num, den = np.zeros(3), 0.0
        for di in range(-radius, radius + 1):
            for dj in range(-radius, radius + 1):
                p, q = i + di, j + dj
                if 0 <= p < RES and 0 <= q < RES and face[p, q]:
                    w = np.exp(-(di * di + dj * dj) / (2 * sigma * sigma))
                    num, den = num + w * normals[0, p, q], den + w
        assert got[i, j] == pytest.approx(num / den / np.linalg.norm(num / den), abs=1e-9)
    assert np.array_equal(got[~face], normals[0][~face])


def test_psnrs_match_the_evaluation_metrics(tmp_path) -> None:
    from evaluation.metrics import psnr_gain_invariant, psnr_region

    rng = np.random.default_rng(3)
    train, test = _maps(5, rng), _maps(3, rng)
    data = _write(tmp_path / "d", {"train": train, "test": test}, dtype=np.float16)
    train = np.load(data / "packed/train.npy").astype(np.float64)
    test = np.load(data / "packed/test.npy").astype(np.float64)
    mean, face = train.mean(0), _face()
    r = measure(data)
    for key, c in (("t_psnr", T), ("ad_psnr", AD), ("as_psnr", AS), ("n_psnr", N)):
        want = [psnr_region(mean[..., c], t[..., c], face) for t in test]
        assert r["per_sample"][key] == pytest.approx(want, rel=1e-6), key
        assert r["figures"][key] == pytest.approx(np.mean(want), rel=1e-6), key
    want = [psnr_gain_invariant(mean[..., AD], t[..., AD], face, per_channel=True) for t in test]
    assert r["per_sample"]["ad_psnr_gain"] == pytest.approx(want, rel=1e-5)


def test_the_command_prints_both_columns_and_writes_json_atomically(tmp_path, capsys) -> None:
    rng = np.random.default_rng(4)
    a = _write(tmp_path / "a", {"train": _maps(4, rng), "test": _maps(2, rng)})
    b = _write(tmp_path / "b", {"train": _maps(4, rng), "test": _maps(3, rng)})
    assert main([str(a), "--compare", str(b)]) == 0
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if line.startswith("| figure"))
    assert str(a) in header and str(b) in header
    assert "2 vs 4" in out and "3 vs 4" in out
    record = json.loads((a / "variety.json").read_text())
    assert record["figures"] == pytest.approx(measure(a)["figures"])
    assert record["compare"]["figures"] == pytest.approx(measure(b)["figures"])
    assert record["command"].startswith("python -m datagen.variety")
    assert [p.name for p in a.iterdir() if p.name.startswith(".")] == []  # no temp file left


def test_an_infinite_psnr_prints_inf_and_is_null_in_the_json(tmp_path, capsys) -> None:
    base = _maps(1, np.random.default_rng(5))
    data = _write(tmp_path / "d", {"train": base, "test": base})
    out = tmp_path / "v.json"
    assert main([str(data), "--out", str(out)]) == 0
    assert "| inf " in capsys.readouterr().out
    assert json.loads(out.read_text())["figures"]["t_psnr"] is None


@pytest.mark.parametrize("case", ["no folder", "no split", "no face texels", "one empty face"])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, case) -> None:
    rng = np.random.default_rng(6)
    splits = {"train": _maps(2, rng), "test": _maps(2, rng)}
    masks = None
    if case == "no split":
        del splits["test"]
    elif case == "no face texels":
        masks = {"test": np.zeros((RES, RES), bool)}
    elif case == "one empty face":
        masks = {"test": np.stack([_face(), np.zeros((RES, RES), bool)])}
    data = tmp_path / "missing" if case == "no folder" else _write(tmp_path / "d", splits, masks)
    assert main([str(data)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("datagen.variety: error: ")
    assert {"no folder": "no such dataset folder", "no split": "no packed split 'test'",
            "no face texels": "no face texels in the test split",
            "one empty face": "sample 1 (test_1) has no face texels"}[case] in err  # fmt: skip
    assert not (tmp_path / "d" / "variety.json").exists()
