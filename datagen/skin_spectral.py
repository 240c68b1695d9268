"""A biophysical two-layer skin model, its colour under D65, a (melanin, haemoglobin) LUT, and ITA.

The model (equations, constants and references in ``docs/faces.md``):

* **Epidermis** (thickness ``epidermis_cm``): melanosome volume fraction ``melanin`` in [0, 0.5]
  with a eumelanin/pheomelanin mix, the rest a melanin-free baseline tissue::

      mu_a,epi = f_mel (b mu_eu + (1 - b) mu_pheo) + (1 - f_mel) mu_base

  ``mu_eu = 6.6e11 lambda^-3.33`` (Jacques 1998), ``mu_pheo = 2.9e15 lambda^-4.75`` (Donner &
  Jensen 2006, given there per mm), ``mu_base = 7.84e8 lambda^-3.255`` (Jacques 1998), all in
  cm^-1 with lambda in nm.
* **Dermis** (semi-infinite): blood volume fraction ``haemoglobin`` in [0, 0.1] at oxygen
  saturation S, the rest baseline::

      mu_a,der = f_blood ln(10) (S e_HbO2 + (1 - S) e_Hb) c_Hb / 64500 + (1 - f_blood) mu_base

  with Prahl's molar extinction coefficients e (cm^-1/M) and c_Hb = 150 g/L.
* **Scattering** of both layers: ``mu_s' = 2e5 lambda^-1.5 + 2e12 lambda^-4`` cm^-1 (Mie plus
  Rayleigh, Jacques 1998).
* **Transport**: Kubelka-Munk with ``K = 2 mu_a``, ``S = 0.75 mu_s'``; the epidermis is a finite
  layer (R1, T1) over the dermis' R-infinity (R2), composed as
  ``R = R1 + T1^2 R2 / (1 - R1 R2)`` (Kubelka 1954).

The spectrum (380-780 nm, 10 nm) is turned into XYZ with ``colour.sd_to_XYZ`` (CIE 1931 2-degree
observer, illuminant D65), then into linear sRGB with the IEC 61966-2-1 matrix, divided per
channel by the RGB of a perfect white reflector so that it maps to exactly (1, 1, 1).

The only file I/O here is reading and rebuilding the committed LUT ``datagen/data/skin_lut.npz``
(``python -m datagen.skin_spectral --rebuild``).
"""

from __future__ import annotations

import argparse
import json
import os
import zipfile
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = [
    "DEFAULT_MODEL",
    "HAEMOGLOBIN_RANGE",
    "ITA_CLASSES",
    "LUT_PATH",
    "MELANIN_RANGE",
    "WAVELENGTHS_NM",
    "SkinLUT",
    "SkinModel",
    "SkinTone",
    "absorption_baseline",
    "absorption_blood",
    "absorption_eumelanin",
    "absorption_pheomelanin",
    "build_lut",
    "ita_class",
    "ita_degrees",
    "ita_from_lab",
    "kubelka_munk_layer",
    "lab_to_linear_srgb",
    "linear_srgb_to_lab",
    "load_lut",
    "lut_rgb",
    "melanin_for_ita",
    "reduced_scattering",
    "save_lut",
    "skin_reflectance",
    "skin_rgb",
    "spectra_to_linear_srgb",
    "spectrum_to_linear_srgb",
]

WAVELENGTHS_NM = np.arange(380, 781, 10).astype(np.float64)
"""The 41 sample wavelengths (nm) of every spectrum here."""

MELANIN_RANGE = (0.0, 0.5)
"""Epidermal melanosome volume fraction covered by the LUT (Jacques 1998: 1.3-43 %)."""

HAEMOGLOBIN_RANGE = (0.0, 0.1)
"""Dermal blood volume fraction covered by the LUT (Jacques 1998: typically 0.2-7 %)."""

LUT_PATH = Path(__file__).parent / "data" / "skin_lut.npz"

