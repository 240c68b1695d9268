"""relightify.reconstruct end to end on synthetic photos of a known face (a tiny untrained
model; landmarks from a stand-in detector that projects the true landmark vertices, so no
dlib is needed), and the awkward photos a user's folder holds."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from scipy.ndimage import binary_erosion

from datagen.camera import Camera, render_camera
from datagen.face_detect import Face
from datagen.face_model import FaceModel
from datagen.uv_bake import SkinMaps
from datagen.uv_raster import rasterize_uv
from relightify.reconstruct.photo import PhotoError, fitting_image, read_photo
from relightify.reconstruct.pipeline import ReconstructConfig, reconstruct
from relightify.reconstruct.texels import blend_texture, downsample_partial, face_submesh
from relightify.reconstruct.unwrap import unwrap
from relightify.reconstruct.views import geometry_buffers, turned_camera
from tests.helpers import synthetic_face
from uvmaps.conventions import camera_encode

SIZE = 160


def _skin(res: int = 64) -> SkinMaps:
    """A diffuse albedo with structure (a colour ramp in u and v), so that a misplaced unwrap
    shows in the PSNR."""
    v, u = np.meshgrid(np.linspace(1, 0, res), np.linspace(0, 1, res), indexing="ij")
    ad = np.stack([0.25 + 0.4 * u, 0.2 + 0.3 * v, 0.15 + 0.1 * u * v], -1).astype(np.float32)
    spec = np.full((res, res, 1), 0.03, np.float32)
    normals = np.zeros((res, res, 3), np.float32)
    normals[..., 2] = 1.0
    return SkinMaps(ad, spec, normals)


class TrueLandmarks:
    """A detector that returns each face's true landmark vertices projected by the camera."""

    name = "true landmarks"

    def __init__(self, faces: list[tuple[np.ndarray, Camera]]) -> None:
        self.faces = faces

    def detect(self, image: np.ndarray) -> list[Face]:
        out = []
        for vertices, camera in self.faces:
            pts = camera.project(vertices[FaceModel.default().landmark_vertices])
            box = np.r_[pts.min(0), pts.max(0)]
            out.append(Face(box, 1.0, pts))
        return out


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A known face photographed at 20 degrees of yaw under uniform light, as a PNG."""
    model = FaceModel.default()
    params, mesh, camera = synthetic_face(model, SIZE)
    env = np.ones((16, 32, 3), np.float32)
    render = render_camera(mesh, _skin(), env, camera, spp=16, max_depth=2)
    photo = (np.clip(camera_encode(render.image), 0, 1) * 255 + 0.5).astype(np.uint8)
    folder = tmp_path_factory.mktemp("photos")
    Image.fromarray(photo).save(folder / "face.png")
    return {"mesh": mesh, "camera": camera, "render": render, "folder": folder,
            "vertices": model.vertices(params.identity, params.expression)}  # fmt: skip


@pytest.fixture(scope="module")
def tiny_model():
    from relightify.model import LatentModel

    return LatentModel.random("tiny")


def _cfg(**kw) -> ReconstructConfig:
    base = dict(tex_res=64, render_spp=1, turntable_frames=2, threads=1, preview_envmaps=())
    return ReconstructConfig(**{**base, **kw})


def test_unwrap_through_the_fitted_mesh_matches_the_true_one(scene) -> None:
    """The fit's mesh and camera unwrap the photo as the true mesh and camera do: the texels
    both observe agree (PSNR), the masks mostly coincide, and every observed texel lies on a
    triangle the renderer's own visibility buffer shows."""
    from relightify.reconstruct.fit import fit_landmarks

    model = FaceModel.default()
    photo = read_photo(scene["folder"] / "face.png")
    image = photo.image.astype(np.float32) / 255.0
    face = TrueLandmarks([(scene["vertices"], scene["camera"])]).detect(photo.image)[0]
    fit = fit_landmarks(model, face.landmarks, SIZE, SIZE)
    assert abs(fit.yaw - 20.0) < 5.0
    fitted = face_submesh(model.mesh(fit.identity, fit.expression))
    res = 64
    tex_f, known_f = unwrap(geometry_buffers(fitted, fit.camera, image), fit.camera,
                            rasterize_uv(fitted, res))  # fmt: skip
    true_raster = rasterize_uv(scene["mesh"], res)
    truth_buffers = geometry_buffers(scene["mesh"], scene["camera"], image)
    tex_t, known_t = unwrap(truth_buffers, scene["camera"], true_raster)
    both = known_f & known_t
    iou = both.sum() / (known_f | known_t).sum()
    assert iou > 0.75, iou
    # Away from the edges of the observed region (eye and mouth openings, the silhouette, where
    # a texel of the fitted mesh may see another surface or the background): measured 31 dB
    # two texels in, 22 dB with the edges.
    inner = binary_erosion(both, iterations=2)
    mse = np.mean((tex_f[inner] - tex_t[inner]) ** 2)
    psnr = 10 * np.log10(1.0 / mse)
    assert psnr > 27.0, psnr
    # Visibility against the path tracer's own buffers (``render_camera``'s depth): an observed
    # texel lies on the surface the photo's pixel there shows (within 5 mm).
    render = scene["render"]
    xy, z = scene["camera"].project_with_depth(true_raster.position[known_t])
    col = np.clip(xy[:, 0].astype(int), 0, SIZE - 1)
    row = np.clip(xy[:, 1].astype(int), 0, SIZE - 1)
    on_surface = np.abs(render.depth[row, col] - z) < 0.005
    assert on_surface.mean() > 0.98, on_surface.mean()


