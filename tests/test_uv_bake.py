"""The UV-space renderer against closed forms, its camera view against camera renders."""

from __future__ import annotations

import numpy as np
import pytest

from datagen.mesh import MeshData, uv_sphere
from datagen.uv_bake import BakeSettings, RenderInputError, SkinMaps, UVBaker, render_uv
from datagen.uv_raster import rasterize_uv
from envmaps.latlong import directions, solid_angles
from tests.helpers import bump_shadowing, ggx_directional_albedo, mirrored_planes

ALBEDO = (0.2, 0.5, 0.8)


@pytest.fixture(scope="module")
def sphere() -> MeshData:
    return uv_sphere(0.1, rows=32, cols=64)


def sky_only(h: int = 64) -> np.ndarray:
    env = np.zeros((h, 2 * h, 3), np.float32)
    env[: h // 2] = 1.0
    return env


def test_white_furnace(sphere: MeshData) -> None:
    """Unit constant environment, diffuse albedo a, closed convex mesh: radiance = a."""
    env = np.ones((16, 32, 3), np.float32)
    out = render_uv(sphere, SkinMaps.constant(32, ALBEDO), env, settings=BakeSettings(spp=64))
    mask = rasterize_uv(sphere, 32).face_mask
    mean = out[mask].mean(0)
    assert np.allclose(mean, ALBEDO, rtol=0.01), mean
    assert (out[~mask] == 0).all()


def test_sky_on_diffuse_sphere_matches_closed_form(sphere: MeshData) -> None:
    """Upper-hemisphere sky of radiance 1: E = pi (1 + n_y) / 2, so L = a (1 + n_y) / 2."""
    res = 32
    out = render_uv(
        sphere, SkinMaps.constant(res, ALBEDO), sky_only(), settings=BakeSettings(spp=256)
    )
    ras = rasterize_uv(sphere, res)
    m = ras.face_mask
    expected = np.asarray(ALBEDO) * (1.0 + ras.normal[m][:, 1:2]) / 2.0
    err = out[m] - expected
    assert np.abs(err.mean(0)).max() < 0.005  # no bias
    assert np.abs(err).mean() < 0.02  # per-texel noise at 256 spp


def test_specular_lobe_matches_ggx_integral(sphere: MeshData) -> None:
    """Ad = 0, As = 1, unit environment, seen head-on: the GGX lobe's directional albedo."""
    res = 16
    maps = SkinMaps.constant(res, 0.0, specular=1.0)
    env = np.ones((16, 32, 3), np.float32)
    settings = BakeSettings(spp=128, max_depth=2, roughness=0.35)
    out = render_uv(sphere, maps, env, settings=settings)
    mask = rasterize_uv(sphere, res).face_mask
    assert np.isclose(out[mask].mean(), ggx_directional_albedo(0.35), rtol=0.01)


def _expected_planar(env: np.ndarray, n_shading: np.ndarray, albedo: float) -> float:
    """a / pi * integral of L(w) max(0, w.n') G(w) over the front of the plane z = 0, where G
    is the bump-terminator shadowing of the normal-map adapter (numeric integral)."""
    h = env.shape[0]
    d = directions(h, 2 * h).reshape(-1, 3)
    dw = solid_angles(h, 2 * h).ravel()
    front = d[:, 2] > 0  # the normalmap adapter also rejects directions behind the surface
    cos = np.clip(d @ n_shading, 0.0, None)
    shadow = bump_shadowing(d[:, 2], float(n_shading[2]))
    return albedo / np.pi * float(np.sum(env[..., 0].ravel() * cos * shadow * front * dw))


@pytest.mark.parametrize("channel", ["red", "green"])
def test_normal_map_on_mirrored_islands(channel: str) -> None:
    """Tangent-space normals tilted along +X (red) or +Y (green, towards increasing v) shade
    both UV islands, normal and mirrored, as the closed-form integral for the world normal."""
    mesh = mirrored_planes()
    res, tilt = 64, np.radians(30.0)
    ras = rasterize_uv(mesh, res)
    maps = SkinMaps.constant(res, 0.5)
    local = np.array(
        [np.sin(tilt), 0, np.cos(tilt)] if channel == "red" else [0, np.sin(tilt), np.cos(tilt)]
    )
    maps.normals[:] = local
    h = 128
    env = np.zeros((h, 2 * h, 3), np.float32)
    if channel == "red":
        env[:, :h] = 1.0  # the +X half of the sphere of directions (u < 0.5)
    else:
        env[: h // 2] = 1.0  # the sky
    out = render_uv(mesh, maps, env, settings=BakeSettings(spp=256, max_depth=2))
    for island, sign in ((ras.handedness > 0, 1.0), (ras.handedness < 0, -1.0)):
        island &= ras.face_mask
        world = local[0] * ras.tangent[island][0] + local[1] * ras.bitangent[island][0]
        world = world + local[2] * np.array([0.0, 0.0, 1.0])
        assert np.allclose(ras.tangent[island][0], [sign, 0, 0], atol=1e-6)
        expected = _expected_planar(env, world, 0.5)
        assert np.isclose(out[island].mean(), expected, rtol=0.02), (island.sum(), expected)


def test_rotating_the_environment_rotates_the_shading(sphere: MeshData) -> None:
    """On the UV sphere u = phi / 2pi, and a rotation by +90 degrees about +Y maps phi to
    phi + 90: the bake under the rotated map is the bake shifted by a quarter of the width."""
    res = 64
    env = np.full((64, 128, 3), 0.05, np.float32)
    env[16:40, 40:56] = 8.0  # a bright window
    maps = SkinMaps.constant(res, 0.6)
    settings = BakeSettings(spp=128, max_depth=2)
    base = render_uv(sphere, maps, env, settings=settings)
    turned = render_uv(sphere, maps, env, rotation_deg=90.0, settings=settings)
    band = slice(8, -8)
    forward = np.abs(np.roll(base, res // 4, axis=1)[band] - turned[band]).mean()
    backward = np.abs(np.roll(base, -res // 4, axis=1)[band] - turned[band]).mean()
    assert forward < 0.2 * backward
    assert forward < 0.03 * turned[band].mean() + 0.01


def test_exposure_scales_linearly(sphere: MeshData) -> None:
    maps = SkinMaps.constant(16, ALBEDO)
    env = sky_only(16)
    one = render_uv(sphere, maps, env, settings=BakeSettings(spp=16, seed=3))
    two = render_uv(sphere, maps, env, exposure=2.0, settings=BakeSettings(spp=16, seed=3))
    assert np.allclose(two, 2.0 * one, rtol=1e-5, atol=1e-7)


def test_deterministic_per_seed(sphere: MeshData) -> None:
    maps = SkinMaps.constant(16, ALBEDO)
    env = sky_only(16)
    a = render_uv(sphere, maps, env, settings=BakeSettings(spp=8, seed=1))
    b = render_uv(sphere, maps, env, settings=BakeSettings(spp=8, seed=1))
    c = render_uv(sphere, maps, env, settings=BakeSettings(spp=8, seed=2))
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a, c)


def test_passes_give_the_same_estimate(sphere: MeshData) -> None:
    """Splitting the samples into several kernel launches (bounded memory) changes only noise."""
    maps = SkinMaps.constant(16, ALBEDO)
    env = np.ones((16, 32, 3), np.float32)
    one = render_uv(sphere, maps, env, settings=BakeSettings(spp=32))
    split = render_uv(sphere, maps, env, settings=BakeSettings(spp=32, max_lanes=300))
    mask = rasterize_uv(sphere, 16).face_mask
    assert np.allclose(one[mask].mean(0), split[mask].mean(0), rtol=0.02)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda m, e: (m, e * np.nan), "NaN|finite"),
        (lambda m, e: (m, e - 2.0), "negative"),
        (lambda m, e: (m, e[:, :10]), "2:1|aspect|width"),
        (lambda m, e: (SkinMaps(m.diffuse_albedo[:8], m.specular_albedo, m.normals), e), "size"),
        (
            lambda m, e: (SkinMaps(m.diffuse_albedo[..., :2], m.specular_albedo, m.normals), e),
            r"\(H, W, 3\)",
        ),
        (
            lambda m, e: (SkinMaps(m.diffuse_albedo, m.specular_albedo, m.normals * 0), e),
            "zero normals",
        ),
        (
            lambda m, e: (SkinMaps(m.diffuse_albedo + 3, m.specular_albedo, m.normals), e),
            r"\[0.0, 1.0\]",
        ),
    ],
)
def test_bad_inputs_are_named(sphere: MeshData, change, message: str) -> None:
    maps, env = change(SkinMaps.constant(16, 0.5), np.ones((8, 16, 3), np.float32))
    with pytest.raises(RenderInputError, match=message):
        render_uv(sphere, maps, env)


def test_mesh_without_uv_is_refused(sphere: MeshData) -> None:
    bare = MeshData(sphere.vertices, sphere.faces, None)
    with pytest.raises(RenderInputError, match="no UV"):
        render_uv(bare, SkinMaps.constant(8, 0.5), np.ones((8, 16, 3), np.float32))


def test_bad_settings_are_named(sphere: MeshData) -> None:
    env = np.ones((8, 16, 3), np.float32)
    with pytest.raises(RenderInputError, match="spp"):
        render_uv(sphere, SkinMaps.constant(8, 0.5), env, settings=BakeSettings(spp=0))
    with pytest.raises(RenderInputError, match="camera_position"):
        render_uv(sphere, SkinMaps.constant(8, 0.5), env, settings=BakeSettings(view="camera"))


def test_baker_reuse_gives_the_same_bytes_as_fresh_bakes() -> None:
    """Swapping subject and lighting in place (kernel reuse) changes nothing in the result."""
    res = 16
    rng = np.random.default_rng(0)
    envs = [rng.random((8, 16, 3)).astype(np.float32) * 2 for _ in range(2)]
    meshes = [uv_sphere(0.1 + 0.02 * i, rows=8, cols=16) for i in range(2)]
    maps = []
    for _ in range(2):
        m = SkinMaps.constant(res, tuple(rng.uniform(0.2, 0.8, 3)), specular=0.3)
        m.normals[:] = [0.1, -0.2, 0.97]
        m.normals /= np.linalg.norm(m.normals, axis=-1, keepdims=True)
        maps.append(m)
    settings = BakeSettings(spp=4, max_depth=3, seed=7)
    baker = None
    for mesh, m in zip(meshes, maps, strict=True):
        if baker is None:
            baker = UVBaker(mesh, m, envs[0], max_depth=3)
        else:
            baker.set_subject(mesh, m)
        for j, env in enumerate(envs):
            baker.set_lighting(env, rotation_deg=37.0 * (j + 1), exposure=1.5)
            fresh = render_uv(mesh, m, env, rotation_deg=37.0 * (j + 1), exposure=1.5,
                              settings=settings)  # fmt: skip
            assert baker.bake(settings).tobytes() == fresh.tobytes()
