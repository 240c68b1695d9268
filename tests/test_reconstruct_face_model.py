"""A user-supplied morphable model through ``relightify.reconstruct`` (``--face-model``): the
texel correspondence between its UV layout and the shipped one (``layout_map``), the flags'
errors, and a reconstruction with the shipped model passed in as a FLAME-like file in another
UV layout."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from PIL import Image
from scipy.ndimage import binary_erosion

from datagen.face_model import FaceModel
from datagen.mesh import MeshData
from datagen.uv_raster import rasterize_uv, texel_uv
from relightify.reconstruct.face_models import (
    _shipped_face_mesh,
    build_layout_transfer,
    read_landmark_vertices,
)
from relightify.reconstruct.layout_map import (
    ThinPlateSpline,
    closest_points,
    layout_map,
    umeyama,
)
from tests.helpers import synthetic_face


@pytest.fixture(scope="module")
def shipped() -> FaceModel:
    return FaceModel.default()


def _other_layout(uv: np.ndarray, degrees: float = 25.0, scale: float = 0.7) -> np.ndarray:
    """The shipped UVs mirrored (u -> 1 - u), rotated and shrunk about the centre: every
    texel centre moves off the grid and the tangent frames flip handedness and turn."""
    a = np.radians(degrees)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    mirrored = np.stack([1.0 - uv[:, 0], uv[:, 1]], 1) - 0.5
    return 0.5 + scale * mirrored @ rot.T


def _rotation(axis: np.ndarray, degrees: float) -> np.ndarray:
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(degrees)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


# A user model in another frame: 1.1 x larger, turned 10 degrees, moved 3 cm.
SIM_SCALE, SIM_R, SIM_T = 1.1, _rotation([0.3, 1.0, 0.2], 10.0), np.array([0.01, -0.03, 0.02])


def _user_copy(model: FaceModel, uv=None, vertices=None) -> FaceModel:
    """The shipped model's mesh as a user model (no face mask: all triangles)."""
    return FaceModel(
        model.mean_vertices if vertices is None else vertices,
        model.faces,
        model.identity_basis,
        model.identity_std,
        uv=model.uv if uv is None else uv,
        landmark_vertices=model.landmark_vertices,
        name="user",
    )