def test_reconstruct_writes_every_output(scene, tiny_model, tmp_path) -> None:
    det = TrueLandmarks([(scene["vertices"], scene["camera"])])
    out = tmp_path / "out"
    summary = reconstruct([scene["folder"]], out, _cfg(samples=2, refine=True), model=tiny_model,
                          detector=det, progress=False)  # fmt: skip
    assert not summary.failed and len(summary.written) == 1
    folder = out / "face"
    names = {p.name for p in folder.iterdir()}
    need = {"mesh.obj", "mesh.mtl", "face.glb", "scene.xml", "fit.json", "known_mask.png",
            "render_input_view.png", "render_yaw30.png", "render_relit.png", "preview.png",
            "turntable.gif", "texture.png", "texture.exr", "diffuse_albedo.png",
            "specular_albedo.exr", "normals.png", "texture_std.png", "normals_std.exr"}  # fmt: skip
    assert need <= names
    record = json.loads((folder / "fit.json").read_text())
    assert set(record["files"]) <= names
    assert record["fit"]["landmark_error_px"] < 3.0
    assert set(record["stage_seconds"]) >= {"detect", "fit", "refine", "unwrap", "complete",
                                            "export"}  # fmt: skip
    refine = record["refine"]  # relightify.reconstruct.refine, kept or not
    assert refine["enabled"] and len(refine["sh"]) == 9 and refine["seconds"] > 0
    assert {"kept", "landmark_error_px_before", "landmark_error_px_after",
            "photometric_rms_before", "photometric_rms_after"} <= set(refine)  # fmt: skip
    assert record["fit"]["stages"][-1]["stage"] == "refine"
    kept_error = refine["landmark_error_px_" + ("after" if refine["kept"] else "before")]
    assert record["fit"]["landmark_error_px"] == pytest.approx(kept_error)
    assert Image.open(folder / "render_input_view.png").size == (SIZE, SIZE)
    assert Image.open(folder / "texture.png").size == (64, 64)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no partial folder


