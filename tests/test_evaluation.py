"""The evaluation suite: metrics against scikit-image, the unwrap on a closed-form scene, the
classical methods on inputs whose answer is known, and the two table commands end to end on a
tiny dataset (quick mode), including resumption from the cache and --from-metrics."""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from evaluation import methods as M
from evaluation.metrics import psnr_gain_invariant, psnr_region, ssim_region
from evaluation.protocol import area_downsample
from relightify.reconstruct.unwrap import unwrap

ROOT = Path(__file__).resolve().parents[1]


def test_metrics_match_scikit_image() -> None:
    rng = np.random.default_rng(0)
    x = rng.random((32, 32, 3))
    y = np.clip(x + 0.1 * rng.normal(size=x.shape), 0, 1)
    everywhere = np.ones((32, 32), bool)
    assert psnr_region(x, y, everywhere) == pytest.approx(
        peak_signal_noise_ratio(y, x, data_range=1.0), abs=1e-9
    )
    # SSIM: Gaussian window sigma 1.5, population statistics; compare per-texel maps away
    # from the border (scikit-image crops it, we reflect-pad it).
    _, ref = structural_similarity(x, y, data_range=1.0, channel_axis=-1, gaussian_weights=True,
                                   sigma=1.5, use_sample_covariance=False, full=True)  # fmt: skip
    inner = np.zeros((32, 32), bool)
    inner[6:-6, 6:-6] = True
    assert ssim_region(x, y, inner) == pytest.approx(ref.mean(-1)[inner].mean(), abs=1e-6)
    region = rng.random((32, 32)) < 0.5
    mse = ((x - y) ** 2)[region].mean()
    assert psnr_region(x, y, region) == pytest.approx(10 * np.log10(1 / mse), abs=1e-9)
    assert np.isnan(psnr_region(x, y, np.zeros((32, 32), bool)))


def test_gain_invariant_psnr_removes_exactly_a_linear_gain() -> None:
    from uvmaps.conventions import linear_to_srgb, srgb_to_linear

    rng = np.random.default_rng(1)
    truth = rng.uniform(0.2, 0.8, (16, 16, 3)).astype(np.float32)
    face = rng.random((16, 16)) < 0.7
    lin = srgb_to_linear(truth)
    # Half the albedo (twice the exposure): no error once the one gain is removed.
    darker = linear_to_srgb(0.5 * lin)
    assert psnr_region(darker, truth, face) < 25.0
    assert psnr_gain_invariant(darker, truth, face) > 60.0
    # Another light colour is a gain per channel: only the per-channel score removes it, and
    # the scalar score is the PSNR after the closed-form least-squares scalar.
    tinted = linear_to_srgb(lin * np.array([0.5, 0.8, 1.0], np.float32))
    assert psnr_gain_invariant(tinted, truth, face, per_channel=True) > 60.0
    t, y = srgb_to_linear(tinted)[face].astype(np.float64), lin[face].astype(np.float64)
    g = (t * y).sum() / (t * t).sum()
    expected = psnr_region(linear_to_srgb(srgb_to_linear(tinted) * g), truth, face)
    assert psnr_gain_invariant(tinted, truth, face) == pytest.approx(expected, abs=1e-4)
    assert psnr_gain_invariant(tinted, truth, face) < 40.0
    # A change of structure is not a gain: the score stays finite and at most ~ the plain one.
    noisy = np.clip(truth + 0.05 * rng.normal(size=truth.shape), 0, 1).astype(np.float32)
    assert psnr_gain_invariant(noisy, truth, face) == pytest.approx(
        psnr_region(noisy, truth, face), abs=0.3
    )
    assert np.isnan(psnr_gain_invariant(noisy, truth, np.zeros((16, 16), bool)))


