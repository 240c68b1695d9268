"""The shipped face model, its landmark map, and the loaders for BFM, FLAME and LSFM files."""

from __future__ import annotations

import importlib.util
import pickle
import sys
import types

import numpy as np
import pytest

from datagen.build_face_model import (
    BuildConfig,
    UVParams,
    macro_weights,
    rigid_align,
    spherical_uv,
    split_quads,
)
from datagen.face_model import FaceModel, FaceModelError, FaceParams
from datagen.face_model_io import load_bfm, load_face_model, load_flame, load_lsfm

FLIP_X = np.array([-1.0, 1.0, 1.0])


@pytest.fixture(scope="module")
def model() -> FaceModel:
    return FaceModel.default()


# ----------------------------------------------------------------------------- shipped model


def test_sizes_and_api(model: FaceModel) -> None:
    assert 3000 < model.n_vertices < 6000
    assert model.n_expression == 52 and "jawOpen" in model.expression_names
    assert model.uv.shape == (model.n_vertices, 2)
    assert model.face_mask.shape == (len(model.faces),) and 0.3 < model.face_mask.mean() < 0.9
    assert model.landmark_vertices.shape == (68,)
    params = FaceParams.sample(model, np.random.default_rng(0))
    mesh = model.params_mesh(params)
    assert mesh.vertices.shape == (model.n_vertices, 3)
    assert np.array_equal(mesh.face_mask, model.face_mask)
    batch = model.vertices(np.zeros((2, model.n_identity)))
    assert batch.shape == (2, model.n_vertices, 3)
    with pytest.raises(FaceModelError, match="identity coefficients must have length"):
        model.vertices(np.zeros(model.n_identity + 1))


def test_pca_round_trip(model: FaceModel) -> None:
    rng = np.random.default_rng(1)
    identity = model.sample_identity(rng)
    expression = model.sample_expression(rng)
    vertices = model.vertices(identity, expression)
    recovered = model.project_identity(vertices, expression)
    np.testing.assert_allclose(recovered, identity, atol=1e-3)
    np.testing.assert_allclose(model.vertices(recovered, expression), vertices, atol=1e-6)


def test_variance_explained(model: FaceModel) -> None:
    ve = model.variance_explained
    assert len(ve) == model.n_identity
    assert np.all(np.diff(ve) >= 0) and 0 < ve[0] and ve[-1] <= 1 + 1e-6
    assert ve[-1] >= 0.99 > ve[-2]  # the fewest components that reach 99%
    assert np.all(np.diff(model.identity_std) <= 0)


def test_metres_scale(model: FaceModel) -> None:
    v, lm = model.mean_vertices, model.landmark_vertices
    assert 0.2 <= np.ptp(v[:, 1]) <= 0.3  # crown to the neck cut
    assert 0.12 <= np.ptp(v[:, 0]) <= 0.2
    assert 0.07 <= np.linalg.norm(v[lm[36]] - v[lm[45]]) <= 0.11  # outer eye corners
    assert v[lm[30], 2] == v[:, 2].max() or v[lm[30], 2] > v[lm[8], 2]  # nose tip in front


def test_uv_mirror_symmetry(model: FaceModel) -> None:
    m, uv, v = model.mirror_vertex, model.uv, model.mean_vertices
    assert np.array_equal(m[m], np.arange(model.n_vertices))
    np.testing.assert_allclose(v[m] * FLIP_X, v, atol=1e-6)
    np.testing.assert_allclose(uv[m, 0], 1.0 - uv[:, 0], atol=1e-4)
    np.testing.assert_allclose(uv[m, 1], uv[:, 1], atol=1e-4)
    assert uv.min() >= 0.0 and uv.max() <= 1.0


def test_no_uv_folds_in_face_mask(model: FaceModel) -> None:
    tri = model.uv[model.faces[model.face_mask]].astype(np.float64)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    signed = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    assert np.all(signed > 0)
    # The face sits in the middle of the texture and its landmarks land on the mask.
    texture = model.face_mask_texture(256)
    assert texture[128, 128]
    cols = np.clip((model.landmarks_uv[:, 0] * 256).astype(int), 0, 255)
    rows = np.clip(((1 - model.landmarks_uv[:, 1]) * 256).astype(int), 0, 255)
    inner = np.r_[17:36, 48:60]  # brows, nose and outer lips: on skin, not in an opening
    assert texture[rows[inner], cols[inner]].mean() > 0.9