def _paint(p: np.ndarray) -> np.ndarray:
    """A smooth RGB texture in [0.1, 0.9] as a function of the shipped-frame position (m),
    waves of about 4 cm (a few texels at 128 px), so that a misplaced texel shows."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    return np.stack([0.5 + 0.4 * np.sin(160 * x + 1.0) * np.cos(100 * y),
                     0.5 + 0.4 * np.cos(120 * y - 80 * z),
                     0.5 + 0.4 * np.sin(140 * z + 60 * x)], -1)  # fmt: skip


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(10 * np.log10(1.0 / np.mean((a - b) ** 2)))


# ----------------------------------------------------------------------------- the maths


def test_umeyama_and_spline_have_their_closed_forms() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(68, 3))
    sim = umeyama(x, SIM_SCALE * x @ SIM_R.T + SIM_T)
    assert sim.scale == pytest.approx(SIM_SCALE)
    np.testing.assert_allclose(sim.rotation, SIM_R, atol=1e-10)
    np.testing.assert_allclose(sim.translation, SIM_T, atol=1e-10)
    # A reflection is never returned: the best proper rotation instead.
    mirrored = umeyama(x, x * [-1.0, 1.0, 1.0])
    assert np.linalg.det(mirrored.rotation) == pytest.approx(1.0)
    # The spline interpolates its centres and reproduces an affine map exactly.
    y = x + 0.1 * np.sin(x)
    tps = ThinPlateSpline.fit(x, y)
    np.testing.assert_allclose(tps(x), y, atol=1e-8)
    A = np.array([[1.1, 0.1, 0.0], [0.0, 0.9, 0.2], [0.05, 0.0, 1.0]])
    affine = ThinPlateSpline.fit(x, x @ A.T + 0.3)
    q = rng.normal(size=(50, 3))
    np.testing.assert_allclose(affine(q), q @ A.T + 0.3, atol=1e-8)


def test_closest_points_match_brute_force(shipped) -> None:
    v = np.asarray(shipped.mean_vertices, np.float64)
    rng = np.random.default_rng(1)
    points = v[rng.integers(0, len(v), 200)] + rng.normal(scale=0.005, size=(200, 3))
    tri, bary, dist = closest_points(v, shipped.faces, points)
    # Brute force: points on a fine barycentric grid of every triangle.
    g = np.array([(i, j) for i in range(9) for j in range(9 - i)], float) / 8.0
    grid = np.c_[1 - g.sum(1), g]
    samples = np.einsum("gk,fkc->fgc", grid, v[shipped.faces]).reshape(-1, 3)
    from scipy.spatial import cKDTree

    brute, _ = cKDTree(samples).query(points)
    assert np.all(dist <= brute + 1e-12)
    assert np.all(brute - dist < 0.002)  # the grid's spacing on these ~5 mm triangles
    on = np.einsum("nk,nkc->nc", bary, v[shipped.faces[tri]])
    np.testing.assert_allclose(np.linalg.norm(on - points, axis=1), dist, atol=1e-12)


# ----------------------------------------------------------------------------- layouts


def test_the_same_layout_maps_to_itself(shipped) -> None:
    res = 64
    transfer = build_layout_transfer(_user_copy(shipped), res)
    region = rasterize_uv(_shipped_face_mesh(shipped), res).covered
    m = transfer.to_shipped
    assert (m.valid == region).mean() > 0.999
    err = np.abs(m.source_uv - texel_uv(res))[m.valid] * res
    assert err.max() < 1e-3, err.max()  # texels
    np.testing.assert_allclose(m.normal_frame[m.valid], np.broadcast_to(np.eye(3), (m.valid.sum(),
                               3, 3)), atol=1e-4)  # fmt: skip
    assert transfer.alignment.landmark_rms_m < 1e-6


def test_round_trip_through_another_layout(shipped) -> None:
    """A texture painted from the 3-D position in the shipped layout, resampled into a
    mirrored, rotated and shrunk layout of a moved and scaled copy, and back: each step is
    compared with the same function evaluated at that layout's own texels."""
    res = 128
    moved = SIM_SCALE * np.asarray(shipped.mean_vertices, np.float64) @ SIM_R.T + SIM_T
    user = _user_copy(shipped, uv=_other_layout(np.asarray(shipped.uv)), vertices=moved)
    transfer = build_layout_transfer(user, res)
    sim = transfer.alignment.similarity
    assert sim.scale == pytest.approx(1 / SIM_SCALE, rel=1e-4)

    # The shipped texture (every covered texel of the whole head, so bilinear taps at the
    # face region's edge read real values).
    full = rasterize_uv(shipped.mesh(), res)
    shipped_tex = np.where(full.covered[..., None], _paint(full.position), 0.0)
    face = rasterize_uv(_shipped_face_mesh(shipped), res).covered

    user_tex = transfer.maps_to_user({"texture": shipped_tex})["texture"]
    user_raster = rasterize_uv(user.mesh(), res)
    back_to_shipped = (user_raster.position - SIM_T) @ SIM_R / SIM_SCALE
    expect_user = _paint(back_to_shipped)
    mapped = transfer.to_user.valid
    assert mapped.sum() > 0.9 * face.sum() * 0.7**2  # the face region, shrunk by 0.7
    inner_user = binary_erosion(mapped, iterations=2)
    psnr_user = _psnr(user_tex[inner_user], expect_user[inner_user])
    assert psnr_user > 35.0, psnr_user  # measured 39.0

    again = transfer.to_shipped.resample(user_tex)
    inner = binary_erosion(face & transfer.to_shipped.valid, iterations=3)
    assert inner.sum() > 0.8 * face.sum()
    psnr_back = _psnr(again[inner], shipped_tex[inner])
    assert psnr_back > 35.0, psnr_back  # measured 39.2