def test_sampler_overrides_are_typed_checked_and_change_the_cache_key() -> None:
    from evaluation.runner import _unkeyed_params

    over = M.parse_sampler_overrides(["step_size=4", "num-steps=50"], ["mean", "mcg_ddim"])
    assert over == {"step_size": 4.0, "num_steps": 50}
    assert isinstance(over["step_size"], float) and isinstance(over["num_steps"], int)
    params = M.sampler_params("mcg_ddim", False, 100, over)
    assert (params.step_size, params.num_steps) == (4.0, 50)
    assert M.sampler_params("repaint", False, 100, over).num_steps == 50  # no step_size field
    for bad in (["step_size"], ["stepsize=4"], ["step_size=big"]):
        with pytest.raises(ValueError, match="--sampler-param"):
            M.parse_sampler_overrides(bad, ["mcg_ddim"])
    with pytest.raises(ValueError, match="none of the samplers"):
        M.parse_sampler_overrides(["step_size=4"], ["mean", "repaint"])
    # The defaults resolve to the params the cache key leaves out (cached completions stay
    # valid), except MCG+DDIM's reflectance_step and resampling, whose defaults differ from
    # them: those must not reuse them; nor may any other setting.
    changed = {"mcg_ddim": {"reflectance_step": 2.0, "jump_n_sample": 4}}
    for name in M.SAMPLERS:
        for quick in (False, True):
            resolved = dataclasses.asdict(M.sampler_params(name, quick, 100))
            unkeyed = _unkeyed_params(name, quick, 100)
            assert resolved == {**unkeyed, **changed.get(name, {})}, (name, quick)
            assert (resolved == unkeyed) == (name not in changed), (name, quick)
    assert dataclasses.asdict(params) != _unkeyed_params("mcg_ddim", False, 100)
    one = M.sampler_params("mcg_ddim", False, 100, {"reflectance_step": 1.0, "jump_n_sample": 1})
    assert dataclasses.asdict(one) == _unkeyed_params("mcg_ddim", False, 100)


@dataclass
class _Render:
    image: np.ndarray
    depth: np.ndarray
    covered: np.ndarray


@dataclass
class _Raster:
    position: np.ndarray
    normal: np.ndarray
    face_mask: np.ndarray


def test_unwrap_samples_a_plane_exactly_and_applies_its_tests() -> None:
    from datagen.camera import Camera

    size = 64
    cam = Camera.look_at((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), fov_x_deg=40, width=size, height=size)
    # The photo is linear in pixel coordinates, so bilinear sampling is exact.
    py, px = np.mgrid[0:size, 0:size] + 0.5
    image = np.stack([px / size, py / size, 0.5 + 0 * px], -1).astype(np.float32)
    depth = np.full((size, size), 1.0, np.float32)  # a plane z = 0 seen from z = 1
    covered = np.ones((size, size), bool)
    g = (np.arange(16) + 0.5) / 16 * 0.4 - 0.2
    xx, yy = np.meshgrid(g, -g)
    position = np.stack([xx, yy, 0 * xx], -1)
    normal = np.broadcast_to([0.0, 0.0, 1.0], position.shape).copy()
    face = np.ones((16, 16), bool)
    raster = _Raster(position, normal, face)
    radiance, observed = unwrap(_Render(image, depth, covered), cam, raster, 0.4, 0.004)
    pix = cam.project(position.reshape(-1, 3)).reshape(16, 16, 2)
    assert observed.all()
    assert np.allclose(radiance[..., 0], pix[..., 0] / size, atol=1e-5)
    assert np.allclose(radiance[..., 1], pix[..., 1] / size, atol=1e-5)
    # Something in front (the photo's depth 5 cm nearer) hides the texels; so does facing away.
    occluded = unwrap(_Render(image, depth - 0.05, covered), cam, raster, 0.4, 0.004)[1]
    assert not occluded.any()
    raster.normal = np.broadcast_to([0.0, 0.99, np.sqrt(1 - 0.99**2)], position.shape).copy()
    assert not unwrap(_Render(image, depth, covered), cam, raster, 0.4, 0.004)[1].any()


def test_mirror_fill_recovers_a_symmetric_texture() -> None:
    rng = np.random.default_rng(1)
    half = rng.random((8, 4, 3)).astype(np.float32)
    image = np.concatenate([half, half[:, ::-1]], 1)
    known = np.zeros((8, 8), bool)
    known[:, :4] = True
    face = np.ones((8, 8), bool)
    batch = M.Batch((image * known[..., None])[None], known[None], face[None])
    context = M.Context(np.zeros((8, 8, 10), np.float32), face)
    out = M.run_method("mirror", batch, context).maps[0][..., :3]
    assert np.allclose(out, image, atol=1e-6)


