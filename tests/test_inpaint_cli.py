"""``python -m relightify.sample`` on a random tiny model: the four maps, a contact sheet and
the config for a completion and for samples of the prior; clear errors for bad inputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from relightify.model import LatentModel
from relightify.sample import MAP_FILES, main
from tests.inpaint_helpers import single_thread, write_partial_texture  # noqa: F401
from uvmaps.image_io import read_png, write_png


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("sample_inputs")
    model = LatentModel.random("tiny", seed=0)
    model.save(folder / "model.safetensors")
    res = model.res
    _, known = write_partial_texture(folder, res)
    write_png(folder / "small_mask.png", known[::2, ::2])
    write_png(folder / "normals.png", np.full((res, res, 3), [0.5, 0.5, 1.0], np.float32))
    return {
        "checkpoint": folder / "model.safetensors",
        "partial": folder / "partial.png",
        "mask": folder / "known_mask.png",
        "small_mask": folder / "small_mask.png",
        "normals": folder / "normals.png",
    }


def complete(inputs, out: Path, *extra: str, mask: str = "mask") -> int:
    return main([
        "--checkpoint", str(inputs["checkpoint"]), "--partial", str(inputs["partial"]),
        "--known-mask", str(inputs[mask]), "--out", str(out), *extra,
    ])  # fmt: skip


@pytest.mark.parametrize(
    "algorithm, steps, calls",
    [("mcg", 12, 12), ("mcg_ddim", 6, 6), ("score_sde", 12, 12), ("repaint", 12, 12 + 3 * 3)],
)
def test_completion_writes_the_four_maps(inputs, tmp_path, algorithm, steps, calls) -> None:
    extra = ["--algorithm", algorithm, "--steps", str(steps)]
    if algorithm == "repaint":
        extra += ["--jump-length", "3", "--jump-n-sample", "2"]  # 3 points (0, 3, 6), 3 more each
    assert complete(inputs, tmp_path, *extra) == 0
    for name in MAP_FILES.values():
        image = read_png(tmp_path / name)
        assert image.shape[:2] == (16, 16)
    assert read_png(tmp_path / "specular_albedo.png").shape[2] == 1
    assert (tmp_path / "contact_sheet.png").stat().st_size > 1000
    record = json.loads((tmp_path / "config.json").read_text())
    assert record["algorithm"] == algorithm and record["model_calls"] == calls
    assert len(record["residual_per_step"]) == calls
    # Observed texels are pasted back after decoding, bit for bit.
    partial, done = read_png(inputs["partial"]), read_png(tmp_path / "texture.png")
    assert np.array_equal(done[:, :8], partial[:, :8])


def test_completion_without_paste_back(inputs, tmp_path) -> None:
    assert complete(inputs, tmp_path, "--steps", "4", "--no-paste-known") == 0
    partial, done = read_png(inputs["partial"]), read_png(tmp_path / "texture.png")
    assert not np.array_equal(done[:, :8], partial[:, :8])


def test_completion_with_known_normals(inputs, tmp_path) -> None:
    assert (
        complete(inputs, tmp_path, "--steps", "4", "--known-normals", str(inputs["normals"])) == 0
    )
    assert np.allclose(read_png(tmp_path / "normals.png"), [0.5, 0.5, 1.0], atol=1 / 255)


def test_prior_samples(inputs, tmp_path) -> None:
    code = main([
        "--checkpoint", str(inputs["checkpoint"]), "--unconditional", "2", "--algorithm", "ddim",
        "--steps", "5", "--out", str(tmp_path),
    ])  # fmt: skip
    assert code == 0
    for i in range(2):
        for name in MAP_FILES.values():
            assert (tmp_path / f"sample_{i:03d}" / name).is_file()
    assert (tmp_path / "contact_sheet.png").is_file()
    assert json.loads((tmp_path / "config.json").read_text())["model_calls"] == 5


def test_mask_of_the_wrong_size(inputs, tmp_path, capsys) -> None:
    assert complete(inputs, tmp_path, mask="small_mask") == 2
    err = capsys.readouterr().err
    assert "small_mask.png: known mask is 8x8" in err and "16x16" in err
    assert not (tmp_path / "texture.png").exists()


def test_default_completion_is_mcg_ddim_and_repaint_runs_100_levels(inputs, tmp_path) -> None:
    from relightify.complete import DEFAULT_ALGORITHM, default_params
    from relightify.model import LatentModel
    from relightify.reconstruct.pipeline import ReconstructConfig

    assert DEFAULT_ALGORITHM == "mcg_ddim" == ReconstructConfig().algorithm
    assert complete(inputs, tmp_path, "--steps", "3") == 0
    record = json.loads((tmp_path / "config.json").read_text())
    assert record["algorithm"] == "mcg_ddim" and record["model_calls"] == 3
    # RePaint's recommended 100 levels: a resampling point every 10 levels but the last, each
    # passed 9 more times over 10 levels: 100 + 9 * 9 * 10 = 910 calls; a given value wins.
    schedule = LatentModel.random("tiny", seed=0).schedule
    assert default_params("repaint").model_calls(schedule) == 100 + 9 * 9 * 10
    assert default_params("repaint", num_steps=12).num_steps == 12


def test_unknown_algorithm(inputs, tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        complete(inputs, tmp_path, "--algorithm", "dps")
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "dps" in err and "mcg_ddim" in err


def test_prior_sampler_cannot_complete(inputs, tmp_path, capsys) -> None:
    assert complete(inputs, tmp_path, "--algorithm", "ddpm") == 2
    assert "a completion needs one of mcg" in capsys.readouterr().err


def test_missing_inputs(inputs, tmp_path, capsys) -> None:
    assert main(["--checkpoint", str(inputs["checkpoint"]), "--out", str(tmp_path)]) == 2
    assert "--partial and --known-mask" in capsys.readouterr().err
    assert complete({**inputs, "partial": tmp_path / "nope.png"}, tmp_path) == 2
    assert "nope.png: no such file" in capsys.readouterr().err


def test_layout_mask_is_read_and_checked(inputs, tmp_path, capsys) -> None:
    assert (
        complete(inputs, tmp_path / "ok", "--steps", "3", "--layout-mask", str(inputs["mask"])) == 0
    )
    assert (tmp_path / "ok" / "texture.png").is_file()
    bad = tmp_path / "bad"
    assert complete(inputs, bad, "--layout-mask", str(inputs["small_mask"])) == 2
    assert "small_mask.png: layout mask is 8x8" in capsys.readouterr().err
    assert not (bad / "texture.png").exists()