def test_normal_maps_turn_with_the_tangent_frames(shipped) -> None:
    """A world-space normal field stored in the shipped tangent space reads back as the same
    world normals through the other layout's (mirrored, rotated) tangent frames."""
    res = 96
    moved = SIM_SCALE * np.asarray(shipped.mean_vertices, np.float64) @ SIM_R.T + SIM_T
    user = _user_copy(shipped, uv=_other_layout(np.asarray(shipped.uv)), vertices=moved)
    transfer = build_layout_transfer(user, res)

    def world_normals(p, n):  # shipped frame
        tilt = 0.5 * np.stack([np.sin(20 * p[..., 1]), np.cos(15 * p[..., 0]), 0 * p[..., 0]], -1)
        w = n + tilt
        return w / np.linalg.norm(w, axis=-1, keepdims=True)

    full = rasterize_uv(shipped.mesh(), res)
    frame = np.stack([full.tangent, full.bitangent, full.normal], -1).astype(np.float64)
    tangent_space = np.einsum("hwji,hwj->hwi", frame, world_normals(full.position, full.normal))
    tangent_space[~full.covered] = (0, 0, 1)
    encoded = (tangent_space + 1) / 2
    got = transfer.maps_to_user({"normals": encoded})["normals"] * 2 - 1

    ur = rasterize_uv(user.mesh(), res)
    p = (ur.position - SIM_T) @ SIM_R / SIM_SCALE
    n = ur.normal @ SIM_R  # into the shipped frame
    want_world = world_normals(p, n) @ SIM_R.T  # back into the user's frame
    uframe = np.stack([ur.tangent, ur.bitangent, ur.normal], -1).astype(np.float64)
    want = np.einsum("hwji,hwj->hwi", uframe, want_world)
    inner = binary_erosion(transfer.to_user.valid, iterations=2)
    cos = np.clip((got[inner] * want[inner]).sum(-1), -1, 1)
    angle = np.degrees(np.arccos(cos))
    # measured: median 0.19, 95th percentile 2.0 degrees; copied values 15 degrees off
    assert np.median(angle) < 0.75 and np.percentile(angle, 95) < 4.0, angle.max()
    # Copying the tangent-space values instead of turning them is clearly wrong here.
    copied = transfer.to_user.resample(encoded)[inner] * 2 - 1
    copied /= np.linalg.norm(copied, axis=-1, keepdims=True)
    wrong = np.degrees(np.arccos(np.clip((copied * want[inner]).sum(-1), -1, 1)))
    assert np.median(wrong) > 5 * max(np.median(angle), 0.5)


def test_the_spline_follows_a_differently_shaped_mean(shipped) -> None:
    """A copy of the shipped mesh bent out of shape (a sheared, bulging face): the true
    partner of each texel is the same surface point, known from the shared triangles. The
    similarity alone misplaces texels by most of a texel; the spline on the 68 landmarks
    brings the median under a third of one."""
    res = 64
    v = np.asarray(shipped.mean_vertices, np.float64)
    x, y = v[:, 0], v[:, 1]
    bent = v + np.stack(
        [0.8 * x * y, 0.006 * np.sin(25 * x), 0.01 * np.cos(12 * y) + 0.15 * x**2], 1
    )
    user = _user_copy(shipped, vertices=bent)
    transfer = build_layout_transfer(user, res)
    target = _shipped_face_mesh(shipped)
    spline = transfer.to_shipped
    err = np.linalg.norm(spline.source_uv - texel_uv(res), axis=-1)[spline.valid] * res
    from relightify.reconstruct.fit import surface_landmark_vertices as snap

    sim = umeyama(bent[snap(bent, user.landmark_vertices)], v[snap(v, shipped.landmark_vertices)])
    rigid = layout_map(target, MeshData(sim(bent), user.faces, user.uv), res)
    err_rigid = np.linalg.norm(rigid.source_uv - texel_uv(res), axis=-1)[rigid.valid] * res
    assert spline.valid.mean() > 0.6
    # measured: median 0.17, 90th percentile 0.76 texels; the similarity alone 0.78
    assert np.median(err) < 0.35 and np.percentile(err, 90) < 1.0, np.percentile(err, [50, 90])
    assert np.median(err_rigid) > 2 * np.median(err)


