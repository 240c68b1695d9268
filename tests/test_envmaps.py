"""Tests of envmaps: file round trips, validation, the lat-long convention against Mitsuba,
the sampling helpers, the procedural sources and the shipped maps (tiny sizes)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

import envmaps
from envmaps import (
    EnvmapError,
    direction_from_angles,
    direction_to_pixel,
    direction_to_uv,
    directions,
    irradiance,
    list_envmaps,
    mean_radiance,
    normalise_exposure,
    read_envmap,
    read_hdr,
    rotate_envmap,
    sample_exposure,
    sample_rotation,
    solid_angles,
    splat_disc,
    to_mitsuba_rows,
    validate_envmap,
    write_envmap,
    write_hdr,
)
from envmaps.io import float_to_rgbe, rgbe_to_float
from envmaps.sources import Softbox, blackbody_rgb, cie_overcast, overcast_sky, studio

SHIPPED = Path(envmaps.__file__).resolve().parent


def _random_map(h: int = 8, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.lognormal(0.0, 1.5, (h, 2 * h, 3)).astype(np.float32)


@pytest.fixture(scope="module")
def mi():
    from mitsuba_backend import load_mitsuba

    return load_mitsuba()


def _eval_emitter(mi, emitter, d: np.ndarray) -> np.ndarray:
    """Radiance an infinite emitter sends from world directions d (N, 3): (N, 3)."""
    import drjit as dr

    d = np.ascontiguousarray(d.reshape(-1, 3), dtype=np.float32)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = mi.Vector3f(-d[:, 0], -d[:, 1], -d[:, 2])
    return np.asarray(emitter.eval(si), dtype=np.float64).T


# --------------------------------------------------------------------------------------------
# Files


def test_exr_round_trip_float32_and_half(tmp_path):
    data = _random_map()
    write_envmap(tmp_path / "full.exr", data, half=False)
    np.testing.assert_array_equal(read_envmap(tmp_path / "full.exr"), data)
    write_envmap(tmp_path / "half.exr", data)  # float16 by default
    np.testing.assert_array_equal(
        read_envmap(tmp_path / "half.exr"), data.astype(np.float16).astype(np.float32)
    )


def test_exr_alpha_is_dropped(tmp_path):
    from uvmaps.image_io import write_exr

    rgba = np.concatenate([_random_map(), np.full((8, 16, 1), 0.5, np.float32)], axis=-1)
    write_exr(tmp_path / "rgba.exr", rgba)
    np.testing.assert_array_equal(read_envmap(tmp_path / "rgba.exr"), rgba[..., :3])


def test_rgbe_pixel_encoding_known_values():
    # 1.0 = 0.5 * 2^1: mantissas 128, 64, 32 and exponent 1 + 128.
    np.testing.assert_array_equal(float_to_rgbe(np.array([1.0, 0.5, 0.25])), [128, 64, 32, 129])
    # Decoding centres each mantissa step: (m + 0.5) * 2^(e - 136).
    decoded = rgbe_to_float(np.array([128, 64, 32, 129]))
    np.testing.assert_array_equal(decoded, np.array([128.5, 64.5, 32.5]) / 128)
    np.testing.assert_array_equal(rgbe_to_float(np.array([9, 9, 9, 0])), [0, 0, 0])
    np.testing.assert_array_equal(float_to_rgbe(np.zeros(3)), [0, 0, 0, 0])


def _assert_rgbe_close(actual: np.ndarray, expected: np.ndarray) -> None:
    # RGBE keeps 8 bits of mantissa relative to each pixel's largest component.
    scale = np.maximum(expected.max(axis=-1, keepdims=True), 1e-30)
    assert np.all(np.abs(actual - expected) <= scale / 128)


def test_hdr_round_trip_with_runs_and_black(tmp_path):
    data = _random_map(16)
    data[3, 4:25] = data[3, 4]  # a long run, encoded as repeats
    data[5] = 0.0
    write_envmap(tmp_path / "map.hdr", data)
    back = read_envmap(tmp_path / "map.hdr")
    _assert_rgbe_close(back, data)
    assert np.all(back[5] == 0)
    np.testing.assert_allclose(back.mean(), data.mean(), rtol=0.01)


def test_hdr_agrees_with_mitsubas_reader_and_writer(tmp_path, mi):
    data = _random_map(16, seed=3)
    write_hdr(tmp_path / "ours.hdr", data)
    # Mitsuba's reader omits the half-unit mantissa offset: allow one extra step.
    theirs = np.asarray(mi.Bitmap(str(tmp_path / "ours.hdr")), dtype=np.float32)
    _assert_rgbe_close(theirs, data)
    mi.Bitmap(data).write(str(tmp_path / "theirs.hdr"))
    _assert_rgbe_close(read_hdr(tmp_path / "theirs.hdr"), data)


def _hand_written_hdr(path: Path, pixels: np.ndarray, resolution: str, extra: str = "") -> None:
    header = f"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n{extra}\n{resolution}\n".encode()
    path.write_bytes(header + pixels.astype(np.uint8).tobytes())


def test_hdr_flat_old_rle_exposure_and_orientation(tmp_path):
    rgbe = np.array([[[128, 64, 32, 129], [1, 1, 1, 2], [0, 128, 0, 130]]])  # 1 repeat x2
    _hand_written_hdr(tmp_path / "old.hdr", rgbe, "-Y 1 +X 4", "EXPOSURE=2\n")
    got = read_hdr(tmp_path / "old.hdr")
    expected = rgbe_to_float(np.array([[128, 64, 32, 129]] * 3 + [[0, 128, 0, 130]])) / 2
    np.testing.assert_allclose(got[0], expected)
    flat = np.arange(2 * 3 * 4).reshape(2, 3, 4) + 10
    _hand_written_hdr(tmp_path / "up.hdr", flat, "+Y 2 -X 3")
    np.testing.assert_allclose(read_hdr(tmp_path / "up.hdr"), rgbe_to_float(flat)[::-1, ::-1])


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("garbage.exr", b"this is not an exr file at all", "not a readable EXR"),
        ("garbage.hdr", b"GIF89a\x00\x01", "not a Radiance HDR"),
        ("short.hdr", b"#?RADIANCE\n\n-Y 4 +X 8\n\x00\x01", "truncated"),
        ("sideways.hdr", b"#?RADIANCE\n\n+X 8 -Y 4\n", "unsupported resolution"),
        ("xyz.hdr", b"#?RADIANCE\nFORMAT=32-bit_rle_xyze\n\n-Y 1 +X 2\n", "pixel format"),
        ("map.png", b"\x89PNG", "unsupported file type"),
    ],
)
def test_unreadable_files_are_named(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(EnvmapError, match=message) as err:
        read_envmap(path)
    assert str(path) in str(err.value)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(EnvmapError, match="no such file") as err:
        read_envmap(tmp_path / "absent.exr")
    assert "absent.exr" in str(err.value)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda a: a.__setitem__((1, 2, 0), np.nan), "non-finite"),
        (lambda a: a.__setitem__((1, 2, 0), np.inf), "non-finite"),
        (lambda a: a.__setitem__((3, 1, 2), -0.5), "negative"),
    ],
)
def test_bad_values_in_a_file_are_named(tmp_path, edit, message):
    from uvmaps.image_io import write_exr  # bypasses write_envmap's own validation

    data = _random_map()
    edit(data)
    path = tmp_path / "bad.exr"
    write_exr(path, data)
    with pytest.raises(EnvmapError, match=message) as err:
        read_envmap(path)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(
    ("shape", "message"),
    [
        ((8, 8, 3), "width = 2 x height"),
        ((8, 24, 3), "width = 2 x height"),
        ((8, 16, 1), "3 colour channels"),
        ((8, 16, 2), "3 colour channels"),
        ((8, 16), r"\(H, W, 3\)"),
        ((0, 0, 3), "empty"),
    ],
)
def test_shape_validation(tmp_path, shape, message):
    with pytest.raises(EnvmapError, match=message):
        validate_envmap(np.ones(shape, np.float32), source="my_map")
    if len(shape) == 3 and shape[2] in (1, 3) and shape[0] > 0:
        from uvmaps.image_io import write_exr

        write_exr(tmp_path / "shape.exr", np.ones(shape, np.float32))
        with pytest.raises(EnvmapError, match=message) as err:
            read_envmap(tmp_path / "shape.exr")
        assert "shape.exr" in str(err.value)


def test_validate_names_its_source_and_drops_alpha():
    with pytest.raises(EnvmapError, match=r"^my_map: "):
        validate_envmap(-np.ones((4, 8, 3)), source="my_map")
    out = validate_envmap(np.ones((4, 8, 4), np.float64))
    assert out.shape == (4, 8, 3) and out.dtype == np.float32 and out.flags.c_contiguous


def test_write_refuses_invalid_maps_and_float16_overflow(tmp_path):
    with pytest.raises(EnvmapError, match="width = 2 x height"):
        write_envmap(tmp_path / "x.exr", np.ones((4, 4, 3)))
    with pytest.raises(EnvmapError, match="float16"):
        write_envmap(tmp_path / "x.exr", np.full((4, 8, 3), 1e6))
    write_envmap(tmp_path / "x.exr", np.full((4, 8, 3), 1e6), half=False)
    assert not (tmp_path / "y.exr").exists()


def test_list_envmaps(tmp_path):
    for name in ("b.exr", "a.HDR", "c.exr", ".a.tmp.exr", "notes.txt", "d.png"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "sub.exr").mkdir()
    assert [p.name for p in list_envmaps(tmp_path)] == ["a.HDR", "b.exr", "c.exr"]


def test_list_envmaps_errors_name_the_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "file.exr").write_bytes(b"")
    for folder, message in [
        (tmp_path / "empty", "contains no environment maps"),
        (tmp_path / "missing", "no such folder"),
        (tmp_path / "file.exr", "not a folder"),
    ]:
        with pytest.raises(EnvmapError, match=message) as err:
            list_envmaps(folder)
        assert str(folder) in str(err.value)


# --------------------------------------------------------------------------------------------
# The lat-long convention


def test_solid_angles_sum_to_4pi_and_hemispheres():
    for h in (1, 3, 8, 17):
        omega = solid_angles(h, 2 * h)
        assert omega.shape == (h, 2 * h)
        assert omega.sum() == pytest.approx(4 * np.pi, rel=1e-12)
    omega = solid_angles(8, 16)
    assert omega[:4].sum() == pytest.approx(2 * np.pi, rel=1e-12)  # upper hemisphere
    # A thin band's solid angle is close to sin(theta) dtheta dphi.
    theta = np.pi * (np.arange(64) + 0.5) / 64
    np.testing.assert_allclose(
        solid_angles(64, 128)[:, 0], np.sin(theta) * (np.pi / 64) * (2 * np.pi / 128), rtol=1e-3
    )


def test_directions_follow_mitsubas_layout():
    d = directions(8, 16)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0)
    assert d[0, 0, 1] > 0.9 and d[-1, 0, 1] < -0.9  # row 0 is up
    # On the equator rows: u = 0 looks to -Z, u = 0.25 to +X, u = 0.5 to +Z (texel edges).
    for u, expected in [(0.0, [0, 0, -1]), (0.25, [1, 0, 0]), (0.5, [0, 0, 1]), (0.75, [-1, 0, 0])]:
        col = round(u * 16)
        edge = (d[3, col - 1] + d[3, col % 16] + d[4, col - 1] + d[4, col % 16]) / 4
        np.testing.assert_allclose(edge / np.linalg.norm(edge), expected, atol=1e-12)
    np.testing.assert_allclose(direction_from_angles(0, 0), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(direction_from_angles(0, 90), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(direction_from_angles(90, 0), [0, 1, 0], atol=1e-12)


def test_direction_to_pixel_inverts_directions():
    h, w = 6, 12
    rows, cols = direction_to_pixel(directions(h, w) * 3.0, h, w)  # length does not matter
    np.testing.assert_array_equal(rows, np.repeat(np.arange(h)[:, None], w, axis=1))
    np.testing.assert_array_equal(cols, np.repeat(np.arange(w)[None, :], h, axis=0))
    u, v = direction_to_uv(np.array([[1.0, 0, 0], [0, 0, -1.0]]))
    np.testing.assert_allclose(u, [0.25, 0.5 - 0.5], atol=1e-12)  # -Z wraps to u = 0
    np.testing.assert_allclose(v, [0.5, 0.5])


def test_mitsuba_envmap_shows_our_layout(mi):
    data = _random_map(8)
    emitter = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(data)})
    h = 8
    # Mitsuba samples row r at theta = pi r / (H - 1); columns at our texel centres.
    theta = np.pi * np.arange(1, h - 1) / (h - 1)  # not the poles, where u is undefined
    phi = 2 * np.pi * (np.arange(2 * h) + 0.5) / (2 * h)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(t) * np.sin(p), np.cos(t), -np.sin(t) * np.cos(p)], axis=-1)
    got = _eval_emitter(mi, emitter, d).reshape(h - 2, 2 * h, 3)
    # float32 direction maths in Mitsuba shifts the interpolation weights by ~1e-6.
    tol = {"rtol": 1e-4, "atol": 2e-5 * float(data.max())}
    np.testing.assert_allclose(got, data[1:-1], **tol)
    # to_mitsuba_rows resamples so that Mitsuba's row r shows our map at its theta.
    resampled = to_mitsuba_rows(data)
    coord = theta / np.pi * h - 0.5
    for i, c in enumerate(coord):
        lo = int(np.floor(c))
        f = c - lo
        np.testing.assert_allclose(resampled[i + 1], (1 - f) * data[lo] + f * data[lo + 1], 1e-5)


@pytest.mark.parametrize("degrees", [22.5, 90.0, -37.0, 200.0])
def test_rotate_envmap_matches_mitsubas_to_world(mi, degrees):
    h = 8
    data = _random_map(h, seed=1)
    rotated = mi.load_dict(
        {
            "type": "envmap",
            "bitmap": mi.Bitmap(data),
            "to_world": mi.ScalarTransform4f().rotate([0, 1, 0], degrees),
        }
    )
    theta = np.pi * np.arange(1, h - 1) / (h - 1)  # Mitsuba's own rows: no vertical blending
    phi = 2 * np.pi * (np.arange(2 * h) + 0.5) / (2 * h)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(t) * np.sin(p), np.cos(t), -np.sin(t) * np.cos(p)], axis=-1)
    got = _eval_emitter(mi, rotated, d).reshape(h - 2, 2 * h, 3)
    # float32 direction maths in Mitsuba shifts the interpolation weights by ~1e-6; a wrong
    # sign or offset would be off by the texel-to-texel differences, of order 1.
    tol = {"rtol": 1e-4, "atol": 2e-5 * float(data.max())}
    np.testing.assert_allclose(rotate_envmap(data, degrees)[1:-1], got, **tol)


def test_rotation_group_properties():
    data = _random_map(8, seed=2)
    np.testing.assert_array_equal(rotate_envmap(data, 360.0), data)
    np.testing.assert_array_equal(rotate_envmap(data, 0.0), data)
    twice = rotate_envmap(rotate_envmap(data, 90.0), 90.0)
    np.testing.assert_array_equal(twice, rotate_envmap(data, 180.0))
    np.testing.assert_array_equal(rotate_envmap(data, -90.0), rotate_envmap(data, 270.0))
    # A fractional rotation blurs along u but keeps the mean radiance (periodic shift).
    assert mean_radiance(rotate_envmap(data, 10.0)) == pytest.approx(mean_radiance(data), 1e-6)


def test_rotation_moves_a_light_the_right_way():
    # A bright texel in front (+Z) rotated by +90 degrees about +Y goes to +X.
    data = np.zeros((8, 16, 3), np.float32)
    row, col = direction_to_pixel(np.array([0.0, 0.1, 1.0]), 8, 16)
    data[row, col] = 1.0
    rotated = rotate_envmap(data, 90.0)
    r, c = np.unravel_index(rotated[..., 0].argmax(), rotated.shape[:2])
    assert np.dot(directions(8, 16)[r, c], [1.0, 0.0, 0.0]) > 0.9


def test_irradiance_of_constant_and_overcast_skies():
    white = np.ones((32, 64, 3))
    np.testing.assert_allclose(irradiance(white, np.array([0.3, -1.0, 0.2])), np.pi, rtol=1e-3)
    normals = np.array([[0, 1.0, 0], [1.0, 0, 0]])
    assert irradiance(white, normals).shape == (2, 3)
    # CIE overcast: horizontal irradiance = integral of Lz (1 + 2 mu) / 3 mu dOmega = 7 pi Lz / 9.
    sky = cie_overcast(directions(64, 128)[..., 1], zenith=2.0)[..., None] * np.ones(3)
    e_up = irradiance(sky, np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(e_up, 7 * np.pi * 2.0 / 9, rtol=2e-3)
    np.testing.assert_allclose(irradiance(sky, np.array([0.0, -1.0, 0.0])), 0.0, atol=1e-12)


def test_normalise_exposure():
    data = _random_map(8) * 123.0
    out = normalise_exposure(data, target=2.0)
    assert mean_radiance(out) == pytest.approx(2.0, rel=1e-5)
    assert mean_radiance(normalise_exposure(rotate_envmap(data, 33.0))) == pytest.approx(1.0, 1e-5)
    # Mean radiance is (1 / 4 pi) of the luminance integral: 1 for a white sphere of radiance 1.
    assert mean_radiance(np.ones((4, 8, 3))) == pytest.approx(1.0, rel=1e-4)
    with pytest.raises(ValueError, match="all-black"):
        normalise_exposure(np.zeros((4, 8, 3)))


def test_sampling_is_uniform_deterministic_and_in_range():
    a = [sample_exposure(np.random.default_rng(7)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(0)
    values = np.array([sample_exposure(rng, -1.0, 1.0) for _ in range(4000)])
    assert values.min() >= 0.5 and values.max() <= 2.0
    logs = np.log2(values)  # uniform in stops: mean 0, variance 4 / 12
    assert abs(logs.mean()) < 0.05 and logs.var() == pytest.approx(1 / 3, rel=0.1)
    assert sample_exposure(rng, 2.0, 2.0) == 4.0
    with pytest.raises(ValueError):
        sample_exposure(rng, 1.0, -1.0)
    angles = np.array([sample_rotation(rng) for _ in range(4000)])
    assert angles.min() >= 0 and angles.max() < 360 and abs(angles.mean() - 180) < 8
    r1, r2 = np.random.default_rng(5), np.random.default_rng(5)
    assert [sample_rotation(r1) for _ in range(3)] == [sample_rotation(r2) for _ in range(3)]


def test_splat_conserves_power():
    h = 32
    sky = np.full((h, 2 * h, 3), 0.1)
    power = np.array([3.0, 2.0, 1.0])
    sun = direction_from_angles(20.0, 75.0)
    out = splat_disc(sky, sun, power, radius_deg=1.5 * 180 / h, upper_only=True)
    added = ((out - sky) * solid_angles(h, 2 * h)[..., None]).sum(axis=(0, 1))
    np.testing.assert_allclose(added, power, rtol=1e-5)
    # Seen from a surface facing the sun, the splat gives almost the sun's full power (the
    # cosine over a disc of radius r loses about r^2 / 6: 0.4% for this 8.4-degree disc).
    np.testing.assert_allclose(irradiance(out - sky, sun), power, rtol=1e-2)
    # A sun just above the horizon puts nothing below it.
    low = splat_disc(np.zeros_like(sky), direction_from_angles(1.0, 0.0), power, 10.0, True)
    assert np.all(low[directions(h, 2 * h)[..., 1] <= 0] == 0)
    # A radius below the texel size still lands in the texel of the direction.
    tiny = splat_disc(np.zeros_like(sky), sun, power, 0.01)
    r, c = direction_to_pixel(sun, h, 2 * h)
    assert tiny[r, c, 0] > 0 and np.count_nonzero(tiny[..., 0]) == 1


# --------------------------------------------------------------------------------------------
# Sources


def test_cie_overcast_formula_and_map():
    np.testing.assert_allclose(cie_overcast(np.array([1.0, 0.0, -0.5]), 3.0), [3.0, 1.0, 0.0])
    assert cie_overcast(np.array(1.0)) / cie_overcast(np.array(0.0)) == pytest.approx(3.0)
    h = 32
    sky = overcast_sky(h, zenith=1.0, kelvin=6500.0, ground_albedo=0.2)
    y = envmaps.luminance(sky)
    theta = np.pi * (np.arange(h) + 0.5) / h
    expected_ratio = (1 + 2 * np.cos(theta[0])) / (1 + 2 * np.cos(theta[h // 2 - 1]))
    assert y[0, 0] / y[h // 2 - 1, 0] == pytest.approx(expected_ratio, rel=1e-4)
    assert y[0, 0] == pytest.approx((1 + 2 * np.cos(theta[0])) / 3, rel=1e-3)  # unit luminance
    # Ground: albedo x E_h / pi, E_h = 7 pi Lz / 9 for the CIE sky.
    assert y[-1, 0] == pytest.approx(0.2 * 7 / 9, rel=5e-3)


def test_blackbody_colours():
    warm, white = blackbody_rgb(2700), blackbody_rgb(6500)
    assert warm[0] > warm[1] > warm[2] > 0
    assert np.ptp(white) < 0.1  # close to the D65 white point
    for rgb in (warm, white):
        assert envmaps.luminance(rgb) == pytest.approx(1.0)


def test_softbox_solid_angle():
    # A gnomonic rectangle of half-angles a, b subtends 4 asin(sin a sin b) steradians.
    box = Softbox(20.0, 30.0, 40.0, 30.0, radiance=1.0, kelvin=6500.0, falloff=0.0)
    envmap = studio(64, [box], floor_albedo=0.0, wall_albedo=0.0)
    power = (envmaps.luminance(envmap) * solid_angles(64, 128)).sum()
    a, b = np.radians(20.0), np.radians(15.0)
    assert power == pytest.approx(4 * np.arcsin(np.sin(a) * np.sin(b)), rel=0.02)
    r, c = direction_to_pixel(direction_from_angles(20.0, 30.0), 64, 128)
    assert envmaps.luminance(envmap[r, c]) == pytest.approx(1.0, rel=1e-6)


def test_interior_is_valid_and_seeded():
    from envmaps.generate import _cool_room, _warm_room
    from envmaps.sources import interior

    maps = [
        interior(8, _warm_room(1, np.random.default_rng(s)), np.random.default_rng(s))
        for s in (1, 1, 2)
    ]
    for m in maps:
        validate_envmap(m)
    np.testing.assert_array_equal(maps[0], maps[1])
    assert not np.array_equal(maps[0], maps[2])
    validate_envmap(interior(8, _cool_room(3, np.random.default_rng(0)), np.random.default_rng(0)))


def test_sunsky_bake_keeps_the_sun_power(mi):
    from envmaps.sunsky import bake_sunsky, evaluate_emitter, sun_power, sunsky_emitter

    elevation, azimuth = 40.0, 110.0
    power = sun_power(elevation, azimuth, 4.0)
    # Independent estimate: plain midpoint quadrature over a cone twice the sun's size.
    sun = direction_from_angles(elevation, azimuth)
    half = np.radians(0.5338)
    t1 = np.cross([0.0, 1.0, 0.0], sun)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(sun, t1)
    x = (np.arange(200) + 0.5) / 200 * 2 - 1
    gx, gy = [g.ravel() * half for g in np.meshgrid(x, x)]
    d = sun + gx[:, None] * t1 + gy[:, None] * t2
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    emitter = sunsky_emitter(elevation, azimuth, 4.0, sky_scale=0.0)
    cell = (2 * half / 200) ** 2  # small-angle solid angle of a grid cell
    brute = evaluate_emitter(emitter, d).sum(axis=0) * cell
    np.testing.assert_allclose(power, brute, rtol=0.02)

    h = 16
    envmap, info = bake_sunsky(h, elevation, azimuth, 4.0, albedo=0.2)
    validate_envmap(envmap)
    np.testing.assert_allclose(info.sun_power, power)
    sky_only, _ = bake_sunsky(h, elevation, azimuth, 4.0, ground=False)
    from envmaps.sunsky import bake_sky

    sky = bake_sky(h, elevation, azimuth, 4.0, 0.2)
    added = ((sky_only - sky) * solid_angles(h, 2 * h)[..., None]).sum(axis=(0, 1))
    np.testing.assert_allclose(added, power, rtol=1e-3)
    below = directions(h, 2 * h)[..., 1] < 0
    assert np.all(sky[below] == 0)  # sunsky gives nothing below the horizon ...
    ground = envmap[below]  # ... and the bake puts a uniform Lambertian ground there
    np.testing.assert_allclose(ground, ground[:1].repeat(len(ground), 0))
    e_up = irradiance(sky_only, np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(ground[0], 0.2 * e_up / np.pi, rtol=1e-3)
    # The sky is brightest on the sun's side (the emitter's frame is +Y up, as ours).
    y = envmaps.luminance(sky)
    r, c = np.unravel_index(y.argmax(), y.shape)
    assert np.dot(directions(h, 2 * h)[r, c], sun) > 0.5


# --------------------------------------------------------------------------------------------
# The generator and the shipped maps


def test_generate_is_deterministic(tmp_path):
    from envmaps.generate import GenerateConfig, generate

    records = generate(GenerateConfig(out=tmp_path / "a", res=16, contact_sheet=False))
    generate(GenerateConfig(out=tmp_path / "b", res=16, contact_sheet=False, readme=False))
    assert len(records) >= 20
    kinds = {r.kind for r in records}
    assert {"sunsky", "overcast", "studio", "interior_warm", "interior_cool"} <= kinds
    for record in records:
        a, b = (tmp_path / d / record.file for d in ("a", "b"))
        assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()
        assert read_envmap(a).shape == (8, 16, 3)
        assert record.file.startswith(record.kind)
    readme = (tmp_path / "a" / "README.md").read_text()
    assert "Adding your own HDRIs" in readme and records[0].file in readme


def test_every_shipped_map_loads_and_validates():
    files = list_envmaps(SHIPPED)
    assert len(files) >= 20
    total = sum(f.stat().st_size for f in SHIPPED.iterdir() if f.suffix in (".exr", ".png"))
    assert total <= 8 * 2**20
    for path in files:
        envmap = read_envmap(path)
        assert envmap.shape[1] == 2 * envmap.shape[0]
        assert mean_radiance(envmap) > 0, path


def test_exr_header_is_half_float_zip():
    # The shipped files are float16 with ZIP compression (small enough to ship).
    import OpenEXR

    path = list_envmaps(SHIPPED)[0]
    with OpenEXR.File(str(path)) as exr:
        compression = exr.header()["compression"]  # the header empties on closing
        dtype = exr.channels()["RGB"].pixels.dtype
    assert dtype == np.float16
    assert compression == OpenEXR.ZIP_COMPRESSION


def test_random_maps_are_named_by_kind_and_stable_in_n(tmp_path):
    """``envmaps.generate --random N``: every map's family is known from its name, names are
    unique, map i does not depend on N, and the written maps are finite, positive radiance."""
    from envmaps import envmap_family
    from envmaps.generate import GenerateConfig, generate, random_specs

    specs = random_specs(40, seed=3)
    names = [s.name for s in specs]
    assert len(set(names)) == 40
    families = {envmap_family(n) for n in names}
    assert families == {"sun and sky", "overcast", "studio", "interior"}
    assert [(s.name, s.params) for s in random_specs(10, seed=3)] == [
        (s.name, s.params) for s in specs[:10]
    ]
    assert [s.name for s in random_specs(10, seed=4)] != names[:10]
    records = generate(GenerateConfig(out=tmp_path, res=32, seed=3, random=4, readme=False))
    assert [r.file for r in records] == [f"{n}.exr" for n in names[:4]]
    for r in records:
        env = read_envmap(tmp_path / r.file)
        assert env.shape == (16, 32, 3) and np.isfinite(env).all() and env.min() >= 0
        assert r.mean_radiance > 0
    with pytest.raises(ValueError, match="--random"):
        generate(GenerateConfig(out=tmp_path / "bad", res=32, random=-1))
    assert not (tmp_path / "bad").exists()