# Molar extinction coefficients of haemoglobin in water, cm^-1/(mol/L), every 10 nm from 380 to
# 780 nm: columns HbO2, Hb. Values of S. Prahl's compilation (omlc.org/spectra/hemoglobin,
# from W. B. Gratzer and N. Kollias), typed in at 10 nm.
_HB_EXTINCTION = np.array(
    [
        [109564.0, 145232.0],  # 380
        [167748.0, 167780.0],
        [266232.0, 223296.0],  # 400
        [466840.0, 303956.0],
        [480360.0, 407560.0],
        [246072.0, 528600.0],
        [102580.0, 413280.0],
        [62816.0, 103292.0],  # 450
        [44480.0, 23388.8],
        [33209.2, 16156.4],
        [26629.2, 14550.0],
        [23684.4, 16684.0],
        [20932.8, 20862.0],  # 500
        [20035.2, 25773.6],
        [24202.4, 31589.6],
        [39956.8, 39036.4],
        [53236.0, 46592.0],
        [43016.0, 53412.0],  # 550
        [32613.2, 53788.0],
        [44496.0, 45072.0],
        [50104.0, 37020.0],
        [14400.8, 28324.4],
        [3200.0, 14677.2],  # 600
        [1506.0, 9443.6],
        [942.0, 6509.6],
        [610.0, 5148.8],
        [442.0, 4345.2],
        [368.0, 3750.12],  # 650
        [319.6, 3226.56],
        [294.0, 2795.12],
        [277.6, 2407.92],
        [276.0, 2051.96],
        [290.0, 1794.28],  # 700
        [314.0, 1540.48],
        [348.0, 1325.88],
        [390.0, 1102.2],
        [446.0, 1115.88],
        [518.0, 1405.24],  # 750
        [586.0, 1548.52],
        [650.0, 1311.88],
        [710.0, 1075.44],  # 780
    ]
)

_HB_MOLAR_MASS = 64500.0  # g/mol, the value Prahl's table is meant to be used with


@dataclass(frozen=True)
class SkinModel:
    """Fixed constants of the two-layer model (the LUT's axes are melanin and haemoglobin).

    epidermis_cm: epidermal thickness (facial epidermis is thin, about 40-100 um).
    eumelanin_share: eumelanin fraction b of the melanin (the rest pheomelanin).
    oxygen_saturation: S, fraction of the haemoglobin that is oxygenated.
    hb_g_per_l: haemoglobin concentration of whole blood.
    """

    epidermis_cm: float = 0.005
    eumelanin_share: float = 0.6
    oxygen_saturation: float = 0.75
    hb_g_per_l: float = 150.0


DEFAULT_MODEL = SkinModel()


class SkinTone(NamedTuple):
    """A biophysical skin tone: epidermal melanin and dermal blood volume fractions."""

    melanin: float
    haemoglobin: float


# ---------------------------------------------------------------------------------------------
# Optical coefficients (cm^-1, wavelength in nm)


def absorption_eumelanin(wl_nm: np.ndarray) -> np.ndarray:
    """mu_a of a eumelanin-filled melanosome, 6.6e11 lambda^-3.33 cm^-1 (Jacques 1998)."""
    return 6.6e11 * np.asarray(wl_nm, np.float64) ** -3.33


def absorption_pheomelanin(wl_nm: np.ndarray) -> np.ndarray:
    """mu_a of pheomelanin, 2.9e15 lambda^-4.75 cm^-1 (Donner & Jensen 2006: 2.9e14 per mm)."""
    return 2.9e15 * np.asarray(wl_nm, np.float64) ** -4.75


def absorption_baseline(wl_nm: np.ndarray) -> np.ndarray:
    """Pigment-free skin baseline, 7.84e8 lambda^-3.255 cm^-1 (Jacques 1998, after Saidi)."""
    return 7.84e8 * np.asarray(wl_nm, np.float64) ** -3.255


def absorption_blood(saturation: float = 0.75, hb_g_per_l: float = 150.0) -> np.ndarray:
    """mu_a of whole blood at WAVELENGTHS_NM: ln(10) e(lambda) c / 64500 (Prahl), cm^-1."""
    eps = saturation * _HB_EXTINCTION[:, 0] + (1.0 - saturation) * _HB_EXTINCTION[:, 1]
    return np.log(10.0) * eps * hb_g_per_l / _HB_MOLAR_MASS