def test_mean_texture_is_scaled_to_the_observed_colour() -> None:
    mean = np.zeros((8, 8, 10), np.float32)
    mean[..., :3] = 0.4
    known = np.zeros((8, 8), bool)
    known[:, :3] = True
    partial = np.where(known[..., None], np.full((8, 8, 3), 0.2), 0.0).astype(np.float32)
    face = np.ones((8, 8), bool)
    batch = M.Batch(partial[None], known[None], face[None])
    out = M.run_method("mean", batch, M.Context(mean, face)).maps[0]
    assert np.allclose(out[..., :3], 0.2) and np.allclose(out[..., 3:], 0.0)


def _sh_scene(res: int):
    """Normals over a patch of sphere, a smooth SH shading of them and its coefficients."""
    from relightify.spherical_harmonics import sh_basis

    v, u = np.mgrid[0:res, 0:res] / res
    theta, phi = 0.3 + 1.2 * v, -1.2 + 2.4 * u
    normals = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta),
                        np.sin(theta) * np.cos(phi)], -1)  # fmt: skip
    coef = np.array([[0.9, 0.8, 0.7], [0.2, 0.1, 0.1], [0.3, 0.3, 0.2], [0.1, 0.0, -0.1],
                     [0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [-0.1, -0.1, 0.0], [0.0, 0.05, 0.0],
                     [0.02, 0.0, 0.0]])  # fmt: skip
    return normals, sh_basis(normals) @ coef


def test_delighting_recovers_a_lambertian_albedo_under_sh_light() -> None:
    from uvmaps.conventions import linear_to_srgb

    res = 16
    normals, shading = _sh_scene(res)
    albedo = np.array([0.5, 0.35, 0.3])
    partial = linear_to_srgb(albedo * shading)
    known = np.zeros((res, res), bool)
    known[:, : res // 2 + 2] = True
    face = np.ones((res, res), bool)
    mean_albedo = np.broadcast_to(linear_to_srgb(albedo), (res, res, 3)).astype(np.float32)
    out = M.delight(partial * known[..., None], known, normals, face, mean_albedo, face)
    assert np.allclose(out[known], linear_to_srgb(albedo), atol=2e-3)


def test_mean_sh_relights_the_mean_texture_to_the_view() -> None:
    """A view that is the mean texture (linear) under an SH shading: plain least squares
    (ridge 0) gives back every hidden texel, and with the default ridge the method beats the
    per-channel-scaled mean fill there; the observed texels are kept by the method."""
    from uvmaps.conventions import linear_to_srgb, srgb_to_linear

    res = 16
    normals, shading = _sh_scene(res)
    rng = np.random.default_rng(3)
    mean = np.zeros((res, res, 10), np.float32)
    mean[..., :3] = rng.uniform(0.3, 0.6, (res, res, 3))
    truth = linear_to_srgb(np.clip(srgb_to_linear(mean[..., :3]) * shading, 0, 1))
    known = np.zeros((res, res), bool)
    known[:, : res // 2 + 2] = True
    partial = (truth * known[..., None]).astype(np.float32)
    exact = M.mean_sh_texture(partial, known, normals, mean[..., :3], ridge=0.0)
    assert np.allclose(exact, truth, atol=1e-5)
    face = np.ones((res, res), bool)
    batch = M.Batch(partial[None], known[None], face[None], normals[None])
    context = M.Context(mean, face)
    out = M.run_method("mean_sh", batch, context).maps[0]
    hidden = ~known

    def err(x):
        return float(np.abs(x[..., :3][hidden] - truth[hidden]).mean())

    plain = M.run_method("mean", batch, context).maps[0]
    assert np.array_equal(out[known][:, :3], partial[known])
    assert err(out) < 0.6 * err(plain)  # the ridge shrinks bands 1-2 towards a flat light
    with pytest.raises(ValueError, match="needs the views' normals"):
        M.run_method("mean_sh", M.Batch(partial[None], known[None], face[None]), context)


def test_area_downsample_is_a_box_mean() -> None:
    x = np.arange(16.0).reshape(4, 4)
    assert np.array_equal(area_downsample(x, 2), [[2.5, 4.5], [10.5, 12.5]])


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory) -> Path:
    """8 subjects x 1 map at the model's 64 px, half for training, 2 test subjects."""
    out = tmp_path_factory.mktemp("eval") / "ds"
    subprocess.run(
        [sys.executable, "-m", "datagen.render_uv", "--envmaps", str(ROOT / "envmaps"),
         "--out", str(out), "--num-subjects", "8", "--per-subject", "1", "--res", "64",
         "--spp", "2", "--max-depth", "2", "--split", "0.5", "0.25", "0.25",
         "--generated-envmaps", "0"],
        check=True, capture_output=True, cwd=ROOT,
    )  # fmt: skip
    return out


def _run(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args, "--no-progress"],
                          capture_output=True, text=True, cwd=ROOT)  # fmt: skip


def test_table_commands_quick_end_to_end(tiny_dataset: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    common = ["--data", str(tiny_dataset), "--cache", str(cache), "--quick"]
    mp = _run("evaluation.multipie_table", *common, "--out", str(tmp_path / "mp"))
    assert mp.returncode == 0, mp.stderr
    for name in ("metrics.csv", "table.md", "table.csv", "table.tex", "psnr_by_yaw.png",
                 "examples.png"):  # fmt: skip
        assert (tmp_path / "mp" / name).is_file(), name
    rows = list(csv.DictReader(open(tmp_path / "mp" / "metrics.csv")))
    methods = {r["method"] for r in rows}
    assert methods == set(M.CLASSICAL + M.SAMPLERS)
    assert len(rows) == 2 * 3 * len(methods)  # samples x yaws x methods
    calls = {r["method"]: float(r["model_calls"]) for r in rows}
    assert calls["mcg_ddim"] == 10 and calls["score_sde"] == 20 and calls["mean"] == 0
    for r in rows:  # observed texels are pasted back: they score the unwrap's ceiling
        assert 0.0 < float(r["observed_share"]) < 1.0
        assert float(r["psnr"]) > 5.0
    md = (tmp_path / "mp" / "table.md").read_text()
    assert "Published figures on other data" in md and "| ±60° |" in md
    assert "(face region, 2 test samples)" in md
    # The reflectance command reuses the cached inputs and sampler completions.
    stamp = {p: p.stat().st_mtime_ns for p in cache.rglob("*.npz")}
    rf = _run("evaluation.reflectance_psnr", *common, "--out", str(tmp_path / "rf"))
    assert rf.returncode == 0, rf.stderr
    assert all(p.stat().st_mtime_ns == t for p, t in stamp.items())
    text = (tmp_path / "rf" / "table.md").read_text()
    assert "train mean maps" in text and "delighting + flat normal" in text
    assert "Run time per completion" in text
    assert (tmp_path / "rf" / "psnr_by_yaw.png").is_file()
    # --from-metrics rebuilds the same tables from metrics.csv alone.
    (tmp_path / "mp" / "table.md").unlink()
    again = _run("evaluation.multipie_table", "--from-metrics", "--out", str(tmp_path / "mp"))
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "mp" / "table.md").read_text() == md
    # ... and names the split the run that computed them used, not the command line's.
    again = _run("evaluation.multipie_table", "--from-metrics", "--split", "val", "--out",
                 str(tmp_path / "mp"))  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "mp" / "table.md").read_text() == md
    # The ablation: the classical completions from the cache, the sampler's draws once.
    ab = _run("evaluation.ablation", *common, "--draws", "2", "--out", str(tmp_path / "ab"))
    assert ab.returncode == 0, ab.stderr
    rows = list(csv.DictReader(open(tmp_path / "ab" / "metrics.csv")))
    assert {r["method"] for r in rows} == {
        *M.CLASSICAL,
        "train mean maps",
        "one draw, plain paste",
        "one draw, seamless paste",
        "mean of 2, plain paste",
        "mean of 2, seamless paste",
    }
    assert len(rows) == 2 * 3 * (len(M.CLASSICAL) + 5)  # 2 samples x 3 yaws x the methods
    assert "vs best classical" in (tmp_path / "ab" / "table.md").read_text()