def test_no_face_several_faces_and_an_existing_folder(scene, tiny_model, tmp_path) -> None:
    photos = tmp_path / "photos"
    photos.mkdir()
    src = scene["folder"] / "face.png"
    (photos / "a.png").write_bytes(src.read_bytes())
    (photos / "b.png").write_bytes(src.read_bytes())
    (photos / "c.jpg").write_text("not an image")
    real = (scene["vertices"], scene["camera"])
    # A second, smaller face: the same one seen from farther away (its landmarks shrink).
    k = np.array(scene["camera"].K, float)
    k[0, 0] *= 0.5
    k[1, 1] *= 0.5
    far = Camera(k, scene["camera"].R, scene["camera"].t, SIZE, SIZE)

    class Some(TrueLandmarks):
        def detect(self, image):
            return [] if image.shape[0] != SIZE else super().detect(image)

    out = tmp_path / "out"
    det = Some([(scene["vertices"], far), real])
    summary = reconstruct([photos], out, _cfg(turntable_frames=0), model=tiny_model,
                          detector=det, progress=False)  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == ["a", "b"]
    assert list(summary.failed) == [str(photos / "c.jpg")]
    assert "c.jpg" in summary.failed[str(photos / "c.jpg")]
    # The largest face by default: the fitted camera is the near one (landmarks span more).
    fit = json.loads((out / "a" / "fit.json").read_text())
    assert fit["face_box"][2] - fit["face_box"][0] > 0.3 * SIZE  # the far one: 0.18
    # A second run refuses the folders that exist, and writes nothing.
    again = reconstruct([photos / "a.png"], out, _cfg(turntable_frames=0), model=tiny_model,
                        detector=det, progress=False)  # fmt: skip
    assert "exists" in again.failed[str(photos / "a.png")]
    # --all-faces: one folder per face, largest first.
    out2 = tmp_path / "all"
    reconstruct([photos / "a.png"], out2, _cfg(turntable_frames=0, all_faces=True),
                model=tiny_model, detector=det, progress=False)  # fmt: skip
    assert sorted(p.name for p in out2.iterdir()) == ["a_face0", "a_face1"]
    small = json.loads((out2 / "a_face1" / "fit.json").read_text())
    assert any("under 64" in w for w in small["warnings"])
    # No face: the photo is named, nothing is written for it.
    none = reconstruct([photos / "a.png"], tmp_path / "none", _cfg(), model=tiny_model,
                       detector=Some([]), progress=False)  # fmt: skip
    assert "no face" in none.failed[str(photos / "a.png")]
    assert not list((tmp_path / "none").iterdir())


def test_awkward_photos_read_upright_rgb_uint8(tmp_path) -> None:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    Image.fromarray(rgb[..., 0]).save(tmp_path / "grey.png")
    rgba = np.concatenate([rgb, np.full((40, 60, 1), 0, np.uint8)], -1)
    Image.fromarray(rgba).save(tmp_path / "clear.png")
    deep = rgb[..., 1].astype(np.uint16) * 257
    Image.fromarray(deep).save(tmp_path / "deep.png")
    exif = Image.Exif()
    exif[0x0112] = 6  # rotated 90 degrees clockwise for display
    Image.fromarray(rgb).save(tmp_path / "turned.jpg", exif=exif, quality=95)
    assert np.array_equal(read_photo(tmp_path / "rgb.png").image, rgb)
    grey = read_photo(tmp_path / "grey.png").image
    assert grey.shape == (40, 60, 3) and np.array_equal(grey[..., 2], rgb[..., 0])
    assert (read_photo(tmp_path / "clear.png").image == 255).all()  # transparent -> white
    assert np.array_equal(read_photo(tmp_path / "deep.png").image[..., 0], rgb[..., 1])
    turned = read_photo(tmp_path / "turned.jpg")
    assert turned.image.shape == (60, 40, 3) and any("EXIF" in n for n in turned.notes)
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    with pytest.raises(PhotoError, match=r"bad\.png"):
        read_photo(tmp_path / "bad.png")
    small, s = fitting_image(np.zeros((3000, 1500, 3), np.uint8), 1000)
    assert small.shape == (1000, 500, 3) and s == pytest.approx(1 / 3)


def test_downsample_and_blend_have_their_closed_forms() -> None:
    partial = np.arange(16 * 16 * 1, dtype=np.float64).reshape(16, 16, 1)
    known = np.zeros((16, 16), bool)
    known[:4, :4] = True
    known[4:8, :3] = True  # 12 of 16 sub-texels of the next texel: 0.75, known
    known[8:12, :2] = True  # 8 of 16: not known
    lo, lo_known = downsample_partial(partial, known, 4)
    assert lo_known[0, 0] and lo_known[1, 0] and not lo_known[2, 0]
    assert lo[0, 0, 0] == pytest.approx(partial[:4, :4].mean())
    assert lo[1, 0, 0] == pytest.approx(partial[4:8, :3].mean())
    photo = np.ones((32, 32, 1))
    completion = np.zeros((32, 32, 1))
    mask = np.zeros((32, 32), bool)
    mask[:, :16] = True
    out = blend_texture(photo, mask, completion, band_px=4.0)
    assert out[0, 0, 0] == 1.0 and out[0, 16, 0] == 0.0  # photo deep inside, completion outside
    ramp = out[0, 12:16, 0]
    assert np.all(np.diff(ramp) < 0) and 0 < ramp[-1] < ramp[0] <= 1  # no step at the edge


