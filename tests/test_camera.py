"""Camera renders and buffers; the UV bake's camera view against the unwrapped camera image."""

from __future__ import annotations

import numpy as np
import pytest

from datagen.camera import Camera, render_camera
from datagen.mesh import MeshData, uv_sphere
from datagen.uv_bake import BakeSettings, SkinMaps, render_uv
from datagen.uv_raster import rasterize_uv


@pytest.fixture(scope="module")
def sphere() -> MeshData:
    return uv_sphere(0.1, rows=32, cols=64)


def _textured_maps(res: int) -> SkinMaps:
    yy, xx = np.mgrid[:res, :res] / res
    ad = np.stack([0.3 + 0.4 * xx, 0.5 + 0.0 * xx, 0.2 + 0.5 * yy], -1).astype(np.float32)
    maps = SkinMaps.constant(res, 0.5, specular=0.3)
    maps.diffuse_albedo[:] = ad
    return maps


def _window_env() -> np.ndarray:
    env = np.zeros((64, 128, 3), np.float32)
    env[:32] = 1.0
    env[10:20, 60:75] = 20.0  # a window in front of the face, above the horizon
    return env


def test_buffers_agree_with_projection(sphere: MeshData) -> None:
    """Front vertices project (OpenCV K, R, t) to pixels whose ray hits them, at their depth;
    an off-centre principal point moves the image accordingly."""
    for cx_shift in (0.0, 17.0):
        cam = Camera.look_at((0.05, 0.1, 0.5), fov_x_deg=30, width=96, height=80)
        cam.K[0, 2] += cx_shift
        render = render_camera(sphere, _textured_maps(16), _window_env(), cam, spp=1)
        front = sphere.vertices[
            (sphere.vertices @ (cam.centre / np.linalg.norm(cam.centre))) > 0.09
        ]
        px = cam.project(front)
        cols, rows = np.floor(px).astype(int).T
        inside = (cols >= 0) & (cols < cam.width) & (rows >= 0) & (rows < cam.height)
        assert inside.sum() > 5
        depth = front @ cam.R[2] + cam.t[2]
        hit_depth = render.depth[rows[inside], cols[inside]]
        # A pixel is ~1.2 mm wide at this distance; the sphere is smooth there.
        assert np.abs(hit_depth - depth[inside]).max() < 3e-3


def test_project_and_ray_directions_agree_with_the_sensor(sphere: MeshData) -> None:
    """project_with_depth is project plus the depth buffer's z; ray_directions inverts it and
    equals the direction of the ray Mitsuba's sensor traces through the same pixel."""
    from mitsuba_backend import load_mitsuba

    mi = load_mitsuba()
    cam = Camera.look_at((0.05, 0.1, 0.5), (0.0, 0.01, 0.0), fov_x_deg=30, width=96, height=80)
    cam.K[0, 2] += 17.0  # an off-centre principal point
    points = sphere.vertices
    pixels, depth = cam.project_with_depth(points)
    np.testing.assert_array_equal(pixels, cam.project(points))
    np.testing.assert_allclose(depth, points @ cam.R[2] + cam.t[2], rtol=0, atol=1e-12)
    towards = points - cam.centre
    towards /= np.linalg.norm(towards, axis=1, keepdims=True)
    np.testing.assert_allclose(cam.ray_directions(pixels), towards, rtol=0, atol=1e-12)
    # Pixel (i, j) has its centre at (i + 0.5, j + 0.5), as in ray_buffers.
    grid = np.stack(np.meshgrid(np.arange(0, 96, 7), np.arange(0, 80, 9)), -1).reshape(-1, 2)
    centres = grid + 0.5
    sensor = mi.load_dict({"type": "scene", "sensor": cam.sensor(1)}).sensors()[0]
    film_pos = (centres / [cam.width, cam.height]).astype(np.float32)
    ray, _ = sensor.sample_ray(
        0.0, 0.5, mi.Point2f(film_pos[:, 0], film_pos[:, 1]), mi.Point2f(0.5, 0.5)
    )
    # Mitsuba starts the ray at the near clip plane, on the line from the camera centre.
    offset = np.asarray(ray.o).T - cam.centre
    assert np.abs(np.cross(offset, cam.ray_directions(centres))).max() < 1e-6
    np.testing.assert_allclose(np.asarray(ray.d).T, cam.ray_directions(centres), atol=1e-5)
    np.testing.assert_allclose(cam.project(cam.centre + np.asarray(ray.d).T), centres, atol=1e-3)


def test_misses_are_marked(sphere: MeshData) -> None:
    cam = Camera.look_at((0.0, 0.0, 0.6), fov_x_deg=40, width=64, height=64)
    render = render_camera(sphere, _textured_maps(16), _window_env(), cam, spp=1)
    assert render.triangle[0, 0] == -1 and np.isinf(render.depth[0, 0])
    assert render.triangle[32, 32] >= 0 and np.isfinite(render.depth[32, 32])
    # The centre pixel looks at the sphere's front pole: u = 0.5 (+Z), v = 0.5 (equator).
    assert np.allclose(render.uv[32, 32], [0.5, 0.5], atol=0.02)
    # Background pixels show the environment (mean of the sky band is 1, ground 0).
    assert render.image[0, 0].max() > 0.5 and render.image[-1, 0].max() < 1e-6


def test_camera_view_bake_matches_unwrapped_camera_render(sphere: MeshData) -> None:
    """The bake with view='camera' equals the camera image at the visible texels."""
    res = 64
    maps = _textured_maps(res)
    env = _window_env()
    cam = Camera.look_at((0.1, 0.05, 0.6), fov_x_deg=25, width=128, height=128)
    render = render_camera(sphere, maps, env, cam, spp=256, max_depth=3, seed=1)
    settings = BakeSettings(spp=256, max_depth=3, view="camera", camera_position=tuple(cam.centre))
    bake = render_uv(sphere, maps, env, settings=settings)
    face_mask = rasterize_uv(sphere, res).face_mask
    uv = render.uv[render.covered]
    col = np.clip((uv[:, 0] * res).astype(int), 0, res - 1)
    row = np.clip(((1.0 - uv[:, 1]) * res).astype(int), 0, res - 1)
    keep = face_mask[row, col]
    ratio = render.image[render.covered][keep].sum(0) / bake[row, col][keep].sum(0)
    assert np.allclose(ratio, 1.0, atol=0.01), ratio
