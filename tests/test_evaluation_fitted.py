"""The fitted-geometry unwrap of the evaluation (evaluation.fitted) and UVDB folders of photos:
a rendered photo unwrapped through the fitted geometry agrees with its true-geometry unwrap,
a UVDB photo folder runs the table command end to end (--quick), and a photo without a face
is named in a warning and skipped."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from evaluation.protocol import ProtocolInputs, model_resolution
from tests.helpers import require_landmarks_and_renderer

RES, UNWRAP_RES, SIZE = 64, 128, 256
ROOT = Path(__file__).resolve().parents[1]


def test_protocol_key_is_unchanged_by_the_default_fitted_flag() -> None:
    """The true-geometry caches written before ``fitted`` existed keep their key."""
    from evaluation.protocol import ProtocolConfig

    assert ProtocolConfig().key() == "8e95e2c75637"
    assert ProtocolConfig(fitted=True).key() != ProtocolConfig().key()


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory) -> Path:
    """4 subjects x 1 map at 64 px (one test subject): the train split's mean maps."""
    out = tmp_path_factory.mktemp("fitted") / "ds"
    subprocess.run(
        [sys.executable, "-m", "datagen.render_uv", "--envmaps", str(ROOT / "envmaps"), "--out",
         str(out), "--num-subjects", "4", "--per-subject", "1", "--res", "64", "--spp", "2",
         "--max-depth", "2", "--split", "0.5", "0.25", "0.25", "--generated-envmaps", "0"],
        check=True, capture_output=True, cwd=ROOT,
    )  # fmt: skip
    return out


@pytest.fixture(scope="module")
def scene():
    """A face of the embedded model (mesh, skin maps) under a shipped map, and its centre."""
    require_landmarks_and_renderer()
    import torch

    from datagen.default_faces import FaceGenerator, skin_maps
    from datagen.face_model import FaceModel
    from datagen.uv_raster import rasterize_uv
    from envmaps import DEFAULT_FOLDER, read_envmap

    torch.set_num_threads(1)
    face = FaceGenerator(64, FaceModel.default()).generate(np.random.default_rng(3))
    mesh = face.subject.mesh
    raster = rasterize_uv(mesh, UNWRAP_RES)
    target = raster.position[raster.face_mask].mean(0).astype(np.float64)
    env = read_envmap(DEFAULT_FOLDER / "overcast_01.exr")
    return mesh, skin_maps(face.subject), env, raster, target


def _photo(scene, yaw: float):
    """The protocol's camera at ``yaw`` (0.6 m, 30 degrees, 256 px) and its render."""
    from datagen.camera import Camera, render_camera

    mesh, maps, env, _, target = scene
    a = np.radians(yaw)
    eye = target + 0.6 * np.array([np.sin(a), 0.0, np.cos(a)])
    camera = Camera.look_at(tuple(eye), tuple(target), fov_x_deg=30, width=SIZE, height=SIZE)
    return camera, render_camera(mesh, maps, env, camera, spp=8, max_depth=2, seed=1)


def _true_view(scene, camera, render) -> tuple[np.ndarray, np.ndarray]:
    from relightify.reconstruct.unwrap import unwrap
    from uvmaps.conventions import camera_encode

    radiance, observed = unwrap(render, camera, scene[3], 0.4, 0.004)
    return model_resolution(camera_encode(radiance), observed, RES)


@pytest.mark.parametrize(("yaw", "min_iou", "min_psnr"), [(0, 0.78, 23.0), (30, 0.65, 22.0)])
def test_fitted_unwrap_agrees_with_the_true_geometry(scene, yaw, min_iou, min_psnr) -> None:
    """dlib + the landmark fit on a 256 px render: the known masks overlap the true
    geometry's (measured IoU 0.87 at yaw 0, 0.74 at 30) and the texels both observe agree
    (measured 26.1 and 25.2 dB); the fitted pose is near the camera's."""
    from evaluation.fitted import fitted_view
    from uvmaps.conventions import camera_encode

    camera, render = _photo(scene, yaw)
    partial, known = _true_view(scene, camera, render)
    view = fitted_view(camera_encode(render.image), RES, UNWRAP_RES)
    assert view.fitted and view.info["faces"] == 1
    assert view.partial.shape == (RES, RES, 3) and view.known.dtype == bool
    both = view.known & known
    iou = both.sum() / (view.known | known).sum()
    psnr = 10 * np.log10(1.0 / ((view.partial - partial)[both] ** 2).mean())
    assert iou > min_iou, iou
    assert psnr > min_psnr, psnr
    assert abs(view.info["yaw_deg"] - yaw) < 8.0
    assert view.info["landmark_error_px"] < 3.0
    assert np.allclose(np.linalg.norm(view.normals[view.known], axis=-1), 1.0, atol=1e-4)
    json.dumps(view.info)  # the record goes into the cache and fits.csv


def test_fitted_inputs_keep_the_truth_and_record_each_yaw(scene) -> None:
    """A sample's true inputs with a face photo and a blank one: the first refitted (with its
    agreement with the true view), the second recorded as not fitted and left out."""
    from evaluation.fitted import fitted_inputs
    from evaluation.protocol import ProtocolConfig
    from uvmaps.conventions import camera_encode

    camera, render = _photo(scene, 0)
    partial, known = _true_view(scene, camera, render)
    blank = np.full((SIZE, SIZE, 3), 0.5, np.float32)
    zeros = np.zeros((RES, RES, 3), np.float32)
    true = ProtocolInputs(
        "s", "subject", "map", {0: partial, 90: zeros}, {0: known, 90: known},
        np.zeros((RES, RES, 10)), zeros, known, zeros, {0: camera_encode(render.image), 90: blank},
    )  # fmt: skip
    fitted = fitted_inputs(true, ProtocolConfig(fitted=True))
    assert list(fitted.partial) == [0] and sorted(fitted.photos) == [0, 90]
    assert fitted.fits[90] == {"fitted": False, "faces": 0, "fitting_scale": 1.0,
                               "reason": "no face found"}  # fmt: skip
    assert fitted.fits[0]["known_iou_vs_true"] > 0.78
    assert fitted.normals(0) is fitted.view_normals[0]
    assert fitted.truth is true.truth


