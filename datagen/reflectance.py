"""Procedural, biophysical reflectance maps (Ad, As, N) for any face layout and resolution.

``generate_reflectance(layout, res, seed)`` draws one subject's parameters (skin tone, hair,
stubble, freckles, age ...) and builds:

* ``diffuse_albedo`` (H, W, 3), linear sRGB in [0, 1]: per-texel melanin and haemoglobin maps
  (subject values, band-limited blotches, redder lips and cheeks, darker eye surrounds,
  freckles and moles) looked up in the biophysical LUT (:mod:`datagen.skin_spectral`), then
  brows and stubble composited in a hair colour.
* ``specular_albedo`` (H, W, 1) in [0, 1]: oilier forehead, nose and chin, lower on lips,
  brows and stubble, with noise.
* ``normals`` (H, W, 3): unit tangent-space normals, OpenGL convention (+X towards increasing
  u, +Y towards increasing v, i.e. up the texture), from a heightfield of pores, lip lines,
  wrinkles (forehead lines, crow's feet, nasolabial folds) and moles by central differences.

Everything is vectorised over texels (loops only over a few wrinkles or polyline segments).
The same layout, resolution and seed give identical bytes. See ``docs/faces.md``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from datagen.face_layout import FaceLayout, face_regions, local_grid, polyline_distance, uv_grid
from datagen.skin_spectral import (
    HAEMOGLOBIN_RANGE,
    MELANIN_RANGE,
    ita_degrees,
    lut_rgb,
    melanin_for_ita,
)

__all__ = [
    "HAIR_COLOURS",
    "FaceLayout",
    "Reflectance",
    "ReflectanceParams",
    "generate_reflectance",
    "height_to_normals",
    "sample_params",
    "smooth_noise",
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


@dataclass(frozen=True)
class ReflectanceParams:
    """One subject's parameters (all sampled by :func:`sample_params`).

    melanin, haemoglobin: base epidermal melanin and dermal blood volume fractions.
    blotch, red_blotch: std of the log-melanin / log-haemoglobin low-frequency noise.
    lip_redness, cheek_redness: haemoglobin multipliers on lips and cheeks (>= 1).
    lip_melanin: melanin multiplier on the lips, away from 1 (lighter or darker lips than the
    skin, so that they show at every tone); eye_darkening: around the eyes (>= 1).
    hair_rgb: linear hair albedo for brows and stubble; brow_density in [0, 1].
    stubble: beard density in [0, 1] (0 = clean-shaven or no beard).
    freckles, moles: spot counts. specular: base As; oiliness: T-zone As multiplier.
    pore_strength: RMS slope scale of pores; age in [0, 1]: wrinkle depth and count.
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
    hair (brows, stubble) composited over the skin, for re-toning the skin only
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


