"""Bad input and corrupt data in the dataset command, the preview and environment maps.

Every probe runs the real command in a subprocess: a refused run exits non-zero with one line on
stderr naming the culprit, no traceback, and leaves nothing behind; corrupt finished samples are
rendered again and the dataset ends byte-identical to a clean run.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from datagen.mesh import load_mesh, uv_sphere
from envmaps.io import EnvmapError, list_envmaps, read_envmap, validate_envmap
from uvmaps.image_io import write_exr

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--num-subjects", "5", "--per-subject", "2", "--res", "16", "--spp", "2",
        "--max-depth", "2", "--generated-envmaps", "0"]  # fmt: skip


@pytest.fixture(scope="module")
def envdir(tmp_path_factory) -> Path:
    """Six shipped maps downsampled to 16 x 32 (train 4, val 1, test 1 under the 0.8/0.1/0.1
    split)."""
    folder = tmp_path_factory.mktemp("envmaps")
    for path in list_envmaps(ROOT / "envmaps")[::4][:6]:
        env = read_envmap(path)
        write_exr(folder / path.name, env.reshape(16, 8, 32, 8, 3).mean((1, 3)))
    return folder


def _run(module: str, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)  # fmt: skip


def _refused(proc: subprocess.CompletedProcess, module: str, culprit: str) -> None:
    assert proc.returncode not in (0, None), proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if f"{module}: error:" in line]
    assert len(errors) == 1, proc.stderr
    assert culprit in errors[0], proc.stderr


def _left_over(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if ".tmp" in p.name]


def _sample_files(out: Path) -> dict[str, bytes]:
    return {
        str(f.relative_to(out)): f.read_bytes()
        for f in sorted((out / "samples").rglob("*"))
        if f.is_file()
    }


def _manifest(out: Path) -> dict:
    m = json.loads((out / "manifest.json").read_text())
    m.pop("code_version")
    return m


# ------------------------------------------------------------------ 1. OBJ with unused vertices


def _sphere_obj_with_unused_vertices(path: Path) -> int:
    """A UV sphere whose pole rows leave vertices unused, plus one loose vertex; returns the
    number of vertices the faces use."""
    sphere = uv_sphere(radius=0.1, rows=8, cols=16)
    used = np.unique(sphere.faces)
    assert len(used) < len(sphere.vertices)  # the pole rows leave some unused
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in sphere.vertices]
    lines.append("v 5 5 5")  # a loose vertex
    lines += [f"vt {u:.9g} {v:.9g}" for u, v in sphere.uv]
    lines.append("vt 0 0")
    lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in sphere.faces]
    path.write_text("\n".join(lines) + "\n")
    return len(used)


def test_obj_with_unused_vertices_keeps_its_uvs(tmp_path: Path) -> None:
    path = tmp_path / "sphere.obj"
    n_used = _sphere_obj_with_unused_vertices(path)
    mesh = load_mesh(path)
    assert mesh.uv is not None and len(mesh.vertices) == n_used
    sphere = uv_sphere(radius=0.1, rows=8, cols=16)
    used = np.unique(sphere.faces)
    assert np.allclose(mesh.vertices, sphere.vertices[used], atol=1e-7)
    assert np.allclose(mesh.uv, sphere.uv[used], atol=1e-7)
    assert np.allclose(mesh.vertices[mesh.faces], sphere.vertices[sphere.faces], atol=1e-7)


def test_obj_quads_seams_and_bad_indices(tmp_path: Path) -> None:
    quad = tmp_path / "quad.obj"
    quad.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                    "vt 0.5 0.5\nf 1/1 2/2 3/3 4/4\nf 1/5 3/3 4/4\n")  # fmt: skip
    mesh = load_mesh(quad)
    assert mesh.faces.shape == (3, 3) and len(mesh.vertices) == 5  # vertex 1 split at a seam
    assert {tuple(p) for p in mesh.uv.tolist()} == {(0, 0), (1, 0), (1, 1), (0, 1), (0.5, 0.5)}
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 9/1\n")
    from datagen.mesh import MeshError

    with pytest.raises(MeshError, match=r"bad\.obj:5: vertex index 9"):
        load_mesh(bad)


def test_subject_with_unused_vertices_renders(envdir: Path, tmp_path: Path) -> None:
    from datagen.subjects import Subject, write_subject

    res = 16
    subject = Subject(
        "ball", uv_sphere(radius=0.1, rows=8, cols=16),
        np.full((res, res, 3), 0.5, np.float32), np.full((res, res, 1), 0.3, np.float32),
        np.tile(np.array([0, 0, 1], np.float32), (res, res, 1)),
    )  # fmt: skip
    folder = write_subject(tmp_path / "subjects" / "ball", subject)
    _sphere_obj_with_unused_vertices(folder / "mesh.obj")
    out = tmp_path / "ds"
    proc = _run("datagen.render_uv", "--envmaps", envdir, "--out", out, "--subjects",
                tmp_path / "subjects", *TINY, "--per-subject", "1")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (out / "manifest.json").is_file()


# ------------------------------------------------------------------ 2. corrupt finished samples


@pytest.fixture(scope="module")
def clean(tmp_path_factory, envdir: Path) -> Path:
    out = tmp_path_factory.mktemp("clean") / "ds"
    proc = _run("datagen.render_uv", "--envmaps", envdir, "--out", out, *TINY)
    assert proc.returncode == 0, proc.stderr
    return out


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_corrupt_samples_are_rendered_again(clean: Path, envdir: Path, tmp_path: Path) -> None:
    out = _copy(clean, tmp_path / "ds")
    train = json.loads((out / "manifest.json").read_text())["packed"]["splits"]["train"]["ids"]
    truncated, nan, negative = train[:3]
    tex = out / "samples" / truncated / "texture.exr"
    tex.write_bytes(tex.read_bytes()[: tex.stat().st_size // 2])
    image = np.zeros((16, 16, 3), np.float32)
    image[3, 4] = np.nan
    write_exr(out / "samples" / nan / "texture.exr", image)
    write_exr(out / "samples" / negative / "texture.exr", np.full((16, 16, 3), -0.5, "f4"))
    proc = _run("datagen.render_uv", "--envmaps", envdir, "--out", out, *TINY)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    for sample_id in (truncated, nan, negative):
        named = [line for line in proc.stderr.splitlines() if sample_id in line]
        assert len(named) == 1 and "texture.exr" in named[0], proc.stderr
    assert "3 samples rendered" in proc.stdout
    assert _sample_files(out) == _sample_files(clean)
    for name in ("train.npy", "train_face_mask.npy", "val.npy", "test.npy"):
        assert (out / "packed" / name).read_bytes() == (clean / "packed" / name).read_bytes()
    assert _manifest(out) == _manifest(clean)
    assert not _left_over(out)


def test_corrupt_albedo_normals_and_record(clean: Path, envdir: Path, tmp_path: Path) -> None:
    out = _copy(clean, tmp_path / "ds")
    ids = sorted(p.name for p in (out / "samples").iterdir())
    write_exr(out / "samples" / ids[0] / "diffuse_albedo.exr", np.full((16, 16, 3), 1.5, "f4"))
    write_exr(out / "samples" / ids[1] / "normals.exr", np.full((16, 16, 3), 0.2, "f4"))
    write_exr(out / "samples" / ids[2] / "specular_albedo.exr", np.zeros((8, 8, 1), "f4"))
    (out / "samples" / ids[3] / "record.json").write_text('{"id": ')
    proc = _run("datagen.render_uv", "--envmaps", envdir, "--out", out, *TINY)
    assert proc.returncode == 0, proc.stderr
    for sample_id in ids[:4]:
        assert sample_id in proc.stderr, proc.stderr
    assert _sample_files(out) == _sample_files(clean)
    assert _manifest(out) == _manifest(clean)


@pytest.mark.parametrize("name", ["config.json", "manifest.json"])
@pytest.mark.parametrize("content", ['{"res": 16', "[1, 2]"])
def test_damaged_config_or_manifest(name, content, clean: Path, envdir: Path, tmp_path) -> None:
    out = _copy(clean, tmp_path / "ds")
    (out / name).write_text(content)
    before = _sample_files(out)
    proc = _run("datagen.render_uv", "--envmaps", envdir, "--out", out, *TINY)
    _refused(proc, "datagen.render_uv", str(out / name))
    assert _sample_files(out) == before and (out / name).read_text() == content


# ------------------------------------------------------------------ 3. options refused up front


def _refused_up_front(envdir: Path, tmp_path: Path, culprit: str, *args, out=None) -> None:
    out = tmp_path / "ds" if out is None else out
    existed = out.exists()
    proc = _run("datagen.render_uv", "--envmaps", envdir, "--out", out, *TINY, *args,
                timeout=120)  # fmt: skip
    _refused(proc, "datagen.render_uv", culprit)
    if not existed:
        assert not out.exists()
    assert not _left_over(tmp_path)


def test_out_is_a_file(envdir: Path, tmp_path: Path) -> None:
    out = tmp_path / "taken"
    out.write_text("not a folder")
    _refused_up_front(envdir, tmp_path, "--out", out=out)
    assert out.read_text() == "not a folder"


def test_out_inside_a_file(envdir: Path, tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    _refused_up_front(envdir, tmp_path, "is not a folder", out=tmp_path / "file" / "sub" / "ds")


@pytest.mark.skipif(not hasattr(__import__("os"), "geteuid") or __import__("os").geteuid() == 0,
                    reason="root may write anywhere")  # fmt: skip
def test_out_in_a_read_only_folder(envdir: Path, tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    try:
        _refused_up_front(envdir, tmp_path, "cannot write", out=locked / "ds")
    finally:
        locked.chmod(0o700)


def test_unknown_variant(envdir: Path, tmp_path: Path) -> None:
    _refused_up_front(envdir, tmp_path, "nonsense_rgb", "--variant", "nonsense_rgb")


def test_zero_workers(envdir: Path, tmp_path: Path) -> None:
    _refused_up_front(envdir, tmp_path, "--workers", "--workers", "0")


def test_envmap_under_two_texels(tmp_path: Path) -> None:
    with pytest.raises(EnvmapError, match="at least 2 texels"):
        validate_envmap(np.ones((1, 2, 3), np.float32), source="tiny")
    maps = tmp_path / "maps"
    maps.mkdir()
    write_exr(maps / "tiny.exr", np.ones((1, 2, 3), np.float32))
    _refused_up_front(maps, tmp_path, "tiny.exr")


# ------------------------------------------------------------------ 4. degenerate input


def test_black_envmap(envdir: Path, tmp_path: Path) -> None:
    maps = _copy(envdir, tmp_path / "maps")
    write_exr(maps / "zz_black.exr", np.zeros((16, 32, 3), np.float32))
    _refused_up_front(maps, tmp_path, "zz_black.exr")


@pytest.mark.parametrize("distance", ["0", "0.03", "-1", "nan"])
def test_camera_inside_the_head(distance: str, envdir: Path, tmp_path: Path) -> None:
    _refused_up_front(envdir, tmp_path, "--camera-distance", "--view", "camera",
                      "--camera-distance", distance)  # fmt: skip


def test_per_subject_above_training_maps_warns(envdir: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    proc = _run("datagen.render_uv", "--envmaps", envdir, "--out", out, *TINY,
                "--per-subject", "5", "--num-subjects", "3")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "5" in warnings[0] and "4 training" in warnings[0]


def test_valid_run_has_no_warning(clean: Path, envdir: Path) -> None:
    proc = _run("datagen.render_uv", "--envmaps", envdir, "--out", clean, *TINY)
    assert proc.returncode == 0 and "warning" not in proc.stderr, proc.stderr
    assert "0 samples rendered, 10 already there" in proc.stdout


# ------------------------------------------------------------------ 3. the preview command


@pytest.mark.parametrize(
    ("problem", "culprit"),
    [("json", "manifest.json"), ("object", "manifest.json"), ("n", "--n"), ("out", "--out")],
)
def test_preview_refuses(problem: str, culprit: str, clean: Path, tmp_path: Path) -> None:
    dataset = clean
    args: list = []
    if problem in ("json", "object"):
        dataset = tmp_path / "ds"
        dataset.mkdir()
        (dataset / "manifest.json").write_text('{"samples": [' if problem == "json" else "[]")
    elif problem == "n":
        args = ["--n", "0"]
    else:
        (tmp_path / "folder").mkdir()
        args = ["--out", tmp_path / "folder"]
    before = sorted(p.name for p in dataset.iterdir())
    proc = _run("datagen.preview", dataset, *args, timeout=120)
    _refused(proc, "datagen.preview", culprit)
    assert sorted(p.name for p in dataset.iterdir()) == before
    assert not (tmp_path / "folder").exists() or not any((tmp_path / "folder").iterdir())
