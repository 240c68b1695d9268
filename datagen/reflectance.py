"""Procedural, biophysical reflectance maps (Ad, As, N) for any face layout and resolution.

``generate_reflectance(layout, res, seed)`` draws one subject's parameters (sex, age, skin tone,
hair and greying, brows, beard, freckles, sun spots, moles, wrinkles, eye bags, skin oil ...;
:func:`sample_params`, correlated as faces are: age drives wrinkles, eye bags, greying, sun
spots and drier skin; sex drives beard, brow thickness and oil) and builds:

* ``diffuse_albedo`` (H, W, 3), linear sRGB in [0, 1]: per-texel melanin and haemoglobin maps
  (subject values, band-limited blotches, redder lips, cheeks and nose, darker eye surrounds,
  freckles, sun spots and moles) looked up in the biophysical LUT (:mod:`datagen.skin_spectral`),
  then brows, the lash line and the beard composited in a hair colour.
* ``specular_albedo`` (H, W, 1) in [0, 1]: the subject's oil level, higher on forehead, nose and
  chin by a subject's own factor, patchy, lower on lips, brows and beard.
* ``normals`` (H, W, 3): unit tangent-space normals, OpenGL convention (+X towards increasing
  u, +Y towards increasing v, i.e. up the texture), from a heightfield in millimetres of the
  face's shape beyond the morphable model (band-limited bumps, eye bags, the mentolabial
  groove), its lines (forehead, frown, crow's feet, nasolabial and marionette folds, lip lines)
  and pores.

Detail is band-limited: every map is made at a finer working resolution (four times ``res``
up to 256, at least ``res``), area-filtered and sampled down (normals as mean vectors,
renormalised), so that a 64-texel map holds what a 64-texel sensor would see of the finer
surface, without aliasing. Left and right halves are alike but not mirror copies: every random
field is a mix of a mirror-symmetric and an independent part with correlation
``LEFT_RIGHT_CORRELATION`` between the two sides, and every line is drawn per side.

Everything is vectorised over texels (loops only over a few lines or polyline segments).
The same layout, resolution and seed give identical bytes. Sources and distributions:
``docs/faces.md``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from datagen.face_layout import (
    FaceLayout,
    brow_polygon,
    face_regions,
    local_grid,
    polyline_distance,
    smoothstep,
    soft_polygon,
    uv_grid,
)
from datagen.skin_spectral import (
    HAEMOGLOBIN_RANGE,
    MELANIN_RANGE,
    ita_degrees,
    lut_rgb,
    melanin_for_ita,
)

__all__ = [
    "HAIR_COLOURS",
    "LEFT_RIGHT_CORRELATION",
    "FaceLayout",
    "Reflectance",
    "ReflectanceParams",
    "generate_reflectance",
    "height_to_normals",
    "sample_params",
    "smooth_noise",
    "working_resolution",
]

HAIR_COLOURS: dict[str, tuple[float, float, float]] = {
    "black": (0.018, 0.015, 0.013),
    "dark brown": (0.045, 0.028, 0.018),
    "brown": (0.11, 0.065, 0.038),
    "blond": (0.36, 0.26, 0.15),
    "red": (0.30, 0.10, 0.045),
    "grey": (0.32, 0.31, 0.30),
}
"""Linear sRGB hair albedos (dark hair is about 2-5 %, blond about 25-35 %)."""

ITA_SAMPLING_RANGE = (-65.0, 72.0)
"""Subjects' target ITA (degrees) is uniform here: all six ITA classes, dark to very light."""

AGE_RANGE = (18.0, 80.0)
"""Subjects' age in years, uniform."""

FACE_WIDTH_MM = 140.0
"""The face width (jaw end to jaw end, landmarks 0 and 16) in millimetres: the scale of every
size and depth given in millimetres."""

LEFT_RIGHT_CORRELATION = 0.8
"""Correlation between a random field's value on one side of the face and its mirror point,
and between the two sides' draws of a line's depth (docs/faces.md says why 0.8)."""

TONE_REGIONS = ("forehead", "cheeks", "nose", "chin", "eye_surround")
"""The regions of a subject's own tone offsets (region_tone: log melanin, region_red: log
haemoglobin), as sun exposure and vascularity differ from face to face."""

BEARD_STYLES = ("none", "shaved", "stubble", "moustache", "goatee", "full")
"""none: no beard growth; shaved: the shadow of shaved hair under the skin; stubble: short
follicle dots; moustache, goatee, full: grown hair in those regions."""
_BEARD_P_MALE = (0.08, 0.30, 0.30, 0.07, 0.10, 0.15)