def reduced_scattering(wl_nm: np.ndarray) -> np.ndarray:
    """mu_s' of skin, 2e5 lambda^-1.5 (Mie) + 2e12 lambda^-4 (Rayleigh) cm^-1 (Jacques 1998)."""
    wl = np.asarray(wl_nm, np.float64)
    return 2e5 * wl**-1.5 + 2e12 * wl**-4.0


def kubelka_munk_layer(k: np.ndarray, s: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray]:
    """Diffuse reflectance and transmittance of a KM layer: K, S in cm^-1, thickness d in cm.

    R = sinh(bSd) / (a sinh(bSd) + b cosh(bSd)), T = b / (same), a = 1 + K/S, b = sqrt(a^2 - 1)
    (Kubelka 1948). Finite for K, S > 0.
    """
    a = 1.0 + k / s
    b = np.sqrt(a * a - 1.0)
    bsd = b * s * d
    # Divide through by cosh to avoid overflowing sinh/cosh for thick, absorbing layers.
    th = np.tanh(bsd)
    den = a * th + b
    return th / den, (b / np.cosh(bsd)) / den


def skin_reflectance(
    melanin: np.ndarray | float,
    haemoglobin: np.ndarray | float,
    model: SkinModel = DEFAULT_MODEL,
) -> np.ndarray:
    """Diffuse spectral reflectance (..., 41) in [0, 1] at WAVELENGTHS_NM.

    melanin: epidermal melanosome volume fraction in [0, 1]; haemoglobin: dermal blood volume
    fraction in [0, 1]; any broadcastable shapes. The air-skin surface reflection is not
    included (that is the specular albedo's part).
    """
    wl = WAVELENGTHS_NM
    f_mel = np.asarray(melanin, np.float64)[..., None]
    f_blood = np.asarray(haemoglobin, np.float64)[..., None]
    base = absorption_baseline(wl)
    b = model.eumelanin_share
    mel = b * absorption_eumelanin(wl) + (1.0 - b) * absorption_pheomelanin(wl)
    mua_epi = f_mel * mel + (1.0 - f_mel) * base
    blood = absorption_blood(model.oxygen_saturation, model.hb_g_per_l)
    mua_der = f_blood * blood + (1.0 - f_blood) * base
    s = 0.75 * reduced_scattering(wl)
    r1, t1 = kubelka_munk_layer(2.0 * mua_epi, s, model.epidermis_cm)
    a = 1.0 + 2.0 * mua_der / s
    r2 = a - np.sqrt(a * a - 1.0)  # semi-infinite dermis: R-infinity
    return r1 + t1 * t1 * r2 / (1.0 - r1 * r2)


# ---------------------------------------------------------------------------------------------
# Colour: spectrum -> XYZ (D65, CIE 1931 2 deg) -> linear sRGB, and CIELAB