def test_turned_camera_equals_a_camera_orbiting_the_head() -> None:
    centre = np.array([0.0, 0.1, 0.05])
    cam = Camera.look_at(tuple(centre + np.array([0, 0, 0.6])), tuple(centre))
    a = np.radians(30.0)
    orbit = Camera.look_at(tuple(centre + 0.6 * np.array([-np.sin(a), 0, np.cos(a)])),
                           tuple(centre))  # fmt: skip
    points = centre + np.random.default_rng(0).normal(0, 0.05, (10, 3))
    assert np.allclose(turned_camera(cam, centre, 30.0).project(points), orbit.project(points),
                       atol=1e-6)  # fmt: skip


def test_paint_holes_paints_enclosed_gaps_only() -> None:
    from relightify.reconstruct.views import paint_holes

    yy, xx = np.mgrid[:40, :40]
    r = np.hypot(yy - 20, xx - 20)
    covered = (r < 15) & (r >= 5)  # a ring: its inside (r < 5) is a hole
    covered[18:22, 30:] = False  # a notch cut to the image edge: open, not a hole
    image = np.random.default_rng(0).uniform(0.2, 1.0, (40, 40, 3)).astype(np.float32)
    out = paint_holes(image, covered, 0.03)
    hole = r < 5
    assert np.all(out[hole] == np.float32(0.03))
    assert np.array_equal(out[~hole], image[~hole])  # silhouette, notch and outside kept


def test_preview_camera_frames_the_head_from_any_distance() -> None:
    """The preview's square camera keeps the fitted camera's orientation and distance and
    holds the whole head, which fills the frame alike at 0.5 m and at 5 m."""
    from relightify.reconstruct.views import square_camera

    _, mesh, _ = synthetic_face(FaceModel.default(), SIZE, yaw_deg=0.0)
    centre = mesh.vertices.mean(0)
    radius = float(np.linalg.norm(mesh.vertices - centre, axis=1).max())
    heights = []
    for distance in (0.5, 1.5, 5.0):
        eye = tuple(centre + np.array([0.05, 0.02, distance]))
        fitted = Camera.look_at(eye, tuple(centre + 0.01), fov_x_deg=30.0, width=300, height=200)
        cam = square_camera(fitted, centre, 128, radius)
        assert np.allclose(cam.R, fitted.R)
        assert np.isclose(
            np.linalg.norm(cam.centre - centre), np.linalg.norm(fitted.centre - centre)
        )
        px = cam.project(mesh.vertices)
        assert px.min() > 0 and px.max() < 128  # the whole head is in the frame
        assert np.allclose(cam.project(centre[None])[0], 64.0)  # aimed at the head's centre
        heights.append(np.ptp(px[:, 1]) / 128)
    assert min(heights) > 0.6 and max(heights) - min(heights) < 0.05, heights


def test_frontal_views_paint_the_eye_sockets_and_mouth(scene) -> None:
    """The face mesh has holes (eye sockets, mouth, nostrils); a textured view with ``holes``
    paints what is seen through them and nothing else, one without shows the background."""
    from relightify.reconstruct.views import textured_view

    mesh = scene["mesh"]
    centre = mesh.vertices.mean(0)
    cam = Camera.look_at(tuple(centre + np.array([0.0, 0.0, 0.6])), tuple(centre), fov_x_deg=28.0,
                         width=SIZE, height=SIZE)  # fmt: skip
    texture = np.full((64, 64, 3), 0.6, np.float32)
    plain = textured_view(mesh, texture, cam, 1.0)
    painted = textured_view(mesh, texture, cam, 1.0, holes=0.03)
    changed = np.any(plain != painted, -1)
    assert changed.sum() > 20  # the sockets and the mouth are seen through
    assert np.all(plain[changed] == 1.0) and np.all(painted[changed] == np.float32(0.03))
    covered = geometry_buffers(mesh, cam).covered
    assert not np.any(changed & covered)  # no surface pixel is painted


