"""Skin-tone augmentation: ITA lands on the target's, detail survives, outside is untouched."""

from __future__ import annotations

import collections

import numpy as np
import pytest
from scipy.ndimage import binary_erosion, gaussian_filter

from datagen.face_layout import FaceLayout
from datagen.reflectance import generate_reflectance
from datagen.skin_spectral import (
    ITA_CLASSES,
    SkinTone,
    ita_class,
    ita_degrees,
    linear_srgb_to_lab,
    lut_rgb,
)
from datagen.skin_tone import (
    ToneMatch,
    ToneReference,
    biophysical_reference,
    match_skin_tone,
    sample_target_tone,
)

RES = 96


@pytest.fixture(scope="module")
def layout() -> FaceLayout:
    return FaceLayout.synthetic(RES)


def _subject(layout: FaceLayout, seed: int) -> np.ndarray:
    return generate_reflectance(layout, RES, seed).diffuse_albedo


def _highpass_correlation(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """Correlation of the L* high-pass (minus a sigma-1.5 blur) deep inside the mask."""
    la, lb = linear_srgb_to_lab(a)[..., 0], linear_srgb_to_lab(b)[..., 0]
    hp_a, hp_b = la - gaussian_filter(la, 1.5), lb - gaussian_filter(lb, 1.5)
    inner = binary_erosion(mask, iterations=6)
    return float(np.corrcoef(hp_a[inner], hp_b[inner])[0, 1])


@pytest.mark.parametrize(("src_seed", "tgt_seed"), [(4, 3), (3, 4), (0, 5)])
def test_matching_to_another_map(layout: FaceLayout, src_seed: int, tgt_seed: int) -> None:
    mask = layout.face_mask
    source, target = _subject(layout, src_seed), _subject(layout, tgt_seed)
    target_ita = ita_degrees(target, mask)
    result = match_skin_tone(source, mask, ToneReference(target, mask))
    assert isinstance(result, ToneMatch)
    out, before, after = result
    assert before == pytest.approx(ita_degrees(source, mask))
    assert abs(before - target_ita) > 15  # the cases really change the tone
    assert abs(after - target_ita) < 3.0, (before, after, target_ita)
    assert out.shape == source.shape and out.dtype == np.float32
    assert 0.0 <= out.min() and out.max() <= 1.0
    assert np.array_equal(out[~mask], source[~mask])  # bit-exact outside the mask
    corr = _highpass_correlation(source, out, mask)
    assert corr > 0.8, corr  # the detail survives (a darker target compresses it in L*)


def test_matching_to_a_biophysical_tone(layout: FaceLayout) -> None:
    mask = layout.face_mask
    source = _subject(layout, 4)
    rng = np.random.default_rng(0)
    for _ in range(4):
        tone = sample_target_tone(rng)
        reference_ita = ita_degrees(biophysical_reference(tone).diffuse_albedo)
        out, _, after = match_skin_tone(source, mask, tone)
        assert abs(after - reference_ita) < 3.0, (tone, after, reference_ita)
        assert np.array_equal(out[~mask], source[~mask])
        assert _highpass_correlation(source, out, mask) > 0.9
    # A plain (melanin, haemoglobin) tuple works the same as a SkinTone.
    a = match_skin_tone(source, mask, (0.2, 0.02)).albedo
    b = match_skin_tone(source, mask, SkinTone(0.2, 0.02)).albedo
    assert np.array_equal(a, b)


def test_matching_a_map_to_itself_changes_nothing(layout: FaceLayout) -> None:
    mask = layout.face_mask
    source = _subject(layout, 2)
    out, before, after = match_skin_tone(source, mask, (source, mask))
    assert np.abs(out - source).max() < 1e-4
    assert after == pytest.approx(before, abs=1e-3)


def test_plain_histogram_matching_copies_the_distribution() -> None:
    """tail=0 on smooth maps (no detail layer) gives the target's L* quantiles."""
    rng = np.random.default_rng(1)
    y = np.linspace(0, 1, 64)[:, None] * np.ones((1, 64))
    source = lut_rgb(0.04 + 0.03 * y, 0.02 + 0.0 * y)  # a smooth lightness ramp
    target = lut_rgb(0.25 * np.exp(0.2 * gaussian_filter(rng.standard_normal((64, 64)), 8)), 0.02)
    mask = np.ones((64, 64), bool)
    out = match_skin_tone(source, mask, (target, mask), tail=0.0, feather_px=0).albedo
    q = [10, 50, 90]
    got = np.percentile(linear_srgb_to_lab(out)[..., 0], q)
    base = gaussian_filter(linear_srgb_to_lab(target)[..., 0], 1.5, mode="nearest")
    assert np.abs(got - np.percentile(base, q)).max() < 0.5


def test_sample_target_tone_covers_all_classes() -> None:
    rng = np.random.default_rng(0)
    tones = [sample_target_tone(rng) for _ in range(120)]
    itas = [ita_degrees(lut_rgb(t.melanin, t.haemoglobin)[None, None]) for t in tones]
    counts = collections.Counter(ita_class(a) for a in itas)
    assert set(counts) == {name for name, _, _ in ITA_CLASSES}, counts
    assert min(counts.values()) >= 10  # roughly uniform over the six classes
    assert sample_target_tone(5) == sample_target_tone(np.random.default_rng(5))


def test_bad_inputs() -> None:
    albedo = np.full((8, 8, 3), 0.3, np.float32)
    mask = np.ones((8, 8), bool)
    with pytest.raises(ValueError, match="no texels"):
        match_skin_tone(albedo, np.zeros((8, 8), bool), (0.1, 0.02))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        match_skin_tone(albedo[..., :1], mask, (0.1, 0.02))
    with pytest.raises(ValueError, match="face_mask"):
        match_skin_tone(albedo, mask[:4], (0.1, 0.02))
    with pytest.raises(TypeError):
        match_skin_tone(albedo, mask, "dark")


def test_retoning_dark_to_light_keeps_brows_and_stubble_hair_coloured() -> None:
    """Hair (brows, stubble) is composited back: a dark subject re-toned light keeps dark-brown
    hair texels (the plain transfer turned them a light grey), and only skin drives the match."""
    import dataclasses

    from datagen.face_layout import face_regions
    from datagen.reflectance import sample_params

    layout = FaceLayout.synthetic(64)
    params = dataclasses.replace(
        sample_params(5), melanin=0.35, stubble=0.9, hair_rgb=(0.045, 0.028, 0.018)
    )
    r = generate_reflectance(layout, 64, 5, params=params)
    mask, hair = layout.face_mask, r.hair_cover
    assert hair is not None and hair.shape == mask.shape and 0.0 <= hair.min() <= hair.max() <= 1
    assert hair[face_regions(layout)["brows"] > 0.9].mean() > 0.5
    light = SkinTone(0.03, 0.02)
    plain = match_skin_tone(r.diffuse_albedo, mask, light)
    aware = match_skin_tone(r.diffuse_albedo, mask, light, hair=hair)
    assert aware.ita_after > 45  # the skin still becomes light
    haired = mask & (hair > 0.7)
    l_plain = linear_srgb_to_lab(plain.albedo)[haired]
    l_aware = linear_srgb_to_lab(aware.albedo)[haired]
    assert np.median(l_plain[:, 0]) > 50  # the bug: light grey "hair"
    assert np.median(l_aware[:, 0]) < 45 and np.median(l_aware[:, 2]) > 3  # dark, brown (b*)
    full = hair >= 1.0
    np.testing.assert_array_equal(aware.albedo[full & mask], r.diffuse_albedo[full & mask])
    none = match_skin_tone(r.diffuse_albedo, mask, light, hair=np.zeros_like(hair))
    np.testing.assert_allclose(none.albedo, plain.albedo, atol=1e-6)


def test_a_partly_haired_texel_re_toned_dark_keeps_its_hair_and_takes_the_new_skin() -> None:
    """A texel half covered by dark hair over light skin, re-toned to a dark tone: the result
    is half the new skin and half the hair (the hair colour recovered from the texel), so it
    stays darker than the new skin around it instead of keeping its old light-skin share."""
    res = 32
    light = SkinTone(0.03, 0.02)
    skin = np.broadcast_to(lut_rgb(light.melanin, light.haemoglobin), (res, res, 3)).copy()
    hair_rgb = np.array([0.03, 0.02, 0.015])
    cover = np.zeros((res, res))
    cover[12:20, 8:24] = 0.5
    albedo = ((1 - cover[..., None]) * skin + cover[..., None] * hair_rgb).astype(np.float32)
    mask = np.ones((res, res), bool)
    dark = SkinTone(0.35, 0.02)
    out = match_skin_tone(
        albedo,
        mask,
        ToneReference(
            np.broadcast_to(lut_rgb(dark.melanin, dark.haemoglobin), (res, res, 3)).copy(), mask
        ),
        hair=cover,
    ).albedo
    new_skin = out[4, 4]
    expected = 0.5 * new_skin + 0.5 * hair_rgb
    np.testing.assert_allclose(out[16, 16], expected, atol=0.01)
    assert out[16, 16].sum() < new_skin.sum()