@lru_cache(maxsize=1)
def _colour_setup() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns (M_xyz_to_rgb, rgb_white, W), computed once.

    W (3, 41) maps a reflectance spectrum to XYZ/100 exactly as colour.sd_to_XYZ does:
    its ASTM E308 tristimulus weighting is linear in the reflectance, so the columns are
    sd_to_XYZ of the unit spectra.
    """
    m = _XYZ_TO_RGB
    w = np.stack([_sd_to_xyz(e) for e in np.eye(len(WAVELENGTHS_NM))], axis=1)
    white = m @ _sd_to_xyz(np.ones(len(WAVELENGTHS_NM)))
    return m, white, w


@lru_cache(maxsize=1)
def _cmfs_and_illuminant():
    import colour

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    return cmfs, colour.SDS_ILLUMINANTS["D65"]


def _sd_to_xyz(reflectance: np.ndarray) -> np.ndarray:
    import colour

    cmfs, illuminant = _cmfs_and_illuminant()
    sd = colour.SpectralDistribution(
        dict(zip(WAVELENGTHS_NM, np.asarray(reflectance), strict=True))
    )
    # ASTM E308 (colour's default method) works over 360-780 nm and warns that these data
    # start at 380 nm; its weighting tables handle the end intervals as the standard says.
    with colour.utilities.suppress_warnings(colour_runtime_warnings=True):
        return np.asarray(colour.sd_to_XYZ(sd, cmfs, illuminant), np.float64) / 100.0


def spectrum_to_linear_srgb(reflectance: np.ndarray) -> np.ndarray:
    """One reflectance spectrum (41,) -> linear sRGB (3,), by ``colour.sd_to_XYZ`` directly.

    White-normalised: a perfect reflector (all ones) gives exactly (1, 1, 1).
    """
    m, white, _ = _colour_setup()
    return (m @ _sd_to_xyz(reflectance)) / white


def spectra_to_linear_srgb(reflectance: np.ndarray) -> np.ndarray:
    """Many spectra (..., 41) -> linear sRGB (..., 3); same result as the one-spectrum form."""
    m, white, w = _colour_setup()
    return (np.asarray(reflectance, np.float64) @ (m @ w).T) / white


def skin_rgb(
    melanin: np.ndarray | float,
    haemoglobin: np.ndarray | float,
    model: SkinModel = DEFAULT_MODEL,
) -> np.ndarray:
    """Linear sRGB (..., 3) of the model evaluated directly (no LUT)."""
    return spectra_to_linear_srgb(skin_reflectance(melanin, haemoglobin, model))


# IEC 61966-2-1 linear sRGB <-> XYZ (D65), and the CIELAB constants of CIE 15:2004.
_RGB_TO_XYZ = np.array(
    [
        [0.4124, 0.3576, 0.1805],
        [0.2126, 0.7152, 0.0722],
        [0.0193, 0.1192, 0.9505],
    ]
)
_XYZ_TO_RGB = np.linalg.inv(_RGB_TO_XYZ)
_WHITE_XYZ = _RGB_TO_XYZ.sum(axis=1)  # the XYZ of RGB (1, 1, 1): D65 at Y = 1
_DELTA = 6.0 / 29.0


def linear_srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """Linear sRGB (..., 3) -> CIELAB (..., 3) relative to the D65 white of sRGB.

    L* in [0, 100]; RGB (1, 1, 1) gives (100, 0, 0).
    """
    xyz = np.asarray(rgb, np.float64) @ _RGB_TO_XYZ.T / _WHITE_XYZ
    f = np.where(xyz > _DELTA**3, np.cbrt(np.maximum(xyz, 0.0)), xyz / (3 * _DELTA**2) + 4.0 / 29.0)
    lab = np.empty_like(f)
    lab[..., 0] = 116.0 * f[..., 1] - 16.0
    lab[..., 1] = 500.0 * (f[..., 0] - f[..., 1])
    lab[..., 2] = 200.0 * (f[..., 1] - f[..., 2])
    return lab


def lab_to_linear_srgb(lab: np.ndarray) -> np.ndarray:
    """CIELAB (..., 3), D65 -> linear sRGB (..., 3), unclipped (may leave [0, 1])."""
    lab = np.asarray(lab, np.float64)
    fy = (lab[..., 0] + 16.0) / 116.0
    f = np.stack([fy + lab[..., 1] / 500.0, fy, fy - lab[..., 2] / 200.0], axis=-1)
    xyz = np.where(f > _DELTA, f**3, 3 * _DELTA**2 * (f - 4.0 / 29.0)) * _WHITE_XYZ
    return xyz @ _XYZ_TO_RGB.T


# ---------------------------------------------------------------------------------------------
# ITA: individual typology angle (Chardon et al. 1991; classes of Del Bino et al. 2006)

ITA_CLASSES: tuple[tuple[str, float, float], ...] = (
    ("very light", 55.0, np.inf),
    ("light", 41.0, 55.0),
    ("intermediate", 28.0, 41.0),
    ("tan", 10.0, 28.0),
    ("brown", -30.0, 10.0),
    ("dark", -np.inf, -30.0),
)
"""(name, lower, upper) in degrees; the lower bound is inclusive."""


def ita_from_lab(l_star: np.ndarray | float, b_star: np.ndarray | float) -> np.ndarray:
    """ITA = arctan((L* - 50) / b*) * 180 / pi, in degrees.

    Written with arctan2, which equals the formula for b* > 0 (all skin) and extends it
    continuously through b* = 0 (ITA = +-90) instead of jumping sign.
    """
    return np.degrees(np.arctan2(np.asarray(l_star) - 50.0, np.asarray(b_star)))


def ita_degrees(linear_rgb: np.ndarray, face_mask: np.ndarray | None = None) -> float:
    """ITA of a linear sRGB albedo map (H, W, 3) from the median L* and b* over face_mask.

    face_mask: (H, W) bool, the skin texels; None uses all texels. Medians rather than means
    so that a few non-skin texels (brows, moles) barely move the angle.
    """
    rgb = np.asarray(linear_rgb)
    pixels = rgb.reshape(-1, 3) if face_mask is None else rgb[np.asarray(face_mask, bool)]
    if len(pixels) == 0:
        raise ValueError("ita_degrees: face_mask selects no texels")
    lab = linear_srgb_to_lab(pixels)
    return float(ita_from_lab(np.median(lab[:, 0]), np.median(lab[:, 2])))


def ita_class(ita: float) -> str:
    """The ITA skin-colour class: very light, light, intermediate, tan, brown or dark."""
    for name, lo, _ in ITA_CLASSES:  # lightest first
        if ita >= lo:
            return name
    return ITA_CLASSES[-1][0]


# ---------------------------------------------------------------------------------------------
# The lookup table over (melanin, haemoglobin)


@dataclass(frozen=True)
class SkinLUT:
    """rgb (N, N, 3) linear sRGB on a grid that is uniform in sqrt(fraction) on both axes.

    Grid node i of an axis with maximum x_max sits at x_max (i / (N - 1))^2: denser at low
    fractions, where the colour changes fastest (the bilinear error on this grid and on a
    uniform one, measured: ``docs/faces.md``, "The LUT").
    """

    rgb: np.ndarray
    melanin_max: float
    haemoglobin_max: float
    model: SkinModel

    def __call__(self, melanin: np.ndarray | float, haemoglobin: np.ndarray | float) -> np.ndarray:
        """Bilinear linear sRGB (..., 3); fractions are clipped to the table's range."""
        n_m, n_h = self.rgb.shape[:2]
        gm = np.sqrt(np.clip(np.asarray(melanin, np.float64) / self.melanin_max, 0.0, 1.0))
        gh = np.sqrt(np.clip(np.asarray(haemoglobin, np.float64) / self.haemoglobin_max, 0, 1))
        gm, gh = np.broadcast_arrays(gm * (n_m - 1), gh * (n_h - 1))
        i0 = np.minimum(gm.astype(np.int64), n_m - 2)
        j0 = np.minimum(gh.astype(np.int64), n_h - 2)
        fi = (gm - i0).astype(np.float32)[..., None]
        fj = (gh - j0).astype(np.float32)[..., None]
        t = self.rgb.reshape(-1, 3)
        k = i0 * n_h + j0  # flat index: one gather per corner is faster than 2-D indexing
        return (
            (t[k] * (1 - fj) + t[k + 1] * fj) * (1 - fi)
            + (t[k + n_h] * (1 - fj) + t[k + n_h + 1] * fj) * fi
        ).astype(np.float32)