# ----------------------------------------------------------------------------- flags


def _write_flame_like(folder, model: FaceModel, uv: np.ndarray | None = None):
    """The shipped model as a FLAME pickle (``v_template``, ``f``, ``shapedirs``: its 65
    identity components padded with negligible ones to FLAME's 300, then its 52 expressions),
    an OBJ of its mesh with ``uv`` (default the shipped UVs) and its landmarks as .npy."""
    n = model.n_vertices
    identity = (
        np.asarray(model.identity_basis, np.float64) * np.asarray(model.identity_std)[:, None, None]
    )
    pad = np.random.default_rng(0).normal(scale=1e-9, size=(300 - model.n_identity, n, 3))
    dirs = np.concatenate([identity, pad, np.asarray(model.expression_basis, np.float64)])
    data = {
        "v_template": np.asarray(model.mean_vertices, np.float64),
        "f": np.asarray(model.faces, np.uint32),
        "shapedirs": dirs.transpose(1, 2, 0).astype(np.float32),
    }
    pkl = folder / "flame_like.pkl"
    pkl.write_bytes(pickle.dumps(data, protocol=2))
    landmarks = folder / "landmarks.npy"
    np.save(landmarks, np.asarray(model.landmark_vertices))
    return pkl, _write_uv_obj(folder / "flame_like_uv.obj", model, uv), landmarks


def _write_uv_obj(path, model: FaceModel, uv: np.ndarray | None = None):
    """An OBJ of the model's mean mesh with ``uv`` (default its own) as ``vt`` lines."""
    uv = np.asarray(model.uv if uv is None else uv)
    lines = [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in model.mean_vertices]
    lines += [f"vt {a:.7f} {b:.7f}" for a, b in uv]
    lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in model.faces]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def flame_files(tmp_path_factory, shipped):
    folder = tmp_path_factory.mktemp("flame")
    return _write_flame_like(folder, shipped, _other_layout(np.asarray(shipped.uv)))


def _cli(argv: list[str], capsys) -> tuple[int, str]:
    from relightify.reconstruct.__main__ import main

    try:
        code = main(argv)
    except SystemExit as exit_:  # tyro's own refusal of a bad choice
        code = exit_.code
    captured = capsys.readouterr()
    return code, captured.err + captured.out


def test_flag_errors_name_the_flag(tmp_path, flame_files, capsys) -> None:
    pkl, obj, landmarks = flame_files
    photo = tmp_path / "photo.png"
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(photo)
    base = [str(photo), "--out", str(tmp_path / "out"), "--face-model", "flame"]
    short = tmp_path / "short.txt"
    short.write_text(" ".join(str(i) for i in range(67)))
    far = tmp_path / "far.txt"
    far.write_text("\n".join(str(i) for i in [*range(67), 10**6]))
    garbage = tmp_path / "garbage.pkl"
    garbage.write_bytes(b"\x00not a pickle")
    cases = [
        (["--face-model-file", str(pkl)], "needs --landmark-vertices"),
        (["--landmark-vertices", str(landmarks)], "needs --face-model-file"),
        (["--face-model-file", str(pkl), "--landmark-vertices", str(short)], "needs 68 vertex"),
        (["--face-model-file", str(pkl), "--landmark-vertices", str(tmp_path / "none.npy")],
         "--landmark-vertices .*none.npy: no such file"),
        (["--face-model-file", str(tmp_path / "none.pkl"), "--landmark-vertices", str(landmarks)],
         "--face-model-file .*none.pkl: no such file"),
        (["--face-model-file", str(garbage), "--landmark-vertices", str(landmarks)],
         "garbage.pkl: not a readable FLAME pickle"),
        (["--face-model-file", str(pkl), "--landmark-vertices", str(far), "--face-model-uv-obj",
          str(obj)], r"--landmark-vertices .*landmark 67 is vertex 1000000.*\[0, 4261\]"),
        (["--face-model-file", str(pkl), "--landmark-vertices", str(landmarks)],
         "no UV layout.*--face-model-uv-obj"),
    ]  # fmt: skip
    import re

    for extra, message in cases:
        code, text = _cli([*base, *extra], capsys)
        assert code == 2, (extra, text)
        assert re.search(message, text), (message, text)
    # A user model's flags without --face-model, and an unknown model kind.
    code, text = _cli([str(photo), "--out", str(tmp_path / "o"), "--landmark-vertices",
                       str(landmarks)], capsys)  # fmt: skip
    assert code == 2 and "--landmark-vertices is for a user-supplied model" in text
    code, _ = _cli([str(photo), "--out", str(tmp_path / "o"), "--face-model", "sfm"], capsys)
    assert code == 2
    assert not (tmp_path / "out").exists()