def sample_params(rng: np.random.Generator | int) -> ReflectanceParams:
    """Draw one subject's parameters; the skin tone is uniform in ITA over ITA_SAMPLING_RANGE."""
    rng = _as_generator(rng)
    target_ita = float(rng.uniform(*ITA_SAMPLING_RANGE))
    haemoglobin = float(np.clip(0.02 * np.exp(0.35 * rng.standard_normal()), 0.006, 0.06))
    melanin = float(melanin_for_ita(target_ita, haemoglobin))
    light = target_ita > 30.0
    hair_names = (
        ["black", "dark brown", "brown", "blond", "red"] if light else ["black", "dark brown"]
    )
    hair_p = [0.15, 0.3, 0.3, 0.17, 0.08] if light else [0.6, 0.4]
    hair = str(rng.choice(hair_names, p=hair_p))
    age = float(rng.uniform(0.0, 1.0))
    if age > 0.8 and rng.random() < 0.5:
        hair = "grey"
    jitter = np.exp(0.15 * rng.standard_normal(3))
    hair_rgb = tuple(float(c) for c in np.clip(np.array(HAIR_COLOURS[hair]) * jitter, 0, 1))
    stubble = float(rng.uniform(0.3, 1.0)) if rng.random() < 0.35 else 0.0
    freckle_p = 0.5 if light else 0.05
    freckles = int(rng.integers(20, 250)) if rng.random() < freckle_p else 0
    # The vermilion has a thinner epidermis over denser capillaries than the skin: redder and,
    # on light skin, mostly darker than the skin around it; on darker skin more often darker
    # (hyperpigmented) than lighter (a pinker lip). Either way its melanin is 1.3 to 1.8 times
    # the skin's, or as many times less, so that the lips show where melanin masks the blood.
    darker_lips = rng.random() < (0.7 if light else 0.6)
    lip_step = float(rng.uniform(0.25, 0.6))
    lip_melanin = float(np.exp(lip_step if darker_lips else -lip_step))
    return ReflectanceParams(
        melanin=melanin,
        haemoglobin=haemoglobin,
        target_ita=target_ita,
        blotch=float(rng.uniform(0.04, 0.14)),
        red_blotch=float(rng.uniform(0.1, 0.3)),
        lip_redness=float(rng.uniform(2.5, 4.5)),
        lip_melanin=lip_melanin,
        cheek_redness=float(rng.uniform(1.05, 1.8)),
        eye_darkening=float(rng.uniform(1.15, 1.7)),
        hair_rgb=hair_rgb,
        brow_density=float(rng.uniform(0.55, 0.95)),
        stubble=stubble,
        freckles=freckles,
        moles=int(rng.integers(0, 5)),
        specular=float(rng.uniform(0.10, 0.22)),
        oiliness=float(rng.uniform(1.2, 1.8)),
        pore_strength=float(rng.uniform(0.6, 1.4)),
        age=age,
    )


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


# ---------------------------------------------------------------------------------------------
# Maps


def _pigment_maps(
    p: ReflectanceParams, reg: dict, rng: np.random.Generator, res: int
) -> tuple[np.ndarray, np.ndarray]:
    """Melanin and haemoglobin fraction maps (res, res): log-domain sums of the effects."""
    log_m = np.log(p.melanin) + p.blotch * smooth_noise(rng, res, cells=5, octaves=3)
    log_h = np.log(p.haemoglobin) + p.red_blotch * smooth_noise(rng, res, cells=4, octaves=3)
    log_m += np.log(p.eye_darkening) * reg["eye_surround"]
    log_m += np.log(p.lip_melanin) * reg["lips"]
    log_h += np.log(1.15) * reg["eye_surround"]  # venous blood under thin lid skin
    log_h += np.log(p.lip_redness) * reg["lips"]
    log_h += np.log(p.cheek_redness) * reg["cheeks"]
    log_h += np.log(1.25) * reg["nose"]
    freckle_weight = reg["face"] * (0.2 + reg["cheeks"] + reg["nose"] + 0.5 * reg["forehead"])
    freckles = _spots(rng, res, p.freckles, freckle_weight, (0.0012, 0.003))
    moles = _spots(rng, res, p.moles, reg["skin"], (0.002, 0.0045))
    log_m += 0.9 * freckles + 1.6 * moles
    melanin = np.clip(np.exp(log_m), 1e-3, MELANIN_RANGE[1])
    haemoglobin = np.clip(np.exp(log_h), 1e-3, HAEMOGLOBIN_RANGE[1])
    return melanin, haemoglobin


def _mouth_line(layout: FaceLayout, res: int) -> np.ndarray:
    """(res, res) darkening weight of the lip junction, the shadowed line between the lips.

    A line along the inner contour (60-64 and 64-68-60) about 0.004 face widths wide; below
    0.7 texel it is widened keeping its area (its integrated darkness), as a low-pass would,
    so that the line survives at 64 texels instead of vanishing between texel centres.
    """
    lm = layout.landmarks_uv
    width = 0.004 * layout.face_width
    w = max(width, 0.7 / res)
    out = np.zeros((res, res))
    inner = lm[60:68]
    for line in (inner[0:5], np.concatenate([inner[4:8], inner[:1]])):
        box = local_grid(line, 4.0 * w, res)
        if box is None:
            continue
        rows, cols, u, v = box
        dist, _ = polyline_distance(line, u, v)
        out[rows, cols] = np.maximum(out[rows, cols], np.exp(-0.5 * (dist / w) ** 2))
    return np.clip(out * width / w, 0.0, 1.0)