def build_lut(n: int = 64, model: SkinModel = DEFAULT_MODEL) -> SkinLUT:
    """Evaluate the model on an n x n grid (no file I/O); a fraction of a second."""
    g = np.linspace(0.0, 1.0, n) ** 2
    mel, hb = np.meshgrid(MELANIN_RANGE[1] * g, HAEMOGLOBIN_RANGE[1] * g, indexing="ij")
    rgb = skin_rgb(mel, hb, model).astype(np.float32)
    return SkinLUT(rgb, MELANIN_RANGE[1], HAEMOGLOBIN_RANGE[1], model)


def save_lut(lut: SkinLUT, path: str | Path = LUT_PATH) -> None:
    """Write the LUT as a compressed .npz (atomic), with the model constants as JSON.

    The zip entries carry a fixed timestamp, so that rebuilding an unchanged table gives the
    same bytes (no spurious diff of the committed file).
    """
    from uvmaps.image_io import atomic_path

    arrays = {
        "rgb": lut.rgb,
        "melanin_max": np.float64(lut.melanin_max),
        "haemoglobin_max": np.float64(lut.haemoglobin_max),
        "model": np.array(json.dumps(asdict(lut.model), sort_keys=True)),
    }
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w") as archive:
            for name, array in arrays.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                with archive.open(info, "w") as f:
                    np.lib.format.write_array(f, np.asarray(array), allow_pickle=False)
        os.chmod(tmp, 0o644)  # a committed data file: readable by all, unlike mkstemp's 0600