def test_landmark_files_read_as_text_or_npy(tmp_path) -> None:
    text = tmp_path / "lm.txt"
    text.write_text("# iBUG 68\n" + ",".join(str(3 * i) for i in range(68)) + "\n")
    np.testing.assert_array_equal(read_landmark_vertices(text, 300), 3 * np.arange(68))
    np.save(tmp_path / "lm.npy", np.arange(68.0).reshape(68, 1))
    np.testing.assert_array_equal(read_landmark_vertices(tmp_path / "lm.npy"), np.arange(68))
    np.save(tmp_path / "half.npy", np.arange(68) + 0.5)
    with pytest.raises(ValueError, match=r"--landmark-vertices .*whole numbers"):
        read_landmark_vertices(tmp_path / "half.npy")
    with pytest.raises(ValueError, match=r"--landmark-vertices .*vertex 201.*\[0, 199\]"):
        read_landmark_vertices(text, 200)


# ----------------------------------------------------------------------------- end to end

SIZE = 160


class _ProjectedLandmarks:
    """A stand-in detector: the true face's shipped landmark vertices, projected."""

    def __init__(self, vertices: np.ndarray, camera) -> None:
        self.vertices, self.camera = vertices, camera

    def detect(self, image: np.ndarray) -> list:
        from datagen.face_detect import Face

        pts = self.camera.project(self.vertices[FaceModel.default().landmark_vertices])
        return [Face(np.r_[pts.min(0), pts.max(0)], 1.0, pts)]


