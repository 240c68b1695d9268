"""Subject folders: round trips in EXR and PNG, listing, and one error per kind of bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from datagen.mesh import MeshData
from datagen.subjects import (
    Subject,
    SubjectError,
    list_subjects,
    load_subject,
    write_subject,
)
from uvmaps.image_io import write_exr, write_png

SIZE = 16


def _grid_mesh(n: int = 3) -> MeshData:
    """A unit square facing +Z, (n+1)^2 vertices, UVs = (x, y)."""
    g = np.linspace(0.0, 1.0, n + 1)
    x, y = np.meshgrid(g, g)
    verts = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], -1) * 0.1
    uv = np.stack([x.ravel(), y.ravel()], -1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return MeshData(verts, faces, uv, name="grid")


def _subject(seed: int = 0, mask: bool = True) -> Subject:
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(SIZE, SIZE, 3)) * 0.3
    n[..., 2] = 1.0
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    face = np.zeros((SIZE, SIZE), bool)
    face[3:12, 4:13] = True
    return Subject(
        name="s",
        mesh=_grid_mesh(),
        diffuse_albedo=rng.uniform(0.02, 0.9, (SIZE, SIZE, 3)).astype(np.float32),
        specular_albedo=rng.uniform(0.0, 0.5, (SIZE, SIZE, 1)).astype(np.float32),
        normals=n.astype(np.float32),
        face_mask=face if mask else None,
    )


def _assert_same(a: Subject, b: Subject, atol: dict[str, float]) -> None:
    for name in ("diffuse_albedo", "specular_albedo", "normals"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and y.dtype == np.float32, name
        assert np.abs(x - y).max() <= atol[name], (name, np.abs(x - y).max())
    assert np.allclose(a.mesh.vertices, b.mesh.vertices, atol=1e-7)
    assert np.allclose(a.mesh.uv, b.mesh.uv, atol=1e-7)
    assert np.array_equal(a.mesh.faces, b.mesh.faces)
    if a.face_mask is None:
        assert b.face_mask is None
    else:
        assert np.array_equal(a.face_mask, b.face_mask)


def test_exr_round_trip_is_exact(tmp_path: Path) -> None:
    subject = _subject()
    write_subject(tmp_path / "alice", subject)
    loaded = load_subject(tmp_path / "alice")
    assert loaded.name == "alice"
    _assert_same(subject, loaded, {"diffuse_albedo": 0, "specular_albedo": 0, "normals": 1e-6})


@pytest.mark.parametrize(
    ("bits", "tol"),
    [(16, {"diffuse_albedo": 1e-4, "specular_albedo": 1e-4, "normals": 1e-4}),
     (8, {"diffuse_albedo": 1e-2, "specular_albedo": 2.5e-3, "normals": 1e-2})],
)  # fmt: skip
def test_png_round_trip_within_quantisation(tmp_path: Path, bits: int, tol: dict) -> None:
    subject = _subject(1, mask=False)
    write_subject(tmp_path / "bob", subject, fmt="png", png_bits=bits)
    assert (tmp_path / "bob" / "diffuse_albedo.png").is_file()
    _assert_same(subject, load_subject(tmp_path / "bob"), tol)


def test_rewriting_in_another_format_leaves_one_file_per_map(tmp_path: Path) -> None:
    folder = tmp_path / "carol"
    write_subject(folder, _subject(2), fmt="png")
    write_subject(folder, _subject(2, mask=False), fmt="exr")
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["diffuse_albedo.exr", "mesh.obj", "normals.exr", "specular_albedo.exr"]
    assert load_subject(folder).face_mask is None


def test_png_diffuse_is_srgb_decoded_and_rgb_specular_averaged(tmp_path: Path) -> None:
    folder = tmp_path / "dave"
    write_subject(folder, _subject(3, mask=False))
    (folder / "diffuse_albedo.exr").unlink()
    (folder / "specular_albedo.exr").unlink()
    write_png(folder / "diffuse_albedo.png", np.full((SIZE, SIZE, 3), 0.5))  # sRGB 0.5
    spec = np.zeros((SIZE, SIZE, 3))
    spec[..., 0] = 0.3
    write_exr(folder / "specular_albedo.exr", spec)
    s = load_subject(folder)
    assert np.allclose(s.diffuse_albedo, ((128 / 255 + 0.055) / 1.055) ** 2.4, atol=1e-6)
    assert np.allclose(s.specular_albedo, 0.1, atol=1e-6)


def test_list_subjects(tmp_path: Path) -> None:
    write_subject(tmp_path / "b", _subject(4))
    write_subject(tmp_path / "a", _subject(5))
    (tmp_path / "notes").mkdir()
    (tmp_path / "readme.txt").write_text("not a subject")
    assert list_subjects(tmp_path) == [tmp_path / "a", tmp_path / "b"]
    with pytest.raises(SubjectError, match="nowhere"):
        list_subjects(tmp_path / "nowhere")


# --- bad inputs: each names the file ---------------------------------------------------------


@pytest.fixture
def good(tmp_path: Path) -> Path:
    folder = tmp_path / "eve"
    write_subject(folder, _subject(6))
    return folder


def _fails(folder: Path, *fragments: str) -> None:
    with pytest.raises(SubjectError) as err:
        load_subject(folder)
    message = str(err.value)
    for fragment in fragments:
        assert fragment in message, message


def test_missing_map(good: Path) -> None:
    (good / "specular_albedo.exr").unlink()
    _fails(good, "specular_albedo", "missing")


def test_missing_mesh(good: Path) -> None:
    (good / "mesh.obj").unlink()
    _fails(good, "mesh.obj", "missing")


def test_mesh_without_uvs(good: Path) -> None:
    lines = (good / "mesh.obj").read_text().splitlines()
    kept = [ln for ln in lines if not ln.startswith(("vt", "vn", "f"))]
    faces = [ln.replace("/", " ").split()[0::3] for ln in lines if ln.startswith("f")]
    faces = [" ".join(f) for f in faces]  # "f a/a/a b/b/b c/c/c" -> "f a b c"
    (good / "mesh.obj").write_text("\n".join(kept + faces) + "\n")
    _fails(good, "mesh.obj", "UV")


def test_mismatched_map_sizes(good: Path) -> None:
    write_exr(good / "normals.exr", np.tile([0.0, 0.0, 1.0], (8, 8, 1)))
    _fails(good, "normals.exr", "8x8", f"{SIZE}x{SIZE}")


def test_non_square_map(good: Path) -> None:
    write_exr(good / "diffuse_albedo.exr", np.full((SIZE, 12, 3), 0.5))
    _fails(good, "diffuse_albedo.exr", "square")


def test_wrong_channel_count(good: Path) -> None:
    write_exr(good / "diffuse_albedo.exr", np.full((SIZE, SIZE), 0.5))  # one channel
    _fails(good, "diffuse_albedo.exr", "channels")


def test_nan_in_a_map(good: Path) -> None:
    data = np.full((SIZE, SIZE, 3), 0.5)
    data[2, 3, 1] = np.nan
    write_exr(good / "diffuse_albedo.exr", data)
    _fails(good, "diffuse_albedo.exr", "NaN")


def test_values_out_of_range(good: Path) -> None:
    write_exr(good / "specular_albedo.exr", np.full((SIZE, SIZE), 1.5))
    _fails(good, "specular_albedo.exr", "[0.0, 1.0]")


def test_zero_length_normals(good: Path) -> None:
    n = np.tile([0.0, 0.0, 1.0], (SIZE, SIZE, 1))
    n[5, 7] = 0.0
    write_exr(good / "normals.exr", n)
    _fails(good, "normals.exr", "zero-length", "row 5, column 7")
    (good / "normals.exr").unlink()
    write_png(good / "normals.png", np.full((SIZE, SIZE, 3), 0.5))  # mid-grey: no direction
    _fails(good, "normals.png", "zero-length")


def test_object_space_normals_are_refused(good: Path) -> None:
    write_exr(good / "normals.exr", np.tile([0.0, 0.0, -1.0], (SIZE, SIZE, 1)))
    _fails(good, "normals.exr", "tangent-space")


def test_two_files_for_one_map(good: Path) -> None:
    write_png(good / "normals.png", np.tile([0.5, 0.5, 1.0], (SIZE, SIZE, 1)))
    _fails(good, "normals", "keep one")


def test_face_mask_of_the_wrong_size(good: Path) -> None:
    write_png(good / "face_mask.png", np.ones((8, 8)))
    _fails(good, "face_mask.png")


def test_unreadable_map(good: Path) -> None:
    (good / "diffuse_albedo.exr").write_bytes(b"not an exr")
    _fails(good, "diffuse_albedo.exr")


def test_in_memory_validation_names_the_field() -> None:
    s = _subject()
    s.specular_albedo = np.full((SIZE, SIZE, 3), 0.5, np.float32)
    with pytest.raises(SubjectError, match="specular_albedo"):
        write_subject(Path("/nonexistent/never-written"), s)
