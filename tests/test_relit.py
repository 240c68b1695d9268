"""evaluation.relit: --quick end to end on a tiny dataset with a tiny untrained model (grid,
CSV, tables; the truth scored against itself), the truth rendered twice with the same seed is
identical, and a grid of a relightify.reconstruct folder."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from evaluation.relit import TRUTH, face_pixels, main, reflectance_maps
from tests.test_evaluation import tiny_dataset  # noqa: F401  (a fixture)
from tests.test_reconstruct import TrueLandmarks, _cfg, scene, tiny_model  # noqa: F401


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory) -> Path:
    from relightify.model import LatentModel

    path = tmp_path_factory.mktemp("relit_model") / "model.safetensors"
    LatentModel.random("tiny").save(path)
    return path


def test_quick_run_writes_grid_csv_and_tables(tiny_dataset: Path, tiny_checkpoint: Path,  # noqa: F811
                                              tmp_path: Path) -> None:  # fmt: skip
    out = tmp_path / "relit"
    args = ["--data", str(tiny_dataset), "--checkpoint", str(tiny_checkpoint), "--out",
            str(out), "--cache", str(tmp_path / "cache"), "--quick", "--threads", "1",
            "--no-progress"]  # fmt: skip
    assert main(args) == 0
    for name in ("relit_metrics.csv", "table.md", "summary.png", "config.json"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader(open(out / "relit_metrics.csv")))
    samples = {r["sample"] for r in rows}
    assert len(samples) == 1 and (out / f"{samples.pop()}.png").is_file()
    methods = {r["method"] for r in rows}
    assert methods == {TRUTH, "repaint", "mcg_ddim", "train mean maps", "delighting + flat normal"}
    views = {r["view"] for r in rows}
    assert views == {"yaw 0°", "yaw 30°"}
    assert len(rows) == len(methods) * 3  # two maps and the second view
    for r in rows:
        psnr = float(r["psnr"])
        if r["method"] == TRUTH:
            assert psnr > 90.0  # the truth's render against itself
        else:
            assert 3.0 < psnr < 90.0 and 0.0 < float(r["ssim"]) <= 1.0
    md = (out / "table.md").read_text()
    assert "Relit-image error" in md and f"| {TRUTH} |" not in md
    # Resumable: a second run renders nothing new and writes the same CSV.
    before = (out / "relit_metrics.csv").read_text()
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").rglob("*.np*")}
    assert main(args) == 0
    assert (out / "relit_metrics.csv").read_text() == before
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())


def test_truth_rendered_twice_with_the_same_seed_is_identical(tiny_dataset: Path) -> None:  # noqa: F811
    """Independent of the cache: two renders of the true maps give the same image, so a method
    whose maps equal the truth scores infinite PSNR and every difference comes from the maps."""
    from evaluation.protocol import ProtocolConfig, protocol_camera, read_manifest, subject_mesh
    from relightify.reconstruct.views import relit_render
    from uvmaps.conventions import MAPS, model_space
    from uvmaps.image_io import read_exr

    manifest = read_manifest(tiny_dataset)
    record = next(r for r in manifest["samples"] if r["split"] == "test")
    folder = tiny_dataset / "samples" / record["id"]
    maps = reflectance_maps(model_space(**{n: read_exr(folder / s.file) for n, s in MAPS.items()}))
    mesh = subject_mesh(manifest, record["subject"])
    target = mesh.vertices.mean(0).astype(np.float64)
    camera = protocol_camera(30.0, 0.0, target, ProtocolConfig(), 40)
    first = relit_render(mesh, maps, camera, "overcast_03", 4)
    second = relit_render(mesh, maps, camera, "overcast_03", 4)
    assert np.array_equal(first, second)
    from datagen.face_model import FaceModel

    region = face_pixels(mesh, camera, FaceModel.default().face_mask_texture(64))
    assert 0 < region.sum() < region.size


def test_reconstruction_folders_give_one_grid(scene, tiny_model, tmp_path: Path) -> None:  # noqa: F811
    from relightify.reconstruct.pipeline import reconstruct

    det = TrueLandmarks([(scene["vertices"], scene["camera"])])
    faces = tmp_path / "faces"
    summary = reconstruct([scene["folder"]], faces, _cfg(turntable_frames=0), model=tiny_model,
                          detector=det, progress=False)  # fmt: skip
    assert not summary.failed
    out = tmp_path / "relit"
    args = ["--reconstructions", str(faces), "--out", str(out), "--cache", str(tmp_path / "c"),
            "--quick", "--threads", "1", "--no-progress"]  # fmt: skip
    assert main(args) == 0
    grid = Image.open(out / "reconstructions.png")
    # One row (the photo) of input, fit, textured view and two relit columns.
    assert grid.size[0] > 3 * grid.size[1]
    assert json.loads((out / "config.json").read_text())["reconstructions"] == str(faces)
    assert not (out / "relit_metrics.csv").exists()


def test_relit_finds_the_dataset_s_generated_maps_and_takes_one_column_per_family(
    tmp_path,
) -> None:
    """A dataset's generated test maps are found in its envmaps_generated folder (the name the
    dataset command writes), and the default columns are the first test map of each family."""
    from datagen.dataset.inputs import GENERATED_FOLDER
    from envmaps import envmap_family
    from envmaps.generate import random_specs
    from evaluation import relit

    data = tmp_path / "ds"
    (data / GENERATED_FOLDER).mkdir(parents=True)
    names = [f"{spec.name}.exr" for spec in random_specs(12)]
    for name in names:
        (data / GENERATED_FOLDER / name).write_bytes(b"")
    manifest = {"splits": {"test": {"envmaps": names}}}
    columns = relit._columns(relit.RelitConfig(data=data), manifest)
    families = [envmap_family(c) for c in columns]
    assert sorted(families) == sorted(set(envmap_family(n) for n in names))
    for column in columns:
        first = min(n for n in names if envmap_family(n) == envmap_family(column))
        assert column == str(data / GENERATED_FOLDER / first)
    with pytest.raises(ValueError, match=r"no nope\.exr"):
        relit._envmap_stem("nope.exr", data)