def test_table_command_errors_are_one_line(tmp_path: Path) -> None:
    result = _run("evaluation.multipie_table", "--data", str(tmp_path / "none"), "--out",
                  str(tmp_path / "o"))  # fmt: skip
    assert result.returncode == 2
    assert "manifest.json" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "o").exists()


def _write_uvdb(root: Path, names: list[str], res: int = 64) -> None:
    from uvmaps.image_io import write_png

    rng = np.random.default_rng(2)
    v, u = np.mgrid[0:res, 0:res] / res
    for name in names:
        colour = rng.uniform(0.3, 0.7, 3)
        texture = np.clip(colour + 0.1 * np.sin(6 * u)[..., None] * (v[..., None] + 0.5), 0, 1)
        write_png(root / name / "texture.png", texture)
        for yaw, side in ((0, None), (-30, 0.6)):
            known = np.ones((res, res), bool) if side is None else u < side
            if side is None:
                known[:, : res // 4] = False
            write_png(root / name / f"yaw_{yaw}.png", texture * known[..., None])
            write_png(root / name / f"yaw_{yaw}_known_mask.png", known.astype(np.float32))


def test_uvdb_folder_and_paper_split(tmp_path: Path, monkeypatch) -> None:
    from evaluation import uvdb

    _write_uvdb(tmp_path / "uvdb", ["id_a", "id_b", "id_c"])
    layout = np.ones((64, 64), bool)
    inputs = uvdb.load_uvdb(tmp_path / "uvdb", 64, layout)
    assert [i.sample_id for i in inputs] == ["id_a", "id_b", "id_c"]
    assert sorted(inputs[0].partial) == [-30, 0] and not inputs[0].has_reflectance
    k = inputs[0].known[0]
    assert np.allclose(inputs[0].partial[0][k], inputs[0].fused_texture[k], atol=1 / 255)
    monkeypatch.setattr(uvdb, "PAPER_TEST_IDENTITIES", 2)
    assert [i.sample_id for i in uvdb.load_uvdb(tmp_path / "uvdb", 64, layout, True)] == [
        "id_b", "id_c"
    ]  # fmt: skip
    (tmp_path / "uvdb" / "id_c" / "yaw_0_known_mask.png").unlink()
    with pytest.raises(ValueError, match=r"yaw_0_known_mask\.png"):
        uvdb.load_uvdb(tmp_path / "uvdb", 64, layout)


def test_multipie_table_on_a_uvdb_folder(tiny_dataset: Path, tmp_path: Path) -> None:
    _write_uvdb(tmp_path / "uvdb", ["id_a", "id_b"])
    result = _run("evaluation.multipie_table", "--data", str(tiny_dataset), "--uvdb",
                  str(tmp_path / "uvdb"), "--methods", "mean", "mirror", "biharmonic",
                  "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "mp"))  # fmt: skip
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader(open(tmp_path / "mp" / "metrics.csv")))
    assert len(rows) == 2 * 2 * 3 and {r["yaw"] for r in rows} == {"0", "-30"}
    assert all(r["psnr_diffuse_albedo"] == "nan" for r in rows)
    # Observed texels are exact copies of the truth here: the ceiling is the PNG's 8 bits.
    assert all(float(r["psnr_observed"]) > 45 for r in rows)
    md = (tmp_path / "mp" / "table.md").read_text()
    assert "| ±30° |" in md and "(face region, 2 UVDB faces)" in md


def test_tables_name_the_split_they_score(tmp_path: Path) -> None:
    from evaluation.multipie_table import make_tables
    from evaluation.runner import EvalConfig, samples_noun

    assert samples_noun(EvalConfig(split="val"), tmp_path) == "val samples"
    assert samples_noun(EvalConfig(uvdb=tmp_path), tmp_path) == "UVDB faces"
    rows = [{"sample": s, "method": "mean", "yaw": 0, "family": "studio", "psnr": 20.0}
            for s in ("a", "b", "c")]  # fmt: skip
    titles = [t.title for t in make_tables(rows, noun=samples_noun(EvalConfig(split="val"),
                                                                  tmp_path))]  # fmt: skip
    assert "Texture completion against the multi-view truth (face region, 3 val samples)" in titles


def test_choose_samples_skips_excluded_subjects_and_alternates_maps() -> None:
    from evaluation.protocol import choose_samples

    samples = [{"id": f"s{i}_{k}", "subject": f"s{i}", "split": "test", "envmap": f"m{k}"}
               for i in range(5) for k in range(2)]  # fmt: skip
    manifest = {"samples": [*samples, {"id": "t0_0", "subject": "t0", "split": "train",
                                       "envmap": "m0"}]}  # fmt: skip
    chosen = choose_samples(manifest, "test", 3, exclude={"s1"})
    assert [r["subject"] for r in chosen] == ["s0", "s2", "s3"]
    assert [r["envmap"] for r in chosen] == ["m0", "m1", "m0"]


def test_config_with_paths_in_tuples_is_recorded_as_json() -> None:
    import json
    from dataclasses import asdict

    from evaluation.runner import EvalConfig
    from uvmaps.cli import jsonable

    cfg = EvalConfig(exclude_train_of=(Path("data/default"),))
    record = json.loads(json.dumps(jsonable(asdict(cfg))))
    assert record["exclude_train_of"] == ["data/default"] and record["data"] == "data/compact"


def test_pick_samples_keeps_the_order_and_names_bad_ids() -> None:
    from evaluation.protocol import ProtocolError, pick_samples

    manifest = {"samples": [{"id": "a", "split": "test"}, {"id": "b", "split": "test"},
                            {"id": "c", "split": "train"}]}  # fmt: skip
    assert [r["id"] for r in pick_samples(manifest, "test", ["b", "a"])] == ["b", "a"]
    with pytest.raises(ProtocolError, match="'z'"):
        pick_samples(manifest, "test", ["z"])
    with pytest.raises(ProtocolError, match="c is in the train split"):
        pick_samples(manifest, "test", ["c"])


def _tiny_batch(res: int, n: int = 2) -> M.Batch:
    g = np.random.default_rng(0)
    partial = g.uniform(0.2, 0.8, (n, res, res, 3)).astype(np.float32)
    known = np.zeros((n, res, res), bool)
    known[:, :, : res // 2] = True
    partial[~known] = 0.0
    return M.Batch(partial, known, np.ones((n, res, res), bool))


def test_sampler_posterior_mean_is_the_mean_of_the_draws() -> None:
    """Context.posterior_samples: the scored maps are the per-texel mean of the draws that
    relightify.complete returns for the same inputs and seed."""
    import torch

    from relightify.complete import complete
    from relightify.model import LatentModel
    from uvmaps.conventions import to_network

    torch.set_num_threads(1)
    model = LatentModel.random("tiny", seed=0)
    res = model.res
    batch = _tiny_batch(res)
    layout = np.ones((res, res), bool)
    ctx = M.Context(np.zeros((res, res, 10), np.float32), layout, model, quick=True,
                    posterior_samples=3)  # fmt: skip
    got = M.run_method("mcg_ddim", batch, ctx, seed=4).maps
    maps = torch.zeros(2, 10, res, res)
    maps[:, :3] = to_network(torch.from_numpy(batch.partial).permute(0, 3, 1, 2))
    known = torch.from_numpy(batch.known.astype(np.float32))[:, None]
    ref = complete(model, maps, {"texture": known}, layout_mask=torch.ones(1, 1, res, res),
                   algorithm="mcg_ddim", params=M.sampler_params("mcg_ddim", True), samples=3,
                   seed=4)  # fmt: skip
    draws = ref.unit_maps().permute(0, 2, 3, 1).numpy().reshape(2, 3, res, res, 10)
    assert got.shape == (2, res, res, 10)
    np.testing.assert_allclose(got, draws.mean(1), atol=1e-6)
    assert not np.allclose(draws[:, 0], draws[:, 1])  # the draws differ: a mean, not a copy


def test_ablation_variants_from_the_same_draws() -> None:
    from evaluation.ablation import VARIANTS, variant_maps

    res, k = 8, 3
    batch = _tiny_batch(res)
    g = np.random.default_rng(1)
    draws = g.uniform(0.0, 1.0, (2, k, res, res, 10)).astype(np.float32)
    layout = np.ones((res, res), bool)
    out = {v: variant_maps(draws, batch.partial, batch.known, layout, v) for v in VARIANTS}
    known = batch.known[..., None]
    for v, maps in out.items():  # every variant keeps the observed texels
        np.testing.assert_allclose(maps[..., :3][np.broadcast_to(known, maps[..., :3].shape)],
                                   batch.partial[np.broadcast_to(known, batch.partial.shape)],
                                   atol=1e-6, err_msg=v)  # fmt: skip
    plain_one = np.where(known, batch.partial, draws[:, 0, ..., :3])
    np.testing.assert_allclose(out["one draw, plain paste"][..., :3], plain_one, atol=1e-6)
    plain_mean = np.where(known, batch.partial, draws.mean(1)[..., :3])
    np.testing.assert_allclose(out["mean of K, plain paste"][..., :3], plain_mean, atol=1e-6)
    # Reflectance is not observed: the mean of K draws, untouched by either paste.
    np.testing.assert_allclose(out["mean of K, seamless paste"][..., 3:], draws.mean(1)[..., 3:],
                               atol=1e-6)  # fmt: skip
    assert not np.allclose(out["one draw, seamless paste"], out["one draw, plain paste"])


def test_cached_completions_are_reused_only_with_their_seed(tmp_path: Path) -> None:
    from evaluation.runner import read_cached, write_cached

    maps = np.arange(12, dtype=np.float32).reshape(3, 4)
    path = tmp_path / "face_0001_00.npz"
    assert read_cached(path, 7) is None
    write_cached(path, {"maps": maps, "calls": 10}, seed=7)
    again = read_cached(path, 7)
    assert set(again) == {"maps", "calls"} and np.array_equal(again["maps"], maps)
    assert read_cached(path, 8) is None  # the sample sat elsewhere in another run's --ids
    np.savez_compressed(path, maps=maps)  # a file without a recorded seed
    assert np.array_equal(read_cached(path, 8)["maps"], maps)


def test_config_of_run_rebuilds_the_run_config_from_its_json(tmp_path: Path) -> None:
    from evaluation.reflectance_psnr import ReflectanceConfig
    from evaluation.runner import EvalConfig, config_of_run
    from uvmaps.cli import write_config

    cfg = ReflectanceConfig(
        data=tmp_path / "data", ids=("face_0001_00", "face_0002_01"), methods=("mean", "mcg_ddim"),
        yaws=(0, 30), seed=3, sampler_param=("mcg_ddim.jump_n_sample=2",), uvdb=tmp_path / "u",
        exclude_train_of=(tmp_path / "old",), out=tmp_path / "run", yaw=30,
    )  # fmt: skip
    write_config(tmp_path / "config.json", cfg)
    rebuilt = config_of_run(tmp_path)
    fields = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(EvalConfig)}
    assert type(rebuilt) is EvalConfig
    assert rebuilt == EvalConfig(**{**fields, "out": Path("/nonexistent"), "progress": False})


def test_the_named_lights_of_a_dataset_are_scored_as_rows_of_their_own(tmp_path: Path) -> None:
    """On a dataset with a test_named split the table commands score its samples too: rows of
    each method named with NAMED_SUFFIX, on the named split's own sample ids (the same test
    subjects), and a table row each; --no-named-lights scores the test split alone."""
    from datagen.dataset.plan import NAMED_TEST
    from evaluation.runner import NAMED_SPLIT, NAMED_SUFFIX

    assert NAMED_SPLIT == NAMED_TEST
    data = tmp_path / "ds"
    subprocess.run(
        [sys.executable, "-m", "datagen.render_uv", "--envmaps", str(ROOT / "envmaps"),
         "--out", str(data), "--num-subjects", "8", "--per-subject", "1", "--res", "64",
         "--spp", "2", "--max-depth", "2", "--split", "0.5", "0.25", "0.25",
         "--generated-envmaps", "12", "--generated-envmap-res", "32",
         "--per-subject-named", "1"],
        check=True, capture_output=True, cwd=ROOT,
    )  # fmt: skip
    manifest = json.loads((data / "manifest.json").read_text())
    named_ids = {r["id"] for r in manifest["samples"] if r["split"] == NAMED_TEST}
    common = ["--data", str(data), "--cache", str(tmp_path / "cache"), "--quick",
              "--methods", "mean", "mirror"]  # fmt: skip
    rf = _run("evaluation.reflectance_psnr", *common, "--out", str(tmp_path / "rf"))
    assert rf.returncode == 0, rf.stderr
    rows = list(csv.DictReader(open(tmp_path / "rf" / "metrics.csv")))
    named = [r for r in rows if r["method"].endswith(NAMED_SUFFIX)]
    assert {r["sample"] for r in named} == named_ids
    assert {r["method"] for r in named} == {
        m + NAMED_SUFFIX for m in ("mean", "mirror", "train mean maps", "delighting + flat normal")
    }
    assert not {r["sample"] for r in rows if r not in named} & named_ids
    assert f"| train mean maps{NAMED_SUFFIX} |" in (tmp_path / "rf" / "table.md").read_text()
    alone = _run("evaluation.reflectance_psnr", *common, "--no-named-lights",
                 "--out", str(tmp_path / "alone"))  # fmt: skip
    assert alone.returncode == 0, alone.stderr
    rows = list(csv.DictReader(open(tmp_path / "alone" / "metrics.csv")))
    assert not any(r["method"].endswith(NAMED_SUFFIX) for r in rows)