def _diffuse_map(
    p: ReflectanceParams, layout: FaceLayout, reg: dict, rng: np.random.Generator, res: int
) -> tuple[np.ndarray, np.ndarray]:
    """Diffuse albedo (res, res, 3) and its hair cover (res, res) (see :class:`Reflectance`)."""
    melanin, haemoglobin = _pigment_maps(p, reg, rng, res)
    rgb = lut_rgb(melanin, haemoglobin).astype(np.float64)
    hair = np.asarray(p.hair_rgb)
    # Brows: hair colour with a strand-like (horizontally stretched) density.
    strands = _fine_noise(rng, res, (0.4, 1.2))
    brow = reg["brows"] * np.clip(p.brow_density + 0.35 * strands, 0.0, 1.0)
    rgb = rgb * (1.0 - brow[..., None]) + hair * brow[..., None]
    cover = brow
    # Stubble: sparse follicle dots in hair colour plus a blue-grey shadow of hair under skin.
    if p.stubble > 0.0:
        beard = p.stubble * reg["beard"]
        dots = np.clip((_fine_noise(rng, res, 0.6) - 0.6) / 0.9, 0.0, 1.0)
        shadow = 1.0 - beard[..., None] * np.array([0.28, 0.24, 0.16])
        mix = (0.8 * beard * dots)[..., None]
        rgb = (rgb * shadow) * (1.0 - mix) + hair * mix
        cover = 1.0 - (1.0 - cover) * (1.0 - mix[..., 0])
    # The lip junction (the mouth line) is in shadow even at rest: darken it.
    mouth = np.maximum(reg["mouth"], _mouth_line(layout, res))
    rgb *= 1.0 - 0.45 * mouth[..., None]
    return np.clip(rgb, 0.0, 1.0).astype(np.float32), np.clip(cover, 0, 1).astype(np.float32)


def _specular_map(
    p: ReflectanceParams, reg: dict, rng: np.random.Generator, res: int
) -> np.ndarray:
    tzone = np.clip(reg["forehead"] + reg["nose"] + reg["chin"], 0.0, 1.0)
    spec = p.specular * (1.0 + (p.oiliness - 1.0) * tzone)
    spec *= 1.0 - 0.45 * reg["lips"]
    spec *= 1.0 - 0.6 * reg["brows"]
    spec *= 1.0 - 0.35 * p.stubble * reg["beard"]
    spec *= np.exp(0.18 * smooth_noise(rng, res, cells=8, octaves=2))
    spec *= np.exp(0.08 * _fine_noise(rng, res, 0.7))
    return np.clip(spec, 0.0, 1.0).astype(np.float32)[..., None]


def _groove(distance: np.ndarray, width: float, slope: float, res: int) -> np.ndarray:
    """Gaussian groove of width (UV) and peak slope; wider than 0.6 texel when unresolved,
    keeping its depth, so that the slope drops as a low-pass would."""
    depth = slope * width / 0.607  # the max slope of depth * exp(-x^2 / 2w^2) is 0.607 depth/w
    w = max(width, 0.6 / res)
    return -depth * np.exp(-0.5 * (distance / w) ** 2)


def _add_crease(
    h: np.ndarray, points: np.ndarray, width: float, slope: float, taper: float, res: int
) -> None:
    """Add (in place) a groove along a polyline, faded to 0 at its ends by sin(pi t)^taper;
    evaluated only within 4 widths of the polyline."""
    box = local_grid(points, 4.0 * max(width, 0.6 / res), res)
    if box is None:
        return
    rows, cols, u, v = box
    dist, t = polyline_distance(points, u, v)
    h[rows, cols] += _groove(dist, width, slope, res) * np.sin(np.pi * t) ** taper