def test_reconstruct_with_a_user_model_in_another_layout(tmp_path, shipped, flame_files) -> None:
    """The shipped model passed in as a FLAME pickle with a mirrored, rotated UV layout: the
    fit's landmark error matches the default path's, the mesh keeps the user topology and
    layout, and the exported texture, mapped back to the shipped layout, agrees with the
    default path's unwrap of the same photo."""
    pytest.importorskip("mitsuba")
    from datagen.camera import render_camera
    from datagen.uv_bake import SkinMaps
    from relightify.model import LatentModel
    from relightify.reconstruct.fit import fit_landmarks
    from relightify.reconstruct.pipeline import ReconstructConfig, reconstruct
    from relightify.reconstruct.texels import face_submesh
    from relightify.reconstruct.unwrap import unwrap
    from relightify.reconstruct.views import geometry_buffers
    from uvmaps.conventions import camera_encode

    params, mesh, camera = synthetic_face(shipped, SIZE)
    v, u = np.meshgrid(np.linspace(1, 0, 64), np.linspace(0, 1, 64), indexing="ij")
    albedo = np.stack([0.25 + 0.4 * u, 0.2 + 0.3 * v, 0.15 + 0.1 * u * v], -1)
    skin = SkinMaps(albedo.astype(np.float32), np.full((64, 64, 1), 0.03, np.float32),
                    np.tile(np.float32([0, 0, 1]), (64, 64, 1)))  # fmt: skip
    render = render_camera(mesh, skin, np.ones((16, 32, 3), np.float32), camera, spp=8,
                           max_depth=2)  # fmt: skip
    image8 = (np.clip(camera_encode(render.image), 0, 1) * 255 + 0.5).astype(np.uint8)
    photo = tmp_path / "face.png"
    Image.fromarray(image8).save(photo)
    truth = shipped.vertices(params.identity, params.expression)
    detector = _ProjectedLandmarks(truth, camera)

    pkl, obj, landmarks = flame_files
    tex_res = 64
    cfg = ReconstructConfig(tex_res=tex_res, render_spp=1, turntable_frames=0, threads=1,
                            preview_envmaps=(), face_model="flame", face_model_file=pkl,
                            face_model_uv_obj=obj, landmark_vertices=landmarks)  # fmt: skip
    out = tmp_path / "out"
    summary = reconstruct([photo], out, cfg, model=LatentModel.random("tiny"), detector=detector,
                          progress=False)  # fmt: skip
    assert not summary.failed, summary.failed
    record = json.loads((out / "face" / "fit.json").read_text())
    assert record["face_model"]["kind"] == "flame"
    assert record["face_model"]["name"] == "flame_like.pkl"
    assert record["face_model"]["n_identity"] == 300
    transfer_record = record["face_model"]["layout_transfer"]
    assert transfer_record["shipped_face_texels_with_partner"] > 0.6

    # The fit: as good as the default path's on the same landmarks.
    landmarks_px = detector.detect(image8)[0].landmarks
    default = fit_landmarks(shipped, landmarks_px, SIZE, SIZE)
    error = record["fit"]["landmark_error_px"]
    assert error < 1.5 * default.landmark_error_px + 0.5, (error, default.landmark_error_px)

    # The mesh: the user's vertices and its own (mirrored, rotated) UVs.
    import trimesh

    exported = trimesh.load(out / "face" / "mesh.obj", process=False, maintain_order=True)
    assert len(exported.vertices) == shipped.n_vertices
    np.testing.assert_allclose(exported.visual.uv, _other_layout(np.asarray(shipped.uv)),
                               atol=1e-5)  # fmt: skip

    # The texture, taken back to the shipped layout, against the default path's unwrap of the
    # photo (the export blends in the completion over 1.5 model texels inside the mask edge,
    # which for the tiny model's 16 px is much of the face: measured 25.6 dB; through a
    # layout rotated the wrong way, 6 dB).
    texture = np.asarray(Image.open(out / "face" / "texture.png"), np.float32)[..., :3] / 255
    known = np.asarray(Image.open(out / "face" / "known_mask.png")) > 127
    transfer = build_layout_transfer(
        _user_copy(shipped, uv=_other_layout(np.asarray(shipped.uv))), tex_res
    )
    in_shipped, seen = transfer.to_shipped.resample_known(texture, known)
    fitted = face_submesh(shipped.mesh(default.identity, default.expression))
    image = image8.astype(np.float32) / 255
    direct, direct_known = unwrap(geometry_buffers(fitted, default.camera, image), default.camera,
                                  rasterize_uv(fitted, tex_res))  # fmt: skip
    both = binary_erosion(seen & direct_known, iterations=1)
    assert both.sum() > 0.4 * direct_known.sum()
    psnr = _psnr(in_shipped[both], direct[both])
    assert psnr > 22.0, psnr


