"""The procedural reflectance generator: determinism, ranges, normals, regions, tone coverage."""

from __future__ import annotations

import collections
import dataclasses

import numpy as np
import pytest

from datagen.face_layout import (
    LANDMARK_MIRROR,
    REGION_NAMES,
    TEMPLATE_LANDMARKS_UV,
    FaceLayout,
    face_regions,
)
from datagen.reflectance import (
    Reflectance,
    generate_reflectance,
    height_to_normals,
    sample_params,
    smooth_noise,
)
from datagen.skin_spectral import ITA_CLASSES, ita_class, linear_srgb_to_lab


@pytest.fixture(scope="module")
def layout32() -> FaceLayout:
    return FaceLayout.synthetic(32)


def _maps(r: Reflectance) -> list[np.ndarray]:
    return [r.diffuse_albedo, r.specular_albedo, r.normals]


def test_same_seed_same_bytes_different_seed_differs(layout32: FaceLayout) -> None:
    a = generate_reflectance(layout32, 32, 7)
    b = generate_reflectance(FaceLayout.synthetic(32), 32, np.random.default_rng(7))
    c = generate_reflectance(layout32, 32, 8)
    for x, y, z in zip(_maps(a), _maps(b), _maps(c), strict=True):
        assert x.tobytes() == y.tobytes()
        assert x.tobytes() != z.tobytes()
    assert a.params == b.params and a.ita == b.ita


def test_a_seed_is_required(layout32: FaceLayout) -> None:
    with pytest.raises(ValueError, match="seed"):
        generate_reflectance(layout32, 32)


def test_shapes_dtypes_and_ranges() -> None:
    r = generate_reflectance(FaceLayout.synthetic(64), 64, 3)
    assert r.diffuse_albedo.shape == (64, 64, 3)
    assert r.specular_albedo.shape == (64, 64, 1)
    assert r.normals.shape == (64, 64, 3)
    for m in _maps(r):
        assert m.dtype == np.float32 and np.isfinite(m).all()
    assert 0.0 <= r.diffuse_albedo.min() and r.diffuse_albedo.max() <= 1.0
    assert 0.0 <= r.specular_albedo.min() and r.specular_albedo.max() <= 1.0
    assert np.allclose(np.linalg.norm(r.normals, axis=-1), 1.0, atol=1e-5)
    assert (r.normals[..., 2] > 0.2).all()
    assert r.normals[..., :2].std() > 1e-3  # there is some relief
    assert r.melanin == r.params.melanin and r.haemoglobin == r.params.haemoglobin


def test_layout_at_another_resolution_is_resampled() -> None:
    r = generate_reflectance(FaceLayout.synthetic(64), 32, 1)
    assert r.diffuse_albedo.shape == (32, 32, 3)