def _wrinkles(p: ReflectanceParams, layout: FaceLayout, reg: dict, rng, res: int) -> np.ndarray:
    """Heightfield (UV units) of forehead lines, crow's feet and nasolabial folds."""
    lm = layout.landmarks_uv
    fw = layout.face_width
    eye_w = np.linalg.norm(lm[39] - lm[36])
    u, v = uv_grid(res)
    h = np.zeros((res, res))
    # Forehead: horizontal, gently waving lines above the brows.
    brow_top = lm[17:27, 1].max()
    n_lines = 2 + round(3 * p.age)
    centre_u = lm[27, 0]
    for k in range(n_lines):
        v0 = brow_top + fw * (0.04 + 0.035 * k + 0.008 * rng.standard_normal())
        wave = 0.006 * fw * np.sin(2 * np.pi * rng.uniform(1.0, 2.5) * u + rng.uniform(0, 6.3))
        bow = 0.25 * ((u - centre_u) / fw) ** 2 * fw
        extent = np.exp(-0.5 * ((u - centre_u) / (fw * rng.uniform(0.16, 0.26))) ** 2)
        slope = (0.15 + 0.45 * p.age) * rng.uniform(0.6, 1.0)
        h += _groove(v - (v0 + wave - bow), 0.0035 * fw, slope, res) * extent
    h *= reg["forehead"]
    # Crow's feet: short rays fanning out of the outer eye corners.
    for corner, outward in ((lm[36], -1.0), (lm[45], 1.0)):
        for angle in np.radians([-35.0, -15.0, 5.0, 25.0]) + 0.1 * rng.standard_normal(4):
            d = np.array([outward * np.cos(angle), np.sin(angle)])
            start = corner + 0.12 * eye_w * d
            end = start + rng.uniform(0.35, 0.6) * eye_w * d
            slope = 0.6 * p.age * rng.uniform(0.6, 1.0)
            _add_crease(h, np.stack([start, end]), 0.003 * fw, slope, 1.0, res)
    # Nasolabial folds: a bowed curve from above the nose wing to beside the mouth corner.
    nose_w = np.linalg.norm(lm[35] - lm[31])
    for wing, corner, side in ((lm[31], lm[48], -1.0), (lm[35], lm[54], 1.0)):
        p0 = wing + np.array((side * 0.2 * nose_w, 0.03 * fw))
        p2 = corner + np.array((side * 0.07 * fw, -0.06 * fw))
        p1 = np.array([p0[0] + side * 0.06 * fw, 0.5 * (p0[1] + p2[1])])
        s = np.linspace(0.0, 1.0, 13)[:, None]
        curve = (1 - s) ** 2 * p0 + 2 * s * (1 - s) * p1 + s**2 * p2
        slope = (0.1 + 0.3 * p.age) * rng.uniform(0.7, 1.0)
        _add_crease(h, curve, 0.009 * fw, slope, 0.5, res)
    return h * reg["face"]


def _heightfield(
    p: ReflectanceParams, layout: FaceLayout, reg: dict, rng: np.random.Generator, res: int
) -> np.ndarray:
    """Total heightfield in UV units (a unit step of u is one texture width)."""
    # Pores: texel-scale band-pass pits, denser on nose and cheeks, scaled to an RMS slope.
    # Below 256 texels a pore is sub-texel: its normal variation averages out, so fade them.
    band = _fine_noise(rng, res, 0.7) - 0.6 * _fine_noise(rng, res, 1.6)
    gr, gc = np.gradient(band)
    rms_slope_per_texel = np.sqrt(np.mean(gr**2 + gc**2))
    density = np.clip(0.6 + 0.9 * (reg["nose"] + reg["cheeks"]) - 0.5 * reg["lips"], 0.2, 1.6)
    slope = 0.12 * p.pore_strength * min(1.0, res / 256.0)
    h = slope * density * band / (rms_slope_per_texel * res)
    # Vertical lines on the lips.
    lip_lines = _fine_noise(rng, res, (2.5, 0.5))
    h += 0.1 * reg["lips"] * lip_lines / res
    h += _wrinkles(p, layout, reg, rng, res)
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
    """
    if res < 4:
        raise ValueError(f"res must be at least 4, got {res}")
    rng = _as_generator(rng)
    params = sample_params(rng) if params is None else params
    layout = layout.resized(res)
    reg = face_regions(layout, res)
    diffuse, hair_cover = _diffuse_map(params, layout, reg, rng, res)
    specular = _specular_map(params, reg, rng, res)
    normals = height_to_normals(_heightfield(params, layout, reg, rng, res))
    skin = (reg["skin"] > 0.5) & layout.face_mask
    if params.stubble > 0.0:
        skin &= reg["beard"] < 0.2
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