@pytest.mark.parametrize("kind", ["bfm", "lsfm"])
def test_bfm_and_lsfm_files_load_by_flag(tmp_path, shipped, kind) -> None:
    """The shipped mesh written as a BFM HDF5 or an LSFM .mat (millimetres), its layout as an
    OBJ and its landmarks as text: loaded by ``--face-model``, in metres, mapped onto the
    shipped layout texel for texel."""
    from relightify.reconstruct.face_models import prepare_face_model
    from relightify.reconstruct.pipeline import ReconstructConfig

    mean_mm = 1000.0 * np.asarray(shipped.mean_vertices, np.float64).ravel()
    basis = np.asarray(shipped.identity_basis, np.float64).reshape(shipped.n_identity, -1).T
    variance = (1000.0 * np.asarray(shipped.identity_std, np.float64)) ** 2
    if kind == "bfm":
        h5py = pytest.importorskip("h5py")
        path = tmp_path / "model.h5"
        with h5py.File(path, "w") as fh:
            fh["shape/model/mean"] = mean_mm
            fh["shape/model/pcaBasis"] = basis
            fh["shape/model/pcaVariance"] = variance
            fh["shape/representer/cells"] = np.asarray(shipped.faces).T
    else:
        from scipy.io import savemat

        path = tmp_path / "model.mat"
        savemat(path, {"mean": mean_mm, "components": basis, "eigenvalues": variance,
                       "trilist": np.asarray(shipped.faces)})  # fmt: skip
    obj = _write_uv_obj(tmp_path / "uv.obj", shipped)
    text = tmp_path / "landmarks.txt"
    text.write_text("\n".join(str(i) for i in shipped.landmark_vertices) + "\n")
    cfg = ReconstructConfig(tex_res=64, face_model=kind, face_model_file=path,
                            face_model_uv_obj=obj, landmark_vertices=text)  # fmt: skip
    setup = prepare_face_model(cfg)
    assert setup.record["kind"] == kind and setup.record["n_identity"] == shipped.n_identity
    np.testing.assert_allclose(setup.model.mean_vertices, shipped.mean_vertices, atol=1e-6)
    np.testing.assert_array_equal(setup.model.landmark_vertices, shipped.landmark_vertices)
    m = setup.transfer.to_shipped
    assert setup.record["layout_transfer"]["similarity_scale"] == pytest.approx(1.0, abs=1e-5)
    err = np.abs(m.source_uv - texel_uv(64))[m.valid] * 64
    assert m.valid.mean() > 0.6 and err.max() < 0.01


def test_photometric_refinement_runs_on_a_user_model(tmp_path, shipped, flame_files) -> None:
    """``--refine`` with a user's model: the FLAME-like copy loaded by flag, fitted to
    landmarks, then refined on a synthetic photo of a known face under a uniform light. The
    refinement lowers its own photometric residual, keeps the user model's coefficients and
    does not turn the head away from the true pose."""
    pytest.importorskip("mitsuba")
    from datagen.camera import render_camera
    from datagen.uv_bake import SkinMaps
    from relightify.reconstruct.face_models import prepare_face_model
    from relightify.reconstruct.fit import fit_landmarks
    from relightify.reconstruct.pipeline import ReconstructConfig
    from relightify.reconstruct.refine import RefineConfig, refine_fit
    from uvmaps.conventions import camera_encode

    params, mesh, camera = synthetic_face(shipped, SIZE)
    skin = SkinMaps(np.full((64, 64, 3), 0.35, np.float32), np.full((64, 64, 1), 0.03, np.float32),
                    np.tile(np.float32([0, 0, 1]), (64, 64, 1)))  # fmt: skip
    env = np.ones((16, 32, 3), np.float32)
    env[:8] *= 2.0  # light from above: shading the refinement can fit
    render = render_camera(mesh, skin, env, camera, spp=8, max_depth=2)
    image = np.clip(camera_encode(render.image), 0, 1).astype(np.float32)
    truth = shipped.vertices(params.identity, params.expression)
    landmarks = _ProjectedLandmarks(truth, camera).detect(image)[0].landmarks

    pkl, obj, lm = flame_files
    cfg = ReconstructConfig(tex_res=64, face_model="flame", face_model_file=pkl,
                            face_model_uv_obj=obj, landmark_vertices=lm)  # fmt: skip
    user = prepare_face_model(cfg).model
    fit = fit_landmarks(user, landmarks, SIZE, SIZE)
    result = refine_fit(user, fit, image, landmarks, RefineConfig(iterations=40))
    assert result.photometric_rms_after < result.photometric_rms_before
    assert result.refined.identity.shape == (user.n_identity,) == (300,)

    def rotation_error(R) -> float:
        c = (np.trace(np.asarray(R) @ np.asarray(camera.R).T) - 1.0) / 2.0
        return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))

    before, after = rotation_error(fit.camera.R), rotation_error(result.refined.camera.R)
    assert after < before + 1.0 and after < 6.0, (before, after)
