"""evaluation.prior_checks: the spread and seam measures against closed forms, and the command
end to end on a tiny random model and a tiny packed dataset."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from evaluation.prior_checks import (
    edge_step,
    face_mean_colours,
    main,
    one_sided_mask,
    spread,
)
from relightify.model import LatentModel
from tests.train_helpers import write_packed_dataset


def _disc(res: int) -> np.ndarray:
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    return (x - 0.5) ** 2 + (y - 0.5) ** 2 <= 0.4**2


def test_face_mean_colours_average_the_face_texels_only() -> None:
    face = _disc(16)
    maps = np.zeros((2, 16, 16, 3))
    maps[0][face] = [0.2, 0.4, 0.6]
    maps[1][face] = 0.9
    maps[:, ~face] = 5.0  # outside the face: ignored
    assert np.allclose(face_mean_colours(maps, face), [[0.2, 0.4, 0.6], [0.9, 0.9, 0.9]])


def test_spread_of_identical_samples_is_zero_and_matches_numpy() -> None:
    assert np.allclose(spread(np.tile([[0.3, 0.5, 0.7]], (64, 1))), 0.0, rtol=0, atol=1e-12)
    x = np.random.default_rng(0).random((64, 3))
    assert np.allclose(spread(x), np.std(x, axis=0, ddof=1))


def test_one_sided_mask_keeps_the_left_face_and_a_margin() -> None:
    face = np.ones((4, 20), bool)
    known = one_sided_mask(face, margin=0.1)  # u = (c + 0.5) / 20 < 0.6: c <= 11
    assert known[:, :12].all() and not known[:, 12:].any()
    face[:, :2] = False
    assert not one_sided_mask(face, 0.1)[:, :2].any()


@pytest.mark.parametrize("ring", [1, 2, 3])
def test_edge_step_of_a_step_function_is_its_height(ring: int) -> None:
    face = _disc(32)
    known = one_sided_mask(face, 0.05)
    texture = np.where(known[..., None], [0.2, 0.3, 0.4], [0.5, 0.5, 0.5])
    # |0.2 - 0.5|, |0.3 - 0.5|, |0.4 - 0.5| averaged over the channels
    assert edge_step(texture, known, face, ring) == pytest.approx(0.2)
    smooth = np.full((32, 32, 3), 0.5)
    assert edge_step(smooth, known, face, ring) == 0.0


def test_edge_step_of_a_ramp_is_its_slope_times_the_ring() -> None:
    face = np.ones((8, 16), bool)
    known = one_sided_mask(face, 0.0)  # columns 0-7 known
    ramp = np.broadcast_to((np.arange(16) * 0.01)[None, :, None], (8, 16, 1))
    # inside: columns 8 - k .. 7, outside: 8 .. 7 + k; means differ by k slopes
    for k in (1, 2, 4):
        assert edge_step(ramp, known, face, k) == pytest.approx(0.01 * k)


def test_edge_step_ignores_edges_at_holes_and_counts_both_directions() -> None:
    face = np.ones((2, 12), bool)
    face[0, 6] = False  # row 0: the known side ends at a hole: no edge in that row
    known = np.zeros((2, 12), bool)
    known[:, :6] = True
    texture = np.where(known, 1.0, 0.0)[..., None]
    assert edge_step(texture, known, face, 2) == pytest.approx(1.0)
    mirrored = edge_step(texture[:, ::-1], known[:, ::-1], face[:, ::-1], 2)
    assert mirrored == pytest.approx(1.0)
    assert np.isnan(edge_step(texture, np.zeros_like(known), face, 2))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("prior_checks")
    data = write_packed_dataset(root / "ds", res=16, counts=(12, 2, 5))
    checkpoint = root / "model.safetensors"
    LatentModel.random("tiny").save(checkpoint)
    return data, checkpoint


def test_command_end_to_end_on_tiny_data(tiny, tmp_path: Path) -> None:
    data, checkpoint = tiny
    out = tmp_path / "out"
    args = ["--data", str(data), "--checkpoint", str(checkpoint), "--out", str(out),
            "--prior-samples", "6", "--batch", "4", "--steps", "4", "--threads", "1",
            "--no-progress", "--prior-algorithms", "ddim", "ddpm"]  # fmt: skip
    assert main(args) == 0
    for name in ("table.md", "table.csv", "table.tex", "config.json", "per_sample.csv",
                 "prior_checks.png"):  # fmt: skip
        assert (out / name).is_file(), name
    md = (out / "table.md").read_text()
    assert "prior: ddim" in md and "prior: ddpm" in md and "data: train split" in md
    assert "ratio completion / truth" in md and "hidden-texture PSNR" in md
    rows = list(csv.DictReader(open(out / "per_sample.csv")))
    assert len(rows) == 5  # every test sample
    for r in rows:
        assert float(r["step_truth"]) >= 0 and float(r["step_completion"]) >= 0
        assert np.isfinite(float(r["psnr_hidden"]))
    config = json.loads((out / "config.json").read_text())
    assert config["prior_samples"] == 6 and config["seam_algorithm"] == "mcg_ddim"


def test_command_errors_are_one_line(tmp_path: Path, capsys) -> None:
    assert main(["--data", str(tmp_path / "none"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "manifest.json" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