def _write_photo_uvdb(root: Path, scene) -> None:
    """One identity: a face photo at yaw 0, a photo with no face at yaw 90, and a texture."""
    from uvmaps.conventions import camera_encode
    from uvmaps.image_io import write_png

    camera, render = _photo(scene, 0)
    partial, known = _true_view(scene, camera, render)
    texture = np.where(known[..., None], partial, np.float32([0.6, 0.45, 0.4]))
    write_png(root / "id_a" / "texture.png", texture)
    write_png(root / "id_a" / "photo_0.png", np.clip(camera_encode(render.image), 0, 1))
    rng = np.random.default_rng(0)
    write_png(root / "id_a" / "photo_90.png", rng.uniform(0.4, 0.6, (96, 80, 3)))


def test_uvdb_photos_are_fitted_cached_and_faceless_ones_skipped(scene, tmp_path) -> None:
    from evaluation.uvdb import UVDBWarning, load_uvdb

    _write_photo_uvdb(tmp_path / "uvdb", scene)
    layout = np.ones((RES, RES), bool)
    with pytest.warns(UVDBWarning, match=r"photo_90\.png: no face found; skipped"):
        (inputs,) = load_uvdb(tmp_path / "uvdb", RES, layout, cache=tmp_path / "cache")
    assert list(inputs.partial) == [0] and inputs.fits[0]["fitted"]
    assert inputs.known[0].any() and not inputs.has_reflectance
    assert sorted(inputs.photos) == [0, 90] and inputs.photos[0].shape == (SIZE, SIZE, 3)
    assert len(list((tmp_path / "cache" / "uvdb-photos").glob("*.npz"))) == 2

    class NoDetector:
        def detect(self, image):
            raise AssertionError("the cached views should be read, not refitted")

    with warnings.catch_warnings(record=True):
        (again,) = load_uvdb(tmp_path / "uvdb", RES, layout, cache=tmp_path / "cache",
                             detector=NoDetector())  # fmt: skip
    assert np.array_equal(again.partial[0], inputs.partial[0])
    assert np.array_equal(again.known[0], inputs.known[0])


def test_multipie_table_on_a_uvdb_photo_folder(scene, tiny_data: Path, tmp_path: Path) -> None:
    """The table command in-process on a tiny dataset (the train mean maps) and a photo
    folder: rows for the fitted yaw only, fits.csv and the table say which photos were fitted."""
    from evaluation.multipie_table import main

    data = tiny_data
    _write_photo_uvdb(tmp_path / "uvdb", scene)
    out = tmp_path / "mp"
    with pytest.warns(UserWarning, match=r"photo_90\.png"):
        code = main(["--data", str(data), "--uvdb", str(tmp_path / "uvdb"), "--quick",
                     "--methods", "mean", "biharmonic", "--threads", "1", "--cache",
                     str(tmp_path / "cache"), "--out", str(out), "--no-progress"])  # fmt: skip
    assert code == 0
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert {r["yaw"] for r in rows} == {"0"} and len(rows) == 2
    assert all(float(r["psnr_observed"]) > 23 for r in rows)  # the texture is the true view
    fits = {int(r["yaw"]): r for r in csv.DictReader(open(out / "fits.csv"))}
    assert fits[0]["fitted"] == "1" and fits[90]["fitted"] == "0"
    assert fits[90]["reason"] == "no face found"
    md = (out / "table.md").read_text()
    assert "| photos fitted (face detected) | 1 of 1 | 0 of 1 |" in md
    assert "0°: 1 of 1, ±90°: 0 of 1 photos fitted" in md


def test_fitted_quick_run_reuses_the_true_inputs(scene, tiny_data: Path, tmp_path: Path) -> None:
    """--fitted --quick: the true-geometry inputs are written to their own cache and refitted;
    rows exist for the fitted yaws only; a true-geometry run into the same folder reuses those
    inputs and removes fits.csv."""
    from evaluation.multipie_table import main

    cache, out = tmp_path / "cache", tmp_path / "mp"
    common = ["--data", str(tiny_data), "--quick", "--methods", "mean", "--threads", "1",
              "--cache", str(cache), "--out", str(out), "--no-progress"]  # fmt: skip
    assert main([*common, "--fitted"]) == 0
    fits = list(csv.DictReader(open(out / "fits.csv")))
    assert {int(r["yaw"]) for r in fits} == {0, 60, -60}
    fitted = {r["yaw"] for r in fits if r["fitted"] == "1"}
    assert "0" in fitted
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert {r["yaw"] for r in rows} == fitted
    inputs = sorted(cache.glob("protocol-*/inputs/*.npz"))
    assert len(inputs) == 2  # the true-geometry and the fitted inputs of the one test sample
    stamp = {p: p.stat().st_mtime_ns for p in inputs}
    assert main(common) == 0
    assert all(p.stat().st_mtime_ns == t for p, t in stamp.items())
    assert not (out / "fits.csv").exists()
    assert "Fitted geometry" not in (out / "table.md").read_text()