def test_ramp_heightfield_tilts_the_normal_the_right_way() -> None:
    """z = h(u, v) has normal (-dh/du, -dh/dv, 1): a height rising towards the top of the
    texture (+v) faces down the texture, so n_y (G) < 0; rising towards +u gives n_x < 0.
    (An implementation that forgot that row 0 is the top would get the sign of G wrong.)"""
    res = 16
    rows, cols = np.mgrid[0:res, 0:res]
    v = 1.0 - (rows + 0.5) / res
    u = (cols + 0.5) / res
    n = height_to_normals(0.5 * v)  # slope 0.5 per unit v
    expected_y = -0.5 / np.sqrt(1.25)
    assert np.allclose(n[..., 1], expected_y, atol=1e-6)
    assert np.allclose(n[..., 0], 0.0, atol=1e-6)
    n = height_to_normals(0.25 * u)
    assert np.allclose(n[..., 0], -0.25 / np.sqrt(1.0625), atol=1e-6)
    assert np.allclose(n[..., 1], 0.0, atol=1e-6)
    # A bump: its upper flank (rows above the peak) faces up the texture, +G.
    bump = 0.01 * np.exp(-(((u - 0.5) ** 2 + (v - 0.5) ** 2) / (2 * 0.1**2)))
    n = height_to_normals(bump)
    assert n[3, res // 2, 1] > 0.0 and n[res - 4, res // 2, 1] < 0.0
    assert n[res // 2, res - 4, 0] > 0.0 and n[res // 2, 3, 0] < 0.0


def test_smooth_noise_is_band_limited_and_resolution_consistent() -> None:
    a = smooth_noise(np.random.default_rng(0), 64, cells=4, octaves=1)
    b = smooth_noise(np.random.default_rng(0), 128, cells=4, octaves=1)
    assert abs(a.mean()) < 1e-6 and a.std() == pytest.approx(1.0, abs=1e-5)
    # The same draws at two resolutions describe the same field.
    assert np.corrcoef(a.ravel(), b[::2, ::2].ravel())[0, 1] > 0.98
    # Low-pass: neighbouring texels are strongly correlated.
    assert np.corrcoef(a[:, :-1].ravel(), a[:, 1:].ravel())[0, 1] > 0.95


def test_template_is_mirror_symmetric_and_placed() -> None:
    lm = TEMPLATE_LANDMARKS_UV
    mirrored = np.stack([1.0 - lm[LANDMARK_MIRROR, 0], lm[LANDMARK_MIRROR, 1]], 1)
    assert np.allclose(mirrored, lm, atol=1e-12)
    assert 0.55 < lm[36:48, 1].mean() < 0.65  # eyes near v ~ 0.6
    assert 0.30 < lm[48:68, 1].mean() < 0.40  # mouth near v ~ 0.35
    assert lm[0, 0] < 0.5 < lm[16, 0]  # point 0 on the image left


def test_regions_are_soft_masks_in_the_right_places() -> None:
    layout = FaceLayout.synthetic(64)
    reg = face_regions(layout)
    assert set(reg) == set(REGION_NAMES)
    rows = np.arange(64)[:, None] * np.ones((1, 64))
    for name, mask in reg.items():
        assert mask.shape == (64, 64) and mask.dtype == np.float32, name
        assert 0.0 <= mask.min() and mask.max() <= 1.0, name
        assert mask.max() > 0.5, name

    def centre_row(name: str) -> float:
        return float((rows * reg[name]).sum() / reg[name].sum())

    # Top to bottom of the texture: forehead, brows, eyes, nose, lips, chin.
    order = ["forehead", "brows", "eyes", "nose", "lips", "chin"]
    centres = [centre_row(n) for n in order]
    assert centres == sorted(centres), dict(zip(order, centres, strict=True))
    # Left/right symmetric regions of a symmetric template.
    for name in ("cheeks", "brows", "eye_surround", "lips"):
        assert np.abs(reg[name] - reg[name][:, ::-1]).max() < 0.05, name


def test_features_change_the_maps_as_intended() -> None:
    layout = FaceLayout.synthetic(64)
    reg = face_regions(layout)
    base = sample_params(11)
    params = dataclasses.replace(
        base, melanin=0.05, lip_redness=2.5, stubble=0.0, freckles=0, moles=0, specular=0.15
    )
    r = generate_reflectance(layout, 64, 11, params=params)
    lab = linear_srgb_to_lab(r.diffuse_albedo)
    skin = reg["skin"] > 0.9
    lips, brows = reg["lips"] > 0.9, reg["brows"] > 0.9
    assert np.median(lab[lips][:, 1]) > np.median(lab[skin][:, 1]) + 3  # redder lips (a*)
    assert np.median(lab[brows][:, 0]) < np.median(lab[skin][:, 0]) - 10  # dark brows (L*)
    spec = r.specular_albedo[..., 0]
    tzone = (reg["forehead"] > 0.9) | (reg["nose"] > 0.9)
    assert spec[tzone].mean() > spec[skin & ~tzone].mean() > spec[lips].mean()


def test_stubble_darkens_the_beard_area() -> None:
    layout = FaceLayout.synthetic(64)
    reg = face_regions(layout)
    base = dataclasses.replace(sample_params(5), freckles=0, moles=0)
    smooth = generate_reflectance(layout, 64, 5, dataclasses.replace(base, stubble=0.0))
    rough = generate_reflectance(layout, 64, 5, dataclasses.replace(base, stubble=1.0))
    beard = reg["beard"] > 0.9
    assert rough.diffuse_albedo[beard].mean() < 0.9 * smooth.diffuse_albedo[beard].mean()


def test_ita_covers_all_six_classes_over_200_subjects(layout32: FaceLayout) -> None:
    itas = np.array([generate_reflectance(layout32, 32, seed).ita for seed in range(200)])
    counts = collections.Counter(ita_class(a) for a in itas)
    histogram = {name: counts.get(name, 0) for name, _, _ in ITA_CLASSES}
    print(f"ITA classes over 200 subjects: {histogram}; range [{itas.min():.1f}, {itas.max():.1f}]")
    assert all(n > 0 for n in histogram.values()), histogram


def test_face_layout_validates() -> None:
    lm = TEMPLATE_LANDMARKS_UV
    with pytest.raises(ValueError, match="square"):
        FaceLayout(np.ones((8, 6), bool), lm)
    with pytest.raises(ValueError, match="empty"):
        FaceLayout(np.zeros((8, 8), bool), lm)
    with pytest.raises(ValueError, match="68"):
        FaceLayout(np.ones((8, 8), bool), lm[:60])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        FaceLayout(np.ones((8, 8), bool), lm + 1.0)


def test_layout_from_a_face_model_like_object() -> None:
    class Model:
        name = "fake"
        landmarks_uv = TEMPLATE_LANDMARKS_UV

        def face_mask_texture(self, size: int) -> np.ndarray:
            return FaceLayout.synthetic(size).face_mask

    layout = FaceLayout.from_model(Model(), 32)
    assert layout.res == 32 and np.array_equal(layout.landmarks_uv, TEMPLATE_LANDMARKS_UV)
    Model.landmarks_uv = None
    with pytest.raises(ValueError, match="fake"):
        FaceLayout.from_model(Model(), 32)


def test_lips_and_mouth_line_show_at_64_texels() -> None:
    """At the model's resolution the lips differ from the skin around them at every tone."""
    from scipy.ndimage import binary_dilation

    from datagen.skin_spectral import linear_srgb_to_lab

    layout = FaceLayout.synthetic(64)
    reg = face_regions(layout)
    lips = reg["lips"] > 0.5
    # The skin around them: within 4 texels of the lips, off the nose.
    around = binary_dilation(lips, iterations=4)
    skin = around & (reg["skin"] > 0.9) & (reg["nose"] < 0.2)
    contrast = []
    for seed in range(12):
        lab = linear_srgb_to_lab(generate_reflectance(layout, 64, seed).diffuse_albedo)
        contrast.append(np.linalg.norm(lab[lips].mean(0) - lab[skin].mean(0)))
    assert np.median(contrast) > 6.0 and min(contrast) > 2.0, np.round(contrast, 1)


def test_smooth_mask_rounds_zigzags_and_keeps_straight_edges() -> None:
    from datagen.face_layout import smooth_mask

    fine = np.zeros((256, 256), bool)
    rows = np.arange(256)[:, None]
    cols = np.arange(256)[None, :]
    fine[(rows >= 40 + 4 * ((cols // 8) % 2)) & (rows < 200)] = True  # teeth on the top edge
    fine[(rows >= 120) & (rows < 140) & (cols >= 100) & (cols < 160)] = False  # an opening
    mask = smooth_mask(fine, 64)
    top = np.array([np.argmax(mask[:, c]) for c in range(8, 56)])
    assert np.ptp(top) == 0 and abs(top[0] - 10.5) <= 1  # straight, through the teeth's middle
    assert not mask[32, 32]  # the opening stays open
    assert mask[45, 10] and not mask[55, 10]  # the straight bottom edge stays at row 50
    with pytest.raises(ValueError):
        smooth_mask(fine, 60)


def test_mirror_points_correlate_as_the_left_right_correlation_says() -> None:
    """A paired field of white noise: unit variance and correlation LEFT_RIGHT_CORRELATION
    between a texel and its mirror texel (closed form of the mix)."""
    from datagen.reflectance import LEFT_RIGHT_CORRELATION, _paired

    field = _paired(np.random.default_rng(0), lambda g: g.standard_normal((128, 128)))
    left, right = field[:, :64].ravel(), field[:, ::-1][:, :64].ravel()
    assert field.std() == pytest.approx(1.0, abs=0.02)
    assert np.corrcoef(left, right)[0, 1] == pytest.approx(LEFT_RIGHT_CORRELATION, abs=0.03)


def test_parameters_are_correlated_as_faces_are() -> None:
    """Over 400 subjects: beards only on men, and on most of them; age drives greying,
    the nasolabial and forehead lines, eye bags and sun spots; oil falls with age."""
    params = [sample_params(seed) for seed in range(400)]
    age = np.array([p.age_years for p in params])
    male = np.array([p.sex == "male" for p in params])
    beard = np.array([p.beard_style != "none" for p in params])
    assert 0.4 < male.mean() < 0.6
    assert not beard[~male].any() and beard[male].mean() > 0.8

    def corr(field: str) -> float:
        return float(np.corrcoef(age, [getattr(p, field) for p in params])[0, 1])

    for field in ("grey", "nasolabial", "forehead_lines", "eye_bags", "sun_spots"):
        assert corr(field) > 0.3, (field, corr(field))
    assert corr("specular") < -0.2


def test_a_map_is_its_finer_version_seen_at_the_coarser_resolution() -> None:
    """The 64-texel maps are made at 256 and area-filtered: they equal the 256-texel maps of
    the same seed (the same working resolution, so the same draws) area-filtered to 64, the
    normals as renormalised mean vectors; and that filter drops what a 64-texel map cannot
    hold (the 256 map's normals vary far more between neighbouring texels)."""
    from datagen.reflectance import _area_filter, working_resolution

    assert working_resolution(64) == working_resolution(256) == 256
    layout = FaceLayout.synthetic(256)
    fine = generate_reflectance(layout, 256, 21)
    coarse = generate_reflectance(layout, 64, 21)
    np.testing.assert_allclose(
        coarse.diffuse_albedo, np.clip(_area_filter(fine.diffuse_albedo, 4), 0, 1), atol=1e-6
    )
    n = _area_filter(fine.normals, 4)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    np.testing.assert_allclose(coarse.normals, n, atol=1e-6)

    def step(x: np.ndarray) -> float:  # RMS difference of horizontal neighbours
        return float(np.sqrt(np.mean((x[:, 1:] - x[:, :-1]) ** 2)))

    assert step(fine.normals) > 2.0 * step(coarse.normals)


def test_the_same_face_at_another_tone_is_a_round_trip_at_its_own_tone() -> None:
    """FaceGenerator.retone repeats every draw of a face's maps: at the face's own melanin
    and haemoglobin it gives back its albedo bit for bit; at a darker tone it is darker."""
    from datagen.default_faces import FaceGenerator

    gen = FaceGenerator(32)
    face = gen.generate(np.random.default_rng(4))
    p = face.reflectance.params
    same = gen.retone(face, p.melanin, p.haemoglobin)
    np.testing.assert_array_equal(same, face.subject.diffuse_albedo)
    darker = gen.retone(face, min(0.45, 3 * p.melanin), p.haemoglobin)
    mask = gen.layout.face_mask
    assert darker[mask].mean() < 0.8 * same[mask].mean()
