"""The biophysical skin model, its LUT and ITA, against colour-science and closed forms."""

from __future__ import annotations

import colour
import numpy as np
import pytest

from datagen import skin_spectral as ss

# ASTM E308 notes that our spectra start at 380 nm, not 360 nm; that is expected.
pytestmark = pytest.mark.filterwarnings("ignore::colour.utilities.ColourRuntimeWarning")


def _direct_rgb(melanin: float, haemoglobin: float) -> np.ndarray:
    """Independent path: colour.sd_to_XYZ (D65, 2 deg) and colour's own sRGB matrix."""
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    d65 = colour.SDS_ILLUMINANTS["D65"]

    def rgb(values: np.ndarray) -> np.ndarray:
        sd = colour.SpectralDistribution(dict(zip(ss.WAVELENGTHS_NM, values, strict=True)))
        xyz = colour.sd_to_XYZ(sd, cmfs, d65) / 100.0
        return colour.XYZ_to_RGB(xyz, "sRGB", apply_cctf_encoding=False)

    white = rgb(np.ones(len(ss.WAVELENGTHS_NM)))
    return rgb(ss.skin_reflectance(melanin, haemoglobin)) / white


def test_lut_matches_direct_spectral_integration() -> None:
    rng = np.random.default_rng(0)
    melanin = rng.uniform(*ss.MELANIN_RANGE, 40)
    haemoglobin = rng.uniform(*ss.HAEMOGLOBIN_RANGE, 40)
    expected = np.array([_direct_rgb(m, h) for m, h in zip(melanin, haemoglobin, strict=True)])
    got = ss.lut_rgb(melanin, haemoglobin)
    err = np.abs(got - expected).max()
    print(f"max |LUT - direct| over 40 random points: {err:.2e}")
    assert got.shape == (40, 3) and got.dtype == np.float32
    assert err < 1e-3


def test_committed_lut_is_current() -> None:
    """The committed file equals a fresh build (else: python -m datagen.skin_spectral --rebuild)."""
    fresh = ss.build_lut(ss.load_lut().rgb.shape[0])
    assert np.abs(fresh.rgb - ss.load_lut().rgb).max() < 1e-6


def test_perfect_white_reflector_is_rgb_one() -> None:
    white = ss.spectrum_to_linear_srgb(np.ones(len(ss.WAVELENGTHS_NM)))
    assert np.allclose(white, 1.0, atol=1e-9)
    assert np.allclose(ss.spectra_to_linear_srgb(np.ones((2, 41))), 1.0, atol=1e-9)
    assert np.allclose(ss.linear_srgb_to_lab(np.ones(3)), [100.0, 0.0, 0.0], atol=1e-9)


def test_reflectance_is_physical() -> None:
    m, h = np.meshgrid(np.linspace(0, 0.5, 9), np.linspace(0, 0.1, 9))
    r = ss.skin_reflectance(m, h)
    assert r.shape == (9, 9, 41)
    assert (r > 0).all() and (r < 1).all()
    # Blood absorbs green (the 540/576 nm bands) far more than red: skin is redder than green.
    assert (r[..., ss.WAVELENGTHS_NM == 650] > r[..., ss.WAVELENGTHS_NM == 550]).all()


@pytest.mark.parametrize("haemoglobin", [0.005, 0.02, 0.06])
def test_more_melanin_is_darker_and_lower_ita(haemoglobin: float) -> None:
    melanin = np.linspace(0.01, 0.5, 40)
    for rgb in (ss.lut_rgb(melanin, haemoglobin), ss.skin_rgb(melanin, haemoglobin)):
        lab = ss.linear_srgb_to_lab(rgb)
        ita = ss.ita_from_lab(lab[:, 0], lab[:, 2])
        assert (np.diff(lab[:, 0]) < 0).all()
        assert (np.diff(ita) < 0).all()


def test_lab_agrees_with_colour_science() -> None:
    rgb = np.random.default_rng(1).random((50, 3))
    xyz = colour.RGB_to_XYZ(rgb, "sRGB", apply_cctf_decoding=False)
    expected = colour.XYZ_to_Lab(
        xyz, colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    )
    assert np.abs(ss.linear_srgb_to_lab(rgb) - expected).max() < 0.05
    assert np.allclose(ss.lab_to_linear_srgb(ss.linear_srgb_to_lab(rgb)), rgb, atol=1e-9)


def test_ita_of_known_lab_values() -> None:
    # (L*, b*) -> arctan((L* - 50) / b*) in degrees, worked by hand.
    cases = [(70.0, 15.0, 53.1301), (65.0, 15.0, 45.0), (40.0, 20.0, -26.5651), (50.0, 18.0, 0.0)]
    for l_star, b_star, expected in cases:
        assert ss.ita_from_lab(l_star, b_star) == pytest.approx(expected, abs=1e-3)
    # Through an image: a map of one Lab colour has that colour's ITA over any mask.
    image = np.broadcast_to(ss.lab_to_linear_srgb(np.array([62.0, 10.0, 17.0])), (4, 4, 3))
    mask = np.zeros((4, 4), bool)
    mask[1:3, 1:3] = True
    assert ss.ita_degrees(image, mask) == pytest.approx(np.degrees(np.arctan(12 / 17)), abs=1e-6)


def test_ita_uses_the_median_over_the_mask() -> None:
    lab = np.array([[[62.0, 10.0, 17.0]] * 3 + [[20.0, 0.0, 40.0]]])  # one outlier texel
    image = ss.lab_to_linear_srgb(lab)
    assert ss.ita_degrees(image) == pytest.approx(np.degrees(np.arctan(12 / 17)), abs=1e-6)
    with pytest.raises(ValueError):
        ss.ita_degrees(image, np.zeros((1, 4), bool))


def test_ita_classes() -> None:
    names = [ss.ita_class(a) for a in (70, 56, 50, 41, 30, 20, 0, -29, -31, -80)]
    assert names == [
        "very light",
        "very light",
        "light",
        "light",
        "intermediate",
        "tan",
        "brown",
        "brown",
        "dark",
        "dark",
    ]


def test_melanin_for_ita_inverts_the_lut() -> None:
    targets = np.array([65.0, 48.0, 35.0, 20.0, -10.0, -50.0])
    melanin = ss.melanin_for_ita(targets, 0.02)
    assert (np.diff(melanin) > 0).all()
    lab = ss.linear_srgb_to_lab(ss.lut_rgb(melanin, 0.02))
    assert np.abs(ss.ita_from_lab(lab[:, 0], lab[:, 2]) - targets).max() < 0.1