def test_expressions_change_the_mouth(model: FaceModel) -> None:
    lm, mean = model.landmark_vertices, model.mean_vertices
    weights = np.zeros(model.n_expression)
    weights[model.expression_index("jawOpen")] = 1.0
    moved = np.linalg.norm(model.vertices(None, weights) - mean, axis=1)
    assert moved[lm[48:68]].mean() > 0.005
    assert moved[mean[:, 1] > 0.08].max() < 1e-4  # the crown stays put
    w = model.sample_expression(np.random.default_rng(2), sparsity=0.9)
    assert w.min() >= 0 and w.max() <= 1 and (w == 0).mean() > 0.5


# ----------------------------------------------------------------------------- build pieces


def test_build_pieces() -> None:
    rng = np.random.default_rng(3)
    points = rng.normal(size=(50, 3))
    angle = 0.3
    rot = np.array(
        [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    )
    r, t = rigid_align(points @ rot.T + 0.5, points)
    np.testing.assert_allclose((points @ rot.T + 0.5) @ r.T + t, points, atol=1e-9)
    w = macro_weights(np.array([0.2, 0.3, 0.5]), male=0.7, age=0.6, muscle=0.5, weight=0.25)
    assert sum(v for k, v in w.items() if not k.startswith("universal")) == pytest.approx(1.0)
    assert sum(v for k, v in w.items() if k.startswith("universal")) == pytest.approx(1.0)
    # A mirrored quad mesh triangulates into mirrored triangles; UVs mirror as u -> 1 - u.
    quads = np.array([[0, 1, 2, 3]])
    verts = np.array([[0.01, 0, 0.1], [0.05, 0, 0.1], [0.05, 0.03, 0.1], [0.01, 0.05, 0.1]])
    tri_a = split_quads(quads, verts)
    tri_b = split_quads(quads[:, ::-1], verts * FLIP_X)
    assert {frozenset(t) for t in tri_a} == {frozenset(t) for t in tri_b}
    both = np.concatenate([verts, verts * FLIP_X])
    uv, _ = spherical_uv(both, UVParams())
    np.testing.assert_allclose(uv[4:, 0], 1 - uv[:4, 0], atol=1e-12)
    assert BuildConfig().variance_target == 0.99


@pytest.mark.slow
def test_build_is_deterministic(tmp_path) -> None:
    if importlib.util.find_spec("anny") is None:
        pytest.skip("the anny wheel (extra 'facemodel') is not installed")
    from datagen.build_face_model import build

    config = BuildConfig(n_samples=60, landmarks=False)
    a, b = build(config), build(config)
    assert a.keys() == b.keys()
    assert all(np.array_equal(a[k], b[k]) for k in a)


# ----------------------------------------------------------------------------- landmarks


def test_landmarks_match_dlib_on_the_render(model: FaceModel) -> None:
    pytest.importorskip("dlib")
    if importlib.util.find_spec("face_recognition_models") is None:
        pytest.skip("face-recognition-models is not installed")
    from datagen.face_detect import detect_landmarks
    from datagen.face_landmarks import frontal_camera, render_landmark_image

    mesh = model.mesh()
    camera = frontal_camera(mesh.vertices, size=512)
    image, _ = render_landmark_image(mesh, camera, spp=16)
    detected, score = detect_landmarks(image)
    projected = camera.project(mesh.vertices[model.landmark_vertices])
    errors = np.linalg.norm(projected - detected, axis=1)
    assert score > 0.5
    assert np.median(errors) < 3.0 and errors.max() < 12.0, errors.round(1)


# ----------------------------------------------------------------------------- loaders


def _tiny_face(n: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A bumpy n x n grid in the XY plane facing +Z (metres) and its CCW triangles."""
    x, y = np.meshgrid(np.linspace(-0.05, 0.05, n), np.linspace(-0.06, 0.06, n))
    v = np.stack([x.ravel(), y.ravel(), 0.02 * np.exp(-(x.ravel() ** 2) / 0.001)], axis=1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return v, faces


def _orthonormal(rows: int, cols: int, seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(rows, cols)))
    return q


def _write_bfm(path, scaled_basis: bool = False, drop: str | None = None) -> dict:
    h5py = pytest.importorskip("h5py")
    v, faces = _tiny_face()
    n = len(v)
    u_shape, var = _orthonormal(3 * n, 3, 0), np.array([9.0, 4.0, 1.0])
    u_expr, e_var = _orthonormal(3 * n, 2, 1), np.array([2.0, 0.5])
    keys = {
        "shape/model/mean": v.ravel() * 1000.0,  # BFM is in millimetres
        "shape/model/pcaBasis": u_shape * (np.sqrt(var) if scaled_basis else 1.0),
        "shape/model/pcaVariance": var,
        "shape/representer/cells": faces.T,
        "shape/representer/points": v.T * 1000.0,
        "expression/model/mean": np.zeros(3 * n),
        "expression/model/pcaBasis": u_expr,
        "expression/model/pcaVariance": e_var,
    }
    with h5py.File(path, "w") as fh:
        for key, value in keys.items():
            if key != drop:
                fh[key] = value
    return {
        "v": v,
        "faces": faces,
        "u_shape": u_shape,
        "var": var,
        "u_expr": u_expr,
        "e_var": e_var,
    }


@pytest.mark.parametrize("scaled_basis", [False, True])
def test_bfm_loader(tmp_path, scaled_basis: bool) -> None:
    path = tmp_path / "bfm.h5"
    ref = _write_bfm(path, scaled_basis)
    m = load_bfm(path, uv=ref["v"][:, :2] * 5 + 0.5)
    assert (m.n_identity, m.n_expression, m.expression_kind) == (3, 2, "pca")
    z, e = np.array([1.0, -0.5, 2.0]), np.array([0.3, -1.0])
    expect = ref["v"].ravel() * 1000 + ref["u_shape"] @ (np.sqrt(ref["var"]) * z)
    expect += ref["u_expr"] @ (np.sqrt(ref["e_var"]) * e)
    np.testing.assert_allclose(m.vertices(z, e).ravel(), expect / 1000, atol=1e-6)
    assert m.mesh(z, e).uv is not None
    assert load_face_model(path).n_identity == 3


def test_flame_loader_with_chumpy_arrays(tmp_path, monkeypatch) -> None:
    # A stand-in for chumpy.ch.Ch: pickled like the real one, as a class reference plus its
    # __dict__ with the array in "x".
    fake = types.ModuleType("chumpy.ch")

    class Ch:
        def __init__(self, x):
            self.x = x

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    fake.Ch = Ch
    monkeypatch.setitem(sys.modules, "chumpy", types.ModuleType("chumpy"))
    monkeypatch.setitem(sys.modules, "chumpy.ch", fake)
    from scipy.sparse import csc_matrix

    v, faces = _tiny_face()
    dirs = np.random.default_rng(4).normal(scale=1e-3, size=(len(v), 3, 6))
    data = {
        "v_template": Ch(v),
        "f": faces.astype(np.uint32),
        "shapedirs": Ch(dirs),
        "posedirs": np.zeros((len(v), 3, 9)),
        "J_regressor": csc_matrix(np.full((2, len(v)), 1.0 / len(v))),
        "weights": np.full((len(v), 2), 0.5),
        "kintree_table": np.array([[4294967295, 0], [0, 1]], np.int64),
    }
    path = tmp_path / "flame.pkl"
    path.write_bytes(pickle.dumps(data, protocol=2))
    monkeypatch.delitem(sys.modules, "chumpy.ch")  # loading must not need chumpy
    m = load_flame(path, n_shape=4)
    assert (m.n_identity, m.n_expression) == (4, 2)
    z, e = np.array([1.0, 0.0, -1.0, 0.5]), np.array([2.0, -1.0])
    expect = v + dirs[:, :, :4] @ z + dirs[:, :, 4:] @ e
    np.testing.assert_allclose(m.vertices(z, e), expect, atol=1e-6)
    with pytest.raises(FaceModelError, match="no UV layout"):
        m.mesh()


def test_flame_loader_refuses_other_classes(tmp_path) -> None:
    evil = tmp_path / "evil.pkl"
    evil.write_bytes(b"cos\nsystem\n(S'echo owned'\ntR.")  # would call os.system
    with pytest.raises(FaceModelError, match=r"evil\.pkl: refusing to unpickle os\.system"):
        load_flame(evil)
    import collections

    other = tmp_path / "other.pkl"
    other.write_bytes(pickle.dumps({"v_template": collections.OrderedDict()}))
    with pytest.raises(FaceModelError, match=r"refusing to unpickle collections\.OrderedDict"):
        load_flame(other)


def test_lsfm_loader_and_obj_uvs(tmp_path) -> None:
    from scipy.io import savemat

    v, faces = _tiny_face()
    n = len(v)
    comps, eig = _orthonormal(3 * n, 2, 5), np.array([4.0, 1.0])
    path = tmp_path / "lsfm.mat"
    savemat(
        path,
        {
            "mean": v.ravel() * 1000,
            "components": comps,
            "eigenvalues": eig,
            "trilist": faces,
            "n_training_samples": 10,
        },
    )
    # A companion OBJ with a UV seam: vertex 5 gets two different UVs.
    obj = tmp_path / "uv.obj"
    lines = [f"v {a} {b} {c}" for a, b, c in v * 1000]
    lines += [f"vt {(x + 0.05) * 10:.4f} {(y + 0.06) * 8:.4f}" for x, y, _ in v] + ["vt 0.9 0.9"]
    for k, f in enumerate(faces):
        t = [n + 1 if (k == 0 and i == 5) else i + 1 for i in f]
        lines.append("f " + " ".join(f"{i + 1}/{j}" for i, j in zip(f, t, strict=True)))
    obj.write_text("\n".join(lines) + "\n")
    m = load_lsfm(path, uv_obj=obj)
    assert m.n_vertices == n + 1 and m.n_expression == 0
    z = np.array([1.0, -2.0])
    seam = np.flatnonzero(np.all(np.isclose(m.mean_vertices, v[5]), axis=1))
    assert len(seam) == 2
    out = m.vertices(z)
    np.testing.assert_allclose(out[seam[0]], out[seam[1]])
    expect = (v.ravel() * 1000 + comps @ (np.sqrt(eig) * z)).reshape(n, 3) / 1000
    np.testing.assert_allclose(out[seam[0]], expect[5], atol=1e-6)
    assert m.mesh(z).uv.shape == (n + 1, 2)


def test_bad_bfm_files_name_the_file_and_key(tmp_path) -> None:
    _write_bfm(tmp_path / "nov.h5", drop="shape/model/pcaVariance")
    with pytest.raises(FaceModelError, match=r"nov\.h5: missing key 'shape/model/pcaVariance'"):
        load_bfm(tmp_path / "nov.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    with pytest.raises(FaceModelError, match=r"junk\.h5: not a readable HDF5"):
        load_bfm(junk)


def test_bad_files_name_the_file_and_key(tmp_path) -> None:
    from scipy.io import savemat

    savemat(
        tmp_path / "notri.mat",
        {"mean": np.zeros(9), "components": np.eye(9)[:, :2], "eigenvalues": np.ones(2)},
    )
    with pytest.raises(FaceModelError, match=r"notri\.mat: missing key 'trilist'"):
        load_lsfm(tmp_path / "notri.mat")
    (tmp_path / "nodirs.pkl").write_bytes(pickle.dumps({"v_template": np.zeros((3, 3)), "f": 0}))
    with pytest.raises(FaceModelError, match=r"nodirs\.pkl: missing key 'shapedirs'"):
        load_flame(tmp_path / "nodirs.pkl")
    arrays = FaceModel.default().to_arrays()
    del arrays["faces"]
    np.savez(tmp_path / "nofaces.npz", **arrays)
    with pytest.raises(FaceModelError, match=r"nofaces\.npz: missing key 'faces'"):
        FaceModel.load(tmp_path / "nofaces.npz")


def test_save_load_round_trip(tmp_path, model: FaceModel) -> None:
    model.save(tmp_path / "copy.npz")
    again = FaceModel.load(tmp_path / "copy.npz")
    z = model.sample_identity(np.random.default_rng(6))
    np.testing.assert_allclose(again.vertices(z), model.vertices(z), atol=1e-6)
    assert np.array_equal(again.landmark_vertices, model.landmark_vertices)
    assert again.expression_names == model.expression_names
    model.save(tmp_path / "copy2.npz")
    assert (tmp_path / "copy.npz").read_bytes() == (tmp_path / "copy2.npz").read_bytes()


def test_face_mask_texture_has_a_smooth_top_edge_at_64(model: FaceModel) -> None:
    """The face triangles' boundary zigzags; the mask texture follows a smoothed one, so that
    the top edge at the model's 64 texels is no staircase of isolated texels."""
    from datagen.uv_raster import rasterize_uv

    texture = model.face_mask_texture(64)
    assert not (texture & ~rasterize_uv(model.mesh(), 64).covered).any()  # geometry under it
    cols = np.flatnonzero(texture[:32].any(0))[3:-3]
    top = np.array([np.argmax(texture[:, c]) for c in cols])
    assert np.abs(np.diff(top)).sum() <= 4, top