@dataclass(frozen=True)
class ReflectanceParams:
    """One subject's parameters (all sampled by :func:`sample_params`; docs/faces.md gives
    each distribution and its source).

    sex: "female" or "male"; age_years in AGE_RANGE; age: the same in [0, 1].
    melanin, haemoglobin: base epidermal melanin and dermal blood volume fractions.
    blotch, red_blotch: std of the log-melanin / log-haemoglobin low-frequency noise.
    lip_redness, cheek_redness, nose_redness: haemoglobin multipliers (>= 1).
    lip_melanin: melanin multiplier on the lips, away from 1 (lighter or darker lips than the
    skin, so that they show at every tone); eye_darkening: around the eyes (>= 1).
    hair_rgb: linear hair albedo of brows and beard (greyed by ``grey``, the grey fraction).
    brow_density in [0, 1], brow_thickness (x the template band), brow_lift (eye widths).
    lash_line: darkening of the upper lid margin in [0, 1].
    beard_style: one of BEARD_STYLES; stubble: its density in [0, 1] (0 with "none").
    freckles, sun_spots, moles: spot counts.
    specular: base As; oiliness: T-zone As multiplier; oil_blotch: std of log-As patches.
    pore_strength: RMS slope scale of pores. shape_detail: RMS height (mm) of the face's
    band-limited shape beyond the morphable model. eye_bags: bulge height (mm) under the eyes.
    forehead_lines, frown_lines, crows_feet, nasolabial, marionette, mentolabial: line
    depths (mm). region_tone, region_red: log-melanin and log-haemoglobin offsets of the
    TONE_REGIONS. melasma: log-melanin step of centrofacial patches (0: none).
    """

    melanin: float
    haemoglobin: float
    target_ita: float
    blotch: float
    red_blotch: float
    lip_redness: float
    lip_melanin: float
    cheek_redness: float
    eye_darkening: float
    hair_rgb: tuple[float, float, float]
    brow_density: float
    stubble: float
    freckles: int
    moles: int
    specular: float
    oiliness: float
    pore_strength: float
    age: float
    sex: str = "female"
    age_years: float = 18.0
    nose_redness: float = 1.25
    grey: float = 0.0
    brow_thickness: float = 1.0
    brow_lift: float = 0.0
    lash_line: float = 0.4
    beard_style: str = "none"
    sun_spots: int = 0
    oil_blotch: float = 0.15
    shape_detail: float = 0.2
    eye_bags: float = 0.0
    forehead_lines: float = 0.05
    frown_lines: float = 0.0
    crows_feet: float = 0.0
    nasolabial: float = 0.3
    marionette: float = 0.0
    mentolabial: float = 0.3
    region_tone: tuple[float, ...] = (0.0,) * 5
    region_red: tuple[float, ...] = (0.0,) * 5
    melasma: float = 0.0

    def to_dict(self) -> dict:
        """JSON-ready dict (for a dataset manifest)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


@dataclass(eq=False)
class Reflectance:
    """Generated maps (row 0 = top of the texture) and the parameters behind them.

    diffuse_albedo: (H, W, 3) float32 linear sRGB in [0, 1].
    specular_albedo: (H, W, 1) float32 in [0, 1].
    normals: (H, W, 3) float32 unit tangent-space normals, OpenGL (+Y up the texture), z > 0.
    melanin, haemoglobin: the subject's base fractions; ita: ITA (degrees) of diffuse_albedo
    measured over the skin region (face without lips, brows, eyes).
    hair_cover: (H, W) float32 in [0, 1], the fraction of each texel's diffuse albedo that is
    hair (brows, lashes, beard) composited over the skin, for re-toning the skin only
    (:func:`datagen.skin_tone.match_skin_tone`).
    """

    diffuse_albedo: np.ndarray
    specular_albedo: np.ndarray
    normals: np.ndarray
    melanin: float
    haemoglobin: float
    ita: float
    params: ReflectanceParams
    hair_cover: np.ndarray | None = None


def _as_generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None:
        raise ValueError("pass a seed or a numpy.random.Generator (results must be reproducible)")
    return np.random.default_rng(int(rng))


def _ramp(x: float, lo: float, hi: float) -> float:
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


def _line_depth(rng: np.random.Generator, years: float, onset: float, full: float, mm: tuple):
    """A line's depth (mm): none before an onset age drawn around ``onset`` (sd 6 years),
    growing linearly to ``mm[1]`` at ``onset + full`` years, from ``mm[0]``; times a log-normal
    factor of sd 0.35 (people of one age differ)."""
    start = onset + 6.0 * rng.standard_normal()
    grow = _ramp(years, start, start + full)
    return float((mm[0] + (mm[1] - mm[0]) * grow) * np.exp(0.35 * rng.standard_normal()))


def sample_params(rng: np.random.Generator | int) -> ReflectanceParams:
    """Draw one subject's parameters; the skin tone is uniform in ITA over ITA_SAMPLING_RANGE,
    sex even, age uniform over AGE_RANGE (docs/faces.md: every distribution and its source)."""
    rng = _as_generator(rng)
    target_ita = float(rng.uniform(*ITA_SAMPLING_RANGE))
    haemoglobin = float(np.clip(0.02 * np.exp(0.35 * rng.standard_normal()), 0.006, 0.06))
    melanin = float(melanin_for_ita(target_ita, haemoglobin))
    light = target_ita > 30.0
    male = bool(rng.random() < 0.5)
    years = float(rng.uniform(*AGE_RANGE))
    age = (years - AGE_RANGE[0]) / (AGE_RANGE[1] - AGE_RANGE[0])
    hair_names = (
        ["black", "dark brown", "brown", "blond", "red"] if light else ["black", "dark brown"]
    )
    hair_p = [0.15, 0.3, 0.3, 0.17, 0.08] if light else [0.6, 0.4]
    hair = str(rng.choice(hair_names, p=hair_p))
    jitter = np.exp(0.15 * rng.standard_normal(3))
    base_hair = np.clip(np.array(HAIR_COLOURS[hair]) * jitter, 0, 1)
    # Greying: onset in the mid-thirties, spread of a decade; brows and beard follow the scalp.
    grey = _ramp(years, 34.0 + 8.0 * rng.standard_normal(), 75.0) * float(rng.uniform(0.5, 1))
    hair_rgb = tuple(
        float(c) for c in (1 - grey) * base_hair + grey * np.array(HAIR_COLOURS["grey"])
    )
    if male:
        style = str(rng.choice(BEARD_STYLES, p=_BEARD_P_MALE))
    else:
        style = "none"
    stubble = {"none": 0.0, "shaved": float(rng.uniform(0.2, 0.5))}.get(style)
    stubble = float(rng.uniform(0.45, 1.0)) if stubble is None else stubble
    freckle_p = 0.5 if light else 0.05
    freckles = int(rng.integers(40, 600) * (1.0 - 0.6 * age)) if rng.random() < freckle_p else 0
    sun_rate = 30.0 * _ramp(years, 35.0, 80.0) * (1.0 if light else 0.35)
    sun_spots = int(rng.poisson(sun_rate))
    # Melasma: mostly women, of intermediate skin tones (docs/faces.md).
    melasma_p = (0.15 if not male else 0.04) * (1.0 if -35.0 < target_ita < 45.0 else 0.3)
    # The vermilion has a thinner epidermis over denser capillaries than the skin: redder and,
    # on light skin, mostly darker than the skin around it; on darker skin more often darker
    # (hyperpigmented) than lighter (a pinker lip). Either way its melanin is 1.3 to 1.8 times
    # the skin's, or as many times less, so that the lips show where melanin masks the blood.
    darker_lips = rng.random() < (0.7 if light else 0.6)
    lip_step = float(rng.uniform(0.3, 0.65))
    lip_melanin = float(np.exp(lip_step if darker_lips else -lip_step))
    # Sebum: higher in men, falling with age (docs/faces.md); As follows the oil film.
    oil = (1.15 if male else 1.0) * (1.0 - 0.35 * age)
    specular = float(np.clip(0.14 * oil * np.exp(0.4 * rng.standard_normal()), 0.03, 0.5))
    return ReflectanceParams(
        melanin=melanin,
        haemoglobin=haemoglobin,
        target_ita=target_ita,
        blotch=float(rng.uniform(0.12, 0.3) * (1.0 + 0.5 * age)),
        red_blotch=float(rng.uniform(0.1, 0.35)),
        lip_redness=float(rng.uniform(2.5, 4.5)),
        lip_melanin=lip_melanin,
        cheek_redness=float(np.exp(rng.uniform(0.05, 0.8))),
        eye_darkening=float(np.exp(rng.uniform(0.1, 0.6) + (0.15 if not light else 0.0))),
        hair_rgb=hair_rgb,
        brow_density=float(np.clip(rng.uniform(0.5, 0.95) + (0.05 if male else 0.0), 0, 1)),
        stubble=stubble,
        freckles=freckles,
        moles=int(rng.integers(0, 7)),
        specular=specular,
        oiliness=float(rng.uniform(1.0, 2.6)),
        pore_strength=float(rng.uniform(0.6, 1.4) * (1.2 if male else 1.0)),
        age=age,
        sex="male" if male else "female",
        age_years=years,
        nose_redness=float(np.exp(rng.uniform(0.05, 0.6))),
        grey=grey,
        brow_thickness=float((1.2 if male else 0.9) * np.exp(0.18 * rng.standard_normal())),
        brow_lift=float(rng.uniform(-0.08, 0.1) - (0.04 if male else 0.0)),
        lash_line=float(rng.uniform(0.2, 0.6)),
        beard_style=style,
        sun_spots=sun_spots,
        oil_blotch=float(rng.uniform(0.15, 0.45)),
        shape_detail=float(rng.uniform(0.3, 0.85)),
        eye_bags=float((0.3 + 1.5 * _ramp(years, 28.0, 75.0)) * rng.uniform(0.5, 1.3)),
        forehead_lines=_line_depth(rng, years, 25.0, 40.0, (0.05, 0.5)),
        frown_lines=_line_depth(rng, years, 30.0, 35.0, (0.0, 0.4)) * (1.2 if male else 1.0),
        crows_feet=_line_depth(rng, years, 30.0, 35.0, (0.0, 0.3)),
        nasolabial=_line_depth(rng, years, 22.0, 45.0, (0.5, 2.5)),
        marionette=_line_depth(rng, years, 45.0, 30.0, (0.0, 0.9)),
        mentolabial=float(rng.uniform(0.3, 1.5)),
        region_tone=tuple(float(x) for x in 0.35 * rng.standard_normal(len(TONE_REGIONS))),
        melasma=float(rng.uniform(0.3, 0.7)) if rng.random() < melasma_p else 0.0,
        region_red=tuple(float(x) for x in 0.25 * rng.standard_normal(len(TONE_REGIONS))),
    )


def working_resolution(res: int) -> int:
    """The resolution the maps are made at before area filtering to ``res``: four times it up
    to 256 texels, never below ``res``, always a multiple of it."""
    return res * max(1, min(4, 256 // res))


# ---------------------------------------------------------------------------------------------
# Noise


def _catmull_rom_matrix(res: int, cells: int) -> np.ndarray:
    """(res, cells + 3) weights that interpolate a lattice at the texel centres."""
    x = 1.0 + (np.arange(res) + 0.5) / res * cells  # lattice units; node k at x = k
    i = np.floor(x).astype(np.int64)
    t = x - i
    w = np.stack(
        [
            0.5 * (-(t**3) + 2 * t**2 - t),
            0.5 * (3 * t**3 - 5 * t**2 + 2),
            0.5 * (-3 * t**3 + 4 * t**2 + t),
            0.5 * (t**3 - t**2),
        ],
        axis=1,
    )
    m = np.zeros((res, cells + 3))
    rows = np.arange(res)
    for k in range(4):
        m[rows, i - 1 + k] += w[:, k]
    return m


def smooth_noise(
    rng: np.random.Generator, res: int, cells: int = 6, octaves: int = 3, gain: float = 0.5
) -> np.ndarray:
    """Band-limited fractal noise (res, res), zero mean, unit std, float32.

    Octave k is a Gaussian lattice of cells * 2^k cells, Catmull-Rom interpolated (separable:
    two small matrix products). The random draws do not depend on res, so the same seed gives
    the same pattern at every resolution.
    """
    out = np.zeros((res, res))
    for k in range(octaves):
        c = cells * 2**k
        lattice = rng.standard_normal((c + 3, c + 3))
        m = _catmull_rom_matrix(res, c)
        out += gain**k * (m @ lattice @ m.T)
    out -= out.mean()
    return (out / max(out.std(), 1e-12)).astype(np.float32)


def _fine_noise(rng: np.random.Generator, res: int, sigma_px: tuple | float) -> np.ndarray:
    """Texel-scale Gaussian-filtered white noise, unit std (depends on res by nature)."""
    n = gaussian_filter(rng.standard_normal((res, res)), sigma_px, mode="wrap")
    return (n / max(n.std(), 1e-12)).astype(np.float32)


def _paired(rng: np.random.Generator, field) -> np.ndarray:
    """A random field whose value at (u, v) and at its mirror point (1 - u, v) correlate by
    LEFT_RIGHT_CORRELATION: the mirror-symmetric part of one draw of ``field(rng)`` mixed with
    a second, independent draw; unit std when the draws have it."""
    a, b = field(rng), field(rng)
    rho = LEFT_RIGHT_CORRELATION
    # For a unit-variance a, (a + mirror(a)) / sqrt(2) mixed as below has unit variance and a
    # correlation rho between mirror points when a's own mirror correlation is ~0.
    sym = (a + a[:, ::-1]) / np.sqrt(2.0)
    return (np.sqrt(rho) * sym + np.sqrt(1.0 - rho) * b).astype(np.float32)


def _side_factor(rng: np.random.Generator) -> tuple[float, float]:
    """Multipliers of a line's depth on the two sides, log-normal with sd 0.25 and correlation
    LEFT_RIGHT_CORRELATION (the sleep side's lines are deeper, the other a little less)."""
    z = rng.standard_normal(2)
    rho = LEFT_RIGHT_CORRELATION
    second = rho * z[0] + np.sqrt(1.0 - rho**2) * z[1]
    return float(np.exp(0.25 * z[0])), float(np.exp(0.25 * second))


def _spots(
    rng: np.random.Generator,
    res: int,
    count: int,
    weight: np.ndarray,
    radius_uv: tuple[float, float],
) -> np.ndarray:
    """Sum of `count` Gaussian spots of peak ~1 (sub-texel spots are averaged down) placed
    with probability proportional to weight (res, res); positions in continuous UV."""
    out = np.zeros((res, res))
    if count <= 0 or weight.max() <= 0:
        return out.astype(np.float32)
    # Rejection sampling in continuous UV: the same draws at every resolution.
    cand = rng.random((count * 8, 2))
    accept_u = rng.random(count * 8)
    radius = rng.uniform(*radius_uv, size=count * 8)
    amp = rng.uniform(0.4, 1.0, size=count * 8)
    cols = np.minimum((cand[:, 0] * res).astype(np.int64), res - 1)
    rows = np.minimum(((1.0 - cand[:, 1]) * res).astype(np.int64), res - 1)
    keep = np.flatnonzero(accept_u < weight[rows, cols] / weight.max())[:count]
    if len(keep) == 0:
        return out.astype(np.float32)
    sigma_px = np.maximum(radius[keep].mean() * res, 0.5)
    # A delta of mass 2 pi r^2 blurred by sigma has peak (r/sigma)^2: 1 when resolved.
    mass = amp[keep] * 2.0 * np.pi * (radius[keep] * res) ** 2
    np.add.at(out, (rows[keep], cols[keep]), mass)
    return gaussian_filter(out, sigma_px).astype(np.float32)


def _area_filter(x: np.ndarray, k: int) -> np.ndarray:
    """(S, S, ...) -> (S / k, S / k, ...): a Gaussian low-pass of sigma 0.35 k texels (the
    anti-aliasing filter) then the mean of each k x k block (the texel's footprint)."""
    if k == 1:
        return x
    sigma = (0.35 * k, 0.35 * k) + (0.0,) * (x.ndim - 2)
    y = gaussian_filter(np.asarray(x, np.float64), sigma, mode="nearest")
    s = y.shape[0] // k
    return y.reshape(s, k, s, k, *y.shape[2:]).mean(axis=(1, 3))


# ---------------------------------------------------------------------------------------------
# Maps


def _pigment_maps(
    p: ReflectanceParams, reg: dict, rng: np.random.Generator, res: int
) -> tuple[np.ndarray, np.ndarray]:
    """Melanin and haemoglobin fraction maps (res, res): log-domain sums of the effects."""
    # The vermilion is its own tissue: the skin's blotches stop at it (a third of them left).
    blotch = p.blotch * (1.0 - 0.67 * reg["lips_outer"])
    log_m = np.log(p.melanin) + blotch * _paired(
        rng, lambda g: smooth_noise(g, res, cells=5, octaves=3)
    )
    log_h = np.log(p.haemoglobin) + p.red_blotch * _paired(
        rng, lambda g: smooth_noise(g, res, cells=4, octaves=3)
    )
    log_m += np.log(p.eye_darkening) * reg["eye_surround"]
    log_m += np.log(p.lip_melanin) * reg["lips"]
    log_h += np.log(1.15) * reg["eye_surround"]  # venous blood under thin lid skin
    log_h += np.log(p.lip_redness) * reg["lips"]
    log_h += np.log(p.cheek_redness) * reg["cheeks"]
    log_h += np.log(p.nose_redness) * reg["nose"]
    for name, dm, dh in zip(TONE_REGIONS, p.region_tone, p.region_red, strict=True):
        log_m += dm * reg["tone_" + name]
        log_h += dh * reg["tone_" + name]
    freckle_weight = reg["face"] * (0.2 + reg["cheeks"] + reg["nose"] + 0.5 * reg["forehead"])
    freckles = _spots(rng, res, p.freckles, freckle_weight, (0.0025, 0.006))
    # Sun spots (solar lentigines): larger, on the sun-exposed forehead, cheeks and temples.
    sun_weight = reg["skin"] * (0.3 + reg["cheeks"] + reg["forehead"])
    sun = _spots(rng, res, p.sun_spots, sun_weight, (0.003, 0.008))
    moles = _spots(rng, res, p.moles, reg["skin"], (0.002, 0.0045))
    log_m += 0.9 * freckles + 0.7 * sun + 1.6 * moles
    if p.melasma > 0.0:
        centre = np.clip(reg["tone_cheeks"] + reg["tone_forehead"] + reg["tone_nose"], 0, 1)
        patches = smoothstep(_paired(rng, lambda g: smooth_noise(g, res, cells=9)), 0.0, 1.2)
        log_m += p.melasma * centre * patches
    melanin = np.clip(np.exp(log_m), 1e-3, MELANIN_RANGE[1])
    haemoglobin = np.clip(np.exp(log_h), 1e-3, HAEMOGLOBIN_RANGE[1])
    return melanin, haemoglobin


def _line_weight(line: np.ndarray, width: float, res: int) -> np.ndarray:
    """(res, res) Gaussian profile of width (UV) about a polyline, peak 1."""
    out = np.zeros((res, res))
    box = local_grid(line, 4.0 * width, res)
    if box is None:
        return out
    rows, cols, u, v = box
    dist, _ = polyline_distance(line, u, v)
    out[rows, cols] = np.exp(-0.5 * (dist / width) ** 2)
    return out


def _mouth_line(layout: FaceLayout, res: int) -> np.ndarray:
    """(res, res) darkening weight of the lip junction, the shadowed line between the lips:
    along the inner contour (60-64 and 64-68-60), 0.004 face widths wide."""
    inner = layout.landmarks_uv[60:68]
    width = max(0.004 * layout.face_width, 0.5 / res)
    upper = _line_weight(inner[0:5], width, res)
    lower = _line_weight(np.concatenate([inner[4:8], inner[:1]]), width, res)
    return np.maximum(upper, lower)


def _brows(p: ReflectanceParams, layout: FaceLayout, res: int) -> np.ndarray:
    """The subject's brow bands (res, res) in [0, 1]: the template's, lifted by brow_lift eye
    widths and thickened by brow_thickness about their landmark line."""
    lm = layout.landmarks_uv
    eye_w = 0.5 * (np.linalg.norm(lm[39] - lm[36]) + np.linalg.norm(lm[45] - lm[42]))
    fw = layout.face_width
    out = np.zeros((res, res), np.float32)
    for brow in (lm[17:22], lm[22:27]):
        line = brow + np.array([0.0, p.brow_lift * eye_w])
        poly = brow_polygon(line, eye_w, lm[27, 0])
        centre = np.concatenate([line, line[::-1]])
        poly = centre + p.brow_thickness * (poly - centre)
        out = np.maximum(out, soft_polygon(poly, res, 0.006 * fw))
    return out


def _beard(p: ReflectanceParams, layout: FaceLayout, reg: dict, res: int) -> np.ndarray:
    """Where the beard grows for the subject's style (res, res) in [0, 1]."""
    if p.beard_style in ("none", "stubble", "full"):
        return reg["beard"]
    lm = layout.landmarks_uv
    fw = layout.face_width
    u, v = uv_grid(res)
    mouth_w = np.linalg.norm(lm[54] - lm[48])
    above_mouth = smoothstep(v, lm[51, 1] - 0.01 * fw, lm[51, 1] + 0.01 * fw)
    near_mouth = np.exp(-0.5 * ((u - lm[51, 0]) / (0.55 * mouth_w)) ** 2)
    moustache = reg["beard"] * above_mouth * near_mouth
    if p.beard_style == "moustache":
        return moustache
    chin = np.exp(-0.5 * ((u - lm[8, 0]) / (0.5 * mouth_w)) ** 2) * (1.0 - above_mouth)
    return np.maximum(moustache, reg["beard"] * chin)


def _diffuse_map(
    p: ReflectanceParams, layout: FaceLayout, reg: dict, rng: np.random.Generator, res: int
) -> tuple[np.ndarray, np.ndarray]:
    """Diffuse albedo (res, res, 3) and its hair cover (res, res) (see :class:`Reflectance`)."""
    melanin, haemoglobin = _pigment_maps(p, reg, rng, res)
    rgb = lut_rgb(melanin, haemoglobin).astype(np.float64)
    hair = np.asarray(p.hair_rgb)
    fw = layout.face_width
    # Brows: hair colour with a strand-like (horizontally stretched) density, ~0.3 mm strands.
    strands = _fine_noise(rng, res, (0.0004 * res, 0.0012 * res))
    brow = reg["brows"] * np.clip(p.brow_density + 0.35 * strands, 0.0, 1.0)
    rgb = rgb * (1.0 - brow[..., None]) + hair * brow[..., None]
    cover = brow
    # The lash line: the upper lids' margins (36-39, 42-45), about 1 mm, in dark lash colour.
    lm = layout.landmarks_uv
    width = max(0.007 * fw, 0.5 / res)
    lash = np.maximum(_line_weight(lm[36:40], width, res), _line_weight(lm[42:46], width, res))
    lash = p.lash_line * lash * (1.0 - reg["eyes"])
    lash_rgb = np.minimum(hair, 0.03)
    rgb = rgb * (1.0 - lash[..., None]) + lash_rgb * lash[..., None]
    cover = 1.0 - (1.0 - cover) * (1.0 - lash)
    # Beard: follicle dots (~0.4 mm) in hair colour plus a blue-grey shadow of hair under skin.
    if p.stubble > 0.0:
        # An irregular edge (the region's soft edge cut by band-limited noise) and patchy growth.
        region = reg["beard_grown"]
        edge = smoothstep(region + 0.2 * smooth_noise(rng, res, cells=24, octaves=2), 0.35, 0.75)
        beard = p.stubble * region * edge
        dots = np.clip((_fine_noise(rng, res, 0.0006 * res) - 0.6) / 0.9, 0.0, 1.0)
        strands = np.clip(0.75 + 0.35 * _fine_noise(rng, res, (0.0005 * res, 0.0015 * res)), 0, 1)
        full = 0.8 if p.beard_style in ("full", "goatee", "moustache") else 0.0
        shadow = 1.0 - beard[..., None] * np.array([0.28, 0.24, 0.16])
        mix = (beard * ((0.8 - full) * dots + full * strands))[..., None]
        rgb = (rgb * shadow) * (1.0 - mix) + hair * mix
        cover = 1.0 - (1.0 - cover) * (1.0 - mix[..., 0])
    # The lip junction (the mouth line) is in shadow even at rest: darken it.
    mouth = np.maximum(reg["mouth"], _mouth_line(layout, res))
    rgb *= 1.0 - 0.45 * mouth[..., None]
    return np.clip(rgb, 0.0, 1.0), np.clip(cover, 0, 1)


def _specular_map(
    p: ReflectanceParams, layout: FaceLayout, reg: dict, rng: np.random.Generator, res: int
) -> np.ndarray:
    spec = p.specular * (1.0 + (p.oiliness - 1.0) * reg["tzone"])
    spec *= 1.0 - 0.45 * reg["lips"]
    spec *= 1.0 - 0.6 * reg["brows"]
    if p.stubble > 0.0:
        spec *= 1.0 - 0.5 * p.stubble * reg["beard_grown"]
    spec *= np.exp(p.oil_blotch * _paired(rng, lambda g: smooth_noise(g, res, cells=6, octaves=2)))
    spec *= np.exp(0.08 * _fine_noise(rng, res, 0.0025 * res))
    return np.clip(spec, 0.0, 1.0)[..., None]


def _groove(distance: np.ndarray, width: float, depth: float) -> np.ndarray:
    """Gaussian groove of width (UV) and depth (UV)."""
    return -depth * np.exp(-0.5 * (distance / width) ** 2)


def _add_crease(
    h: np.ndarray, points: np.ndarray, width: float, depth: float, taper: float, res: int
) -> None:
    """Add (in place) a groove along a polyline, faded to 0 at its ends by sin(pi t)^taper;
    evaluated only within 4 widths of the polyline."""
    box = local_grid(points, 4.0 * width, res)
    if box is None:
        return
    rows, cols, u, v = box
    dist, t = polyline_distance(points, u, v)
    h[rows, cols] += _groove(dist, width, depth) * np.sin(np.pi * t) ** taper


def _add_fold(
    h: np.ndarray, points: np.ndarray, width: float, depth: float, side: float, res: int
) -> None:
    """A fold (in place): a groove along a polyline with a rounded bulge (three widths wide)
    on the ``side`` (+1: towards +u) of it, as the cheek's fat lies over a nasolabial fold."""
    box = local_grid(points, 12.0 * width, res)
    if box is None:
        return
    rows, cols, u, v = box
    dist, t = polyline_distance(points, u, v)
    taper = np.sin(np.pi * t) ** 0.6
    lateral = np.sign((u - np.interp(v, points[::-1, 1], points[::-1, 0])) * side)
    bulge = np.where(lateral > 0, np.exp(-0.5 * ((dist - 3.0 * width) / (3.0 * width)) ** 2), 0)
    h[rows, cols] += depth * (0.6 * bulge + _groove(dist, width, 1.0)) * taper


def _lines(p: ReflectanceParams, layout: FaceLayout, reg: dict, rng, res: int) -> np.ndarray:
    """Heightfield (UV units) of the face's lines: forehead, frown, crow's feet, nasolabial,
    marionette and mentolabial; each side's depth times its own factor (:func:`_side_factor`)."""
    lm = layout.landmarks_uv
    fw = layout.face_width
    mm = fw / FACE_WIDTH_MM
    eye_w = np.linalg.norm(lm[39] - lm[36])
    u, v = uv_grid(res)
    h = np.zeros((res, res))
    centre_u = lm[27, 0]
    # Forehead: 2-5 horizontal, gently waving lines ~10 mm apart above the brows.
    brow_top = lm[17:27, 1].max()
    # Each line is broken: its depth along u is modulated by band-limited noise, its centre
    # and extent drawn per line, so that the lines do not read as parallel rulings.
    n_lines = 1 + round(3 * p.age + rng.uniform(0.0, 1.0))
    left, right = _side_factor(rng)
    side = np.where(u < centre_u, left, right)
    forehead = np.zeros((res, res))
    spacing = mm * rng.uniform(8.0, 13.0)
    for k in range(n_lines):
        v0 = brow_top + mm * 8.0 + spacing * (k + 0.25 * rng.standard_normal())
        wave = 1.5 * mm * np.sin(2 * np.pi * rng.uniform(1.0, 3.0) * u + rng.uniform(0, 6.3))
        bow = 0.25 * ((u - centre_u) / fw) ** 2 * fw
        mid = centre_u + 0.06 * fw * rng.standard_normal()
        extent = np.exp(-0.5 * ((u - mid) / (fw * rng.uniform(0.1, 0.24))) ** 2)
        broken = np.clip(0.6 + 0.8 * smooth_noise(rng, res, cells=7, octaves=2), 0.0, 1.5)
        depth = p.forehead_lines * mm * rng.uniform(0.6, 1.0)
        forehead += _groove(v - (v0 + wave - bow), 1.0 * mm, depth) * extent * broken
    h += forehead * side * reg["forehead"]
    # Frown (glabellar) lines: two short vertical grooves between the brow heads.
    for s, f in zip((-1.0, 1.0), _side_factor(rng), strict=True):
        x = centre_u + s * mm * (6.0 + 2.0 * rng.standard_normal())
        base = np.array([x, brow_top - 6.0 * mm])
        line = np.stack([base, base + np.array([-s * 2.0 * mm, 18.0 * mm])])
        _add_crease(h, line, 0.8 * mm, p.frown_lines * mm * f, 1.0, res)
    # Crow's feet: short rays fanning out of the outer eye corners.
    for (corner, outward), f in zip(
        ((lm[36], -1.0), (lm[45], 1.0)), _side_factor(rng), strict=True
    ):
        for angle in np.radians([-35.0, -15.0, 5.0, 25.0]) + 0.1 * rng.standard_normal(4):
            d = np.array([outward * np.cos(angle), np.sin(angle)])
            start = corner + 0.12 * eye_w * d
            end = start + rng.uniform(0.35, 0.6) * eye_w * d
            depth = p.crows_feet * mm * f * rng.uniform(0.6, 1.0)
            _add_crease(h, np.stack([start, end]), 0.7 * mm, depth, 1.0, res)
    # Nasolabial folds: a bowed curve from above the nose wing to beside the mouth corner,
    # the cheek bulging over it; marionette lines: down from the mouth corners.
    nose_w = np.linalg.norm(lm[35] - lm[31])
    sides = ((lm[31], lm[48], -1.0), (lm[35], lm[54], 1.0))
    for (wing, corner, s), f in zip(sides, _side_factor(rng), strict=True):
        p0 = wing + np.array((s * 0.2 * nose_w, 0.03 * fw))
        p2 = corner + np.array((s * 0.07 * fw, -0.06 * fw))
        p1 = np.array([p0[0] + s * 0.06 * fw, 0.5 * (p0[1] + p2[1])])
        t = np.linspace(0.0, 1.0, 13)[:, None]
        curve = (1 - t) ** 2 * p0 + 2 * t * (1 - t) * p1 + t**2 * p2
        _add_fold(h, curve, 3.0 * mm, p.nasolabial * mm * f, s, res)
        start = corner + np.array((s * 2.0 * mm, -2.0 * mm))
        end = start + np.array((s * 4.0 * mm, -22.0 * mm))
        _add_crease(h, np.stack([start, end]), 1.2 * mm, p.marionette * mm * f, 0.8, res)
    # The mentolabial sulcus: the horizontal groove between the lower lip and the chin.
    mouth_w = np.linalg.norm(lm[54] - lm[48])
    y = lm[57, 1] - 0.35 * (lm[57, 1] - lm[8, 1])
    line = np.array(
        [
            [lm[57, 0] - 0.45 * mouth_w, y + 2 * mm],
            [lm[57, 0], y],
            [lm[57, 0] + 0.45 * mouth_w, y + 2 * mm],
        ]
    )
    _add_crease(h, line, 2.5 * mm, p.mentolabial * mm, 0.7, res)
    return h * reg["detail"]


def _shape(p: ReflectanceParams, layout: FaceLayout, reg: dict, rng, res: int) -> np.ndarray:
    """Heightfield (UV units) of the face's shape beyond the morphable model: band-limited
    bumps (wavelengths ~1-4 cm, RMS shape_detail mm) and eye bags (a bulge under each lower lid
    over the tear trough)."""
    lm = layout.landmarks_uv
    fw = layout.face_width
    mm = fw / FACE_WIDTH_MM
    bumps = _paired(rng, lambda g: smooth_noise(g, res, cells=10, octaves=2, gain=0.6))
    h = p.shape_detail * mm * bumps
    u, v = uv_grid(res)
    for eye, f in zip((lm[36:42], lm[42:48]), _side_factor(rng), strict=True):
        c = eye.mean(axis=0)
        eye_w = np.linalg.norm(eye[3] - eye[0])
        bag = np.array([c[0], eye[:, 1].min() - 5.0 * mm])
        q = ((u - bag[0]) / (0.45 * eye_w)) ** 2 + ((v - bag[1]) / (3.0 * mm)) ** 2
        trough = ((u - bag[0]) / (0.55 * eye_w)) ** 2 + ((v - bag[1] + 6.0 * mm) / (2.0 * mm)) ** 2
        h += p.eye_bags * mm * f * (np.exp(-0.5 * q) - 0.5 * np.exp(-0.5 * trough))
    return h * reg["detail"]


def _heightfield(
    p: ReflectanceParams, layout: FaceLayout, reg: dict, rng: np.random.Generator, res: int
) -> np.ndarray:
    """Total heightfield in UV units (a unit step of u is one texture width) at res."""
    # Pores: ~0.2 mm band-pass pits, denser on nose and cheeks, scaled to an RMS slope. At a
    # working resolution below 256 a pore is sub-texel: its normal variation averages out.
    sigma = 0.7 * max(1.0, res / 256.0)
    band = _fine_noise(rng, res, sigma) - 0.6 * _fine_noise(rng, res, 2.3 * sigma)
    gr, gc = np.gradient(band)
    rms_slope_per_texel = np.sqrt(np.mean(gr**2 + gc**2))
    density = np.clip(0.6 + 0.9 * (reg["nose"] + reg["cheeks"]) - 0.5 * reg["lips"], 0.2, 1.6)
    slope = 0.12 * p.pore_strength * min(1.0, res / 256.0)
    h = slope * density * band / (rms_slope_per_texel * res)
    # Vertical lines on the lips.
    lip_lines = _fine_noise(rng, res, (0.01 * res, 0.002 * res))
    h += 0.1 * reg["lips"] * lip_lines / max(res, 256)
    h += _lines(p, layout, reg, rng, res)
    h += _shape(p, layout, reg, rng, res)
    # Moles are slightly raised.
    moles = _spots(rng, res, p.moles, reg["skin"], (0.002, 0.004))
    h += 0.002 * layout.face_width * moles
    return h


def height_to_normals(height: np.ndarray) -> np.ndarray:
    """Tangent-space unit normals (H, W, 3) float32, OpenGL convention, of a heightfield.

    height: (H, W) in UV units (du = 1 / W per column, dv = 1 / H per row), row 0 at the top.
    n = normalise(-dh/du, -dh/dv, 1) by central differences; since v falls as the row index
    grows, dh/dv = -dh/drow * H. A height rising towards the top of the texture tilts the
    normal down the texture (n_y < 0), as the surface z = h(u, v) then faces -v.
    """
    h = np.asarray(height, np.float64)
    d_row, d_col = np.gradient(h)
    dh_du = d_col * h.shape[1]
    dh_dv = -d_row * h.shape[0]
    n = np.stack([-dh_du, -dh_dv, np.ones_like(h)], axis=-1)
    return (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)


def generate_reflectance(
    layout: FaceLayout,
    res: int,
    rng: np.random.Generator | int | None = None,
    params: ReflectanceParams | None = None,
) -> Reflectance:
    """One subject's reflectance maps at res x res for this UV layout.

    rng: a seed or a numpy Generator (required: outputs must be reproducible). params: fixed
    parameters (e.g. from :func:`sample_params` with some fields replaced); None draws them
    from rng first. The noise is drawn from rng after the parameters, always in the same order.
    The maps are made at :func:`working_resolution` and area-filtered down to res.
    """
    if res < 4:
        raise ValueError(f"res must be at least 4, got {res}")
    rng = _as_generator(rng)
    params = sample_params(rng) if params is None else params
    work = working_resolution(res)
    k = work // res
    fine = layout.resized(work)
    reg = dict(face_regions(fine, work))
    reg["brows"] = _brows(params, fine, work) * reg["face"]
    reg["beard_grown"] = _beard(params, fine, reg, work)  # where this subject's beard grows
    # Geometric detail fades out over ~1 cm outside the face region instead of stopping at it.
    mm = fine.face_width / FACE_WIDTH_MM * work
    spread = gaussian_filter(fine.face_mask.astype(np.float64), 6.0 * mm, mode="constant")
    reg["detail"] = smoothstep(spread, 0.05, 0.6)
    # Tone regions and the T-zone with 8-10 mm soft edges: skin tone changes gradually.
    for name in TONE_REGIONS:
        reg["tone_" + name] = gaussian_filter(reg[name], 8.0 * mm, mode="nearest")
    tzone = np.clip(reg["forehead"] + reg["nose"] + reg["chin"], 0.0, 1.0)
    reg["tzone"] = gaussian_filter(tzone, 10.0 * mm, mode="nearest")
    diffuse, hair_cover = _diffuse_map(params, fine, reg, rng, work)
    specular = _specular_map(params, fine, reg, rng, work)
    height = _heightfield(params, fine, reg, rng, work)
    diffuse = np.clip(_area_filter(diffuse, k), 0.0, 1.0).astype(np.float32)
    hair_cover = np.clip(_area_filter(hair_cover, k), 0.0, 1.0).astype(np.float32)
    specular = np.clip(_area_filter(specular, k), 0.0, 1.0).astype(np.float32)
    n = _area_filter(height_to_normals(height), k)
    normals = (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)
    layout = layout.resized(res)
    coarse = face_regions(layout, res)
    skin = (coarse["skin"] > 0.5) & layout.face_mask & (_area_filter(reg["brows"], k) < 0.2)
    if params.stubble > 0.0:
        skin &= coarse["beard"] < 0.2
    ita = ita_degrees(diffuse, skin if skin.any() else layout.face_mask)
    return Reflectance(
        diffuse_albedo=diffuse,
        specular_albedo=specular,
        normals=normals,
        melanin=params.melanin,
        haemoglobin=params.haemoglobin,
        ita=ita,
        params=params,
        hair_cover=hair_cover,
    )