def test_albedo_detail_takes_the_photos_detail_and_not_its_shading() -> None:
    from relightify.reconstruct.albedo import albedo_detail
    from uvmaps.conventions import linear_to_srgb

    n = 64
    rng = np.random.default_rng(1)
    yy, xx = np.indices((n, n))
    checker = 1.0 + 0.2 * np.where((yy + xx) % 2 == 0, 1.0, -1.0)
    known = np.zeros((n, n), bool)
    known[:, : n // 2] = True
    # The model's albedo right and the shading constant: nothing to add (exact, any sigma).
    albedo = rng.uniform(0.1, 0.6, (n, n, 3)) * checker[..., None]
    gain = albedo_detail(linear_to_srgb(0.5 * albedo), linear_to_srgb(albedo), known, 3.0, 1.0)
    assert np.allclose(gain, 1.0, atol=1e-4)
    # The model knows only a flat albedo; the photo shows a fine checker under a shading ramp
    # (x1 to x2 across the observed half): the gain is the checker, without the ramp.
    ramp = np.linspace(1.0, 2.0, n)[None, :, None]
    photo = linear_to_srgb(np.clip(0.3 * checker[..., None] * ramp, 0, 1))
    flat = linear_to_srgb(np.full((n, n, 3), 0.4))
    gain = albedo_detail(photo, flat, known, 3.0, band_px=1.0)
    inner = (slice(8, n - 8), slice(8, n // 2 - 8))
    assert np.allclose(gain[inner], checker[inner][..., None], atol=0.01)
    assert np.allclose(gain[:, n // 2 + 1 :], 1.0)  # hidden: the model's albedo as it is
    # A highlight ten times the skin is not albedo: the gain stops at the clip.
    spot = np.full((n, n, 3), 0.05)
    spot[30:33, 10:13] = 0.5
    gain = albedo_detail(linear_to_srgb(spot), flat, known, 3.0, 1.0, clip=2.0)
    assert gain.max() == pytest.approx(2.0) and gain.min() >= 0.5


def test_sh_shading_recovers_a_distant_light_on_the_normals() -> None:
    from relightify.reconstruct.albedo import albedo_detail, sh_shading
    from relightify.spherical_harmonics import sh_basis
    from uvmaps.conventions import linear_to_srgb

    n = 48
    rng = np.random.default_rng(2)
    # A hemisphere of normals facing +z, its albedo a random texture, under an order-2 light.
    yy, xx = (np.indices((n, n)) + 0.5) / n * 1.8 - 0.9
    z = np.sqrt(np.clip(1.0 - xx**2 - yy**2, 0.05, None))
    normals = np.stack([xx, yy, z], -1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    light = np.array([0.6, 0.2, 0.25, 0.3, 0.05, -0.04, 0.03, 0.02, 0.01])[:, None] * [1, 0.9, 0.8]
    shading = sh_basis(normals) @ light
    albedo = rng.uniform(0.2, 0.6, (n, n, 3))
    photo = linear_to_srgb(albedo * shading)
    known = np.ones((n, n), bool)
    known[:, :8] = False
    estimate = sh_shading(photo, linear_to_srgb(albedo), normals, known)
    np.testing.assert_allclose(estimate, shading, rtol=1e-3)  # hidden texels too: the same light
    # With that shading divided out, a flat model albedo takes the texture's albedo pattern
    # (its local mean the model's): no light left in it, whatever sigma.
    flat = linear_to_srgb(np.full((n, n, 3), 0.4))
    gain = albedo_detail(photo, flat, known, 40.0, 1.0, clip=4.0, shading=estimate)
    inner = (slice(4, -4), slice(14, -4))
    ratio = gain[inner] / (albedo[inner] / albedo[known].mean(0))
    assert np.allclose(ratio, ratio.mean((0, 1)), rtol=0.05)


@pytest.mark.parametrize(
    ("field", "value", "flag"),
    [("albedo_detail_sigma", 0.0, "sigma"), ("albedo_detail_clip", 0.5, "clip")],
)
def test_bad_albedo_detail_options_are_refused_naming_them(tmp_path, field, value, flag) -> None:
    from dataclasses import replace

    from relightify.reconstruct.pipeline import ReconstructConfig, check_config

    with pytest.raises(ValueError, match=f"^--albedo-detail-{flag} must"):
        check_config(replace(ReconstructConfig(), **{field: value}), tmp_path / "out")
    assert not (tmp_path / "out").exists()