@lru_cache(maxsize=4)
def load_lut(path: str | Path = LUT_PATH) -> SkinLUT:
    """Read the committed LUT (cached). Raises ValueError if it was built for other constants."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no skin LUT; build it with `python -m datagen.skin_spectral --rebuild`"
        )
    with np.load(path, allow_pickle=False) as data:
        model = SkinModel(**json.loads(str(data["model"])))
        lut = SkinLUT(
            np.ascontiguousarray(data["rgb"], np.float32),
            float(data["melanin_max"]),
            float(data["haemoglobin_max"]),
            model,
        )
    if model != DEFAULT_MODEL or (lut.melanin_max, lut.haemoglobin_max) != (
        MELANIN_RANGE[1],
        HAEMOGLOBIN_RANGE[1],
    ):
        raise ValueError(
            f"{path}: built for {model} and ranges ({lut.melanin_max}, {lut.haemoglobin_max}), "
            "not the current constants; rebuild with `python -m datagen.skin_spectral --rebuild`"
        )
    return lut


def lut_rgb(melanin: np.ndarray | float, haemoglobin: np.ndarray | float) -> np.ndarray:
    """Linear sRGB (..., 3) float32 of skin with these fractions, bilinear in the committed LUT.

    melanin in MELANIN_RANGE, haemoglobin in HAEMOGLOBIN_RANGE (clipped); arrays broadcast.
    About 1e-3 or better from the direct model (``skin_rgb``).
    """
    return load_lut()(melanin, haemoglobin)


def melanin_for_ita(
    ita: np.ndarray | float, haemoglobin: np.ndarray | float, lo: float = 0.01, hi: float = 0.5
) -> np.ndarray:
    """The melanin fraction whose uniform LUT colour has this ITA at this haemoglobin.

    ITA falls monotonically with melanin; the answer is clipped to [lo, hi]. Arrays broadcast.
    """
    ita, hb = np.broadcast_arrays(np.asarray(ita, np.float64), np.asarray(haemoglobin, np.float64))
    grid = np.linspace(np.sqrt(lo), np.sqrt(hi), 256) ** 2
    lab = linear_srgb_to_lab(lut_rgb(grid[None, :], hb.reshape(-1, 1)))
    curve = np.minimum.accumulate(ita_from_lab(lab[..., 0], lab[..., 2]), axis=1)
    out = np.array(
        [np.interp(-t, -c, grid) for t, c in zip(ita.ravel(), curve, strict=True)], dtype=np.float64
    )
    return out.reshape(ita.shape)


def _main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rebuild", action="store_true", help=f"rebuild {LUT_PATH}")
    parser.add_argument("--size", type=int, default=64, help="grid nodes per axis")
    args = parser.parse_args(argv)
    if args.rebuild:
        lut = build_lut(args.size)
        save_lut(lut)
        load_lut.cache_clear()
        print(f"wrote {LUT_PATH} ({lut.rgb.shape[0]}x{lut.rgb.shape[1]})")
    else:
        parser.print_help()


if __name__ == "__main__":
    _main()
