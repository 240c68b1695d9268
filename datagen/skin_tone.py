"""Skin-tone augmentation: histogram matching of a diffuse albedo's base layer in CIELAB.

FitMe (Lattas et al., CVPR 2023) widens the skin-tone diversity of a face dataset by
histogram-matching albedos to targets of other tones; Relightify augments its albedos the same
way before rendering. Here (:func:`match_skin_tone`):

1. Convert linear sRGB to **CIELAB (D65)**. Why this space: it is close to perceptually
   uniform, and it separates lightness L* from the chroma axes a* (red-green, where blood shows)
   and b* (yellow-blue, where melanin shows). ITA, the skin-tone measure, is built from L* and
   b*, so matching L*, a*, b* one channel at a time moves the tone along the axes ITA measures
   without the hue shifts that per-channel matching in RGB gives (RGB channels are correlated).
2. Split into a base layer (a Gaussian low-pass normalised to the skin mask, so that texels
   outside the mask do not bleed in) and a detail layer (the original minus the base).
3. Match the per-channel distribution (CDF) of the base inside the mask to the target's base.
   The central ``1 - 2 tail`` of the quantiles is matched exactly; beyond it the mapping
   continues with slope 1, so that features at the ends of the distribution (brows, moles, the
   reddest lip texels) keep their contrast to the skin instead of being squashed into the
   target's tails. ``tail=0`` is plain histogram matching.
4. Add the detail back (pores and freckles survive), blend with a weight that ramps from 0 at
   the mask edge to 1 at ``feather_px`` inside it, and convert back to linear sRGB (clipped to
   [0, 1]). Texels outside the mask are returned bit-for-bit unchanged. As and N are not touched.
5. Hair (brows, stubble) is not skin: given its cover ``hair`` (the fraction of each texel
   that is hair, :attr:`datagen.reflectance.Reflectance.hair_cover`), steps 2-3 use the skin
   only (the base is low-passed over skin texels, weighted by 1 - hair, and the distributions
   are those of texels under half hair), and the hair's share of each texel is composited
   back in linear sRGB: ``out = (1 - hair) * re-toned skin + hair * hair colour``, the hair
   colour recovered from the texel as ``(original - (1 - hair) * old skin) / hair``, the old
   skin and its new tone taken from the bare skin around (a wider low-pass of it).
   Without this, a brow re-toned from dark to light skin would become the lighter tone plus
   its detail, gone grey: grey-blue brows and stubble instead of dark-brown hair; and keeping
   the original texel's hair share alone keeps its old skin share too (a partly covered brow
   re-toned from light to dark skin turns lighter than the skin around it).

The target is either another albedo map with its own mask (:class:`ToneReference`) or a
biophysical skin tone (melanin, haemoglobin) from :mod:`datagen.skin_spectral`, which
:func:`biophysical_reference` turns into a reference map with natural low-frequency variation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.ndimage import distance_transform_edt, gaussian_filter

from datagen.reflectance import smooth_noise
from datagen.skin_spectral import (
    ITA_CLASSES,
    SkinTone,
    ita_degrees,
    lab_to_linear_srgb,
    linear_srgb_to_lab,
    lut_rgb,
    melanin_for_ita,
)

__all__ = [
    "TARGET_ITA_RANGE",
    "ToneMatch",
    "ToneReference",
    "biophysical_reference",
    "match_skin_tone",
    "sample_target_tone",
]

TARGET_ITA_RANGE = (-65.0, 72.0)
"""The open-ended ITA classes (dark, very light) are sampled up to these limits (degrees)."""


@dataclass(eq=False)
class ToneReference:
    """A target albedo: diffuse_albedo (H, W, 3) linear sRGB in [0, 1], face_mask (H, W) bool."""

    diffuse_albedo: np.ndarray
    face_mask: np.ndarray

    def __post_init__(self) -> None:
        self.diffuse_albedo = np.asarray(self.diffuse_albedo, np.float32)
        self.face_mask = np.asarray(self.face_mask, bool)
        _check_albedo(self.diffuse_albedo, self.face_mask, "target")


class ToneMatch(NamedTuple):
    """albedo: (H, W, 3) float32 linear sRGB; ITA (degrees) over the mask before and after."""

    albedo: np.ndarray
    ita_before: float
    ita_after: float


def _check_albedo(albedo: np.ndarray, mask: np.ndarray, what: str) -> None:
    if albedo.ndim != 3 or albedo.shape[2] != 3:
        raise ValueError(f"{what} diffuse albedo must be (H, W, 3), got {albedo.shape}")
    if mask.shape != albedo.shape[:2]:
        raise ValueError(f"{what} face_mask must be {albedo.shape[:2]}, got {mask.shape}")
    if not mask.any():
        raise ValueError(f"{what} face_mask selects no texels")
    if not np.isfinite(albedo).all():
        raise ValueError(f"{what} diffuse albedo contains NaN or infinity")


def biophysical_reference(
    tone: SkinTone | tuple[float, float], res: int = 64, variation: float = 0.1, seed: int = 0
) -> ToneReference:
    """A (res, res) reference albedo of this biophysical tone, all texels in the mask.

    Melanin and haemoglobin vary log-normally over the map (std ``variation`` and twice that,
    band-limited), as on a real face, so that the reference has a spread to match.
    """
    melanin, haemoglobin = (float(x) for x in tone)
    rng = np.random.default_rng(seed)
    mel = melanin * np.exp(variation * smooth_noise(rng, res, cells=4))
    hb = haemoglobin * np.exp(2.0 * variation * smooth_noise(rng, res, cells=4))
    return ToneReference(lut_rgb(mel, hb), np.ones((res, res), bool))


def sample_target_tone(rng: np.random.Generator | int) -> SkinTone:
    """A target tone covering all six ITA classes equally: class uniform, ITA uniform in it.

    Haemoglobin is log-normal about 2 % (clipped to 0.6-6 %); melanin then follows from the
    ITA through the LUT (:func:`datagen.skin_spectral.melanin_for_ita`).
    """
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(int(rng))
    _, lo, hi = ITA_CLASSES[int(rng.integers(len(ITA_CLASSES)))]
    ita = rng.uniform(max(lo, TARGET_ITA_RANGE[0]), min(hi, TARGET_ITA_RANGE[1]))
    haemoglobin = float(np.clip(0.02 * np.exp(0.35 * rng.standard_normal()), 0.006, 0.06))
    return SkinTone(float(melanin_for_ita(ita, haemoglobin)), haemoglobin)


def _masked_lowpass(lab: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian low-pass of (H, W, C) using only the masked texels (normalised convolution);
    mask: (H, W) bool, or float weights in [0, 1]."""
    m = np.asarray(mask, np.float64)
    weight = gaussian_filter(m, sigma, mode="nearest")
    out = np.empty_like(lab)
    for c in range(lab.shape[2]):
        num = gaussian_filter(lab[..., c] * m, sigma, mode="nearest")
        out[..., c] = num / np.maximum(weight, 1e-12)
    return out


def _quantiles(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted unique values and their mid-rank quantiles in (0, 1) (ties share one)."""
    uniq, counts = np.unique(values, return_counts=True)
    upper = np.cumsum(counts)
    return uniq, (upper - 0.5 * counts) / len(values)


def _match_channel(
    src: np.ndarray, ref: np.ndarray, tail: float, select: np.ndarray | None = None
) -> np.ndarray:
    """Map src values so that their distribution is ref's (in the central quantiles).

    select: (len(src),) bool, the values whose distribution is matched (all by default); the
    others follow the same monotone curve, interpolated between the selected values and
    continued with slope 1 beyond them.
    """
    if select is not None and not select.all():
        uniq, first = np.unique(src[select], return_index=True)
        curve = _match_channel(src[select], ref, tail)[first]
        return _extend(src, uniq, curve)
    uniq, q = _quantiles(src)
    ref_sorted = np.sort(ref)
    ref_q = (np.arange(len(ref)) + 0.5) / len(ref)
    lo, hi = (tail, 1.0 - tail) if tail > 0 else (0.0, 1.0)
    mapped = np.interp(np.clip(q, lo, hi), ref_q, ref_sorted)
    if tail > 0:
        # Slope-1 continuation beyond the matched band: keep the tails' offsets.
        src_lo, src_hi = np.interp([lo, hi], q, uniq)
        mapped = np.where(q < lo, mapped + (uniq - src_lo), mapped)
        mapped = np.where(q > hi, mapped + (uniq - src_hi), mapped)
    return mapped[np.searchsorted(uniq, src)]


def _extend(x: np.ndarray, knots: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Piecewise-linear curve through (knots, values), continued with slope 1 at both ends."""
    out = np.interp(x, knots, values)
    out = np.where(x < knots[0], values[0] + (x - knots[0]), out)
    return np.where(x > knots[-1], values[-1] + (x - knots[-1]), out)


def _feather(mask: np.ndarray, feather_px: float) -> np.ndarray:
    """0 outside, ramping (smoothstep) to 1 at feather_px inside; the image border is no edge."""
    if feather_px <= 0:
        return mask.astype(np.float64)
    padded = np.pad(mask, 1, constant_values=True)
    if padded.all():
        return np.ones(mask.shape)
    dist = distance_transform_edt(padded)[1:-1, 1:-1]
    t = np.clip((dist - 0.5) / feather_px, 0.0, 1.0)
    return np.where(mask, t * t * (3.0 - 2.0 * t), 0.0)


def match_skin_tone(
    diffuse_albedo: np.ndarray,
    face_mask: np.ndarray,
    target: ToneReference | SkinTone | tuple,
    feather_px: float | None = None,
    base_sigma_px: float | None = None,
    tail: float = 0.05,
    hair: np.ndarray | None = None,
) -> ToneMatch:
    """Give this albedo the skin tone of ``target`` by CIELAB histogram matching (see module).

    diffuse_albedo: (H, W, 3) linear sRGB in [0, 1]. face_mask: (H, W) bool, the region to
    re-tone: all of the skin, features included (brows and lips keep their contrast through the
    tail continuation; leaving them out of the mask keeps their old colour, which looks pasted
    on). Skin outside the mask keeps its old tone, so include every skin texel of the layout.
    target: a :class:`ToneReference`, an
    ``(albedo, mask)`` pair, or a :class:`SkinTone` / ``(melanin, haemoglobin)`` pair.
    feather_px: width of the blend ramp inside the mask edge (default max(1, W / 128) texels:
    4 at 512; a wide ramp between very different tones pulls the median, so the ITA, towards
    the source). base_sigma_px: the low-pass sigma separating base and detail (default
    max(1.5, W / 128) texels; scaled to the target's size for the target). Returns (albedo,
    ita_before, ita_after); texels outside face_mask are unchanged bit for bit.
    hair: (H, W) in [0, 1], the hair cover of each texel (module, step 5); None: no hair.
    """
    albedo = np.asarray(diffuse_albedo, np.float32)
    mask = np.asarray(face_mask, bool)
    _check_albedo(albedo, mask, "source")
    reference = _as_reference(target)
    res = albedo.shape[1]
    sigma = max(1.5, res / 128.0) if base_sigma_px is None else float(base_sigma_px)
    lab = linear_srgb_to_lab(albedo)
    cover = _hair_cover(hair, mask)
    skin = mask & (cover < 0.5)
    if not skin.any():
        raise ValueError("hair covers every texel of face_mask: no skin to re-tone")
    base = _masked_lowpass(lab, mask * (1.0 - cover), sigma)
    ref_sigma = sigma * reference.diffuse_albedo.shape[1] / res
    ref_lab = linear_srgb_to_lab(reference.diffuse_albedo)
    ref_base = _masked_lowpass(ref_lab, reference.face_mask, ref_sigma)[reference.face_mask]
    matched = base.copy()
    for c in range(3):
        matched[..., c][mask] = _match_channel(base[..., c][mask], ref_base[:, c], tail, skin[mask])
    feather = max(1.0, res / 128.0) if feather_px is None else float(feather_px)
    weight = _feather(mask, feather)[..., None]
    out = lab_to_linear_srgb(lab + weight * (matched - base))
    if hair is not None:
        # A texel of cover c is (1 - c) skin + c hair. The skin under it is taken as the
        # base (low-pass) skin colour, so the hair's own colour is recovered from the texel
        # and composited over the re-toned skin: keeping the old texel instead would keep its
        # old skin share, and brows re-toned from light to dark skin would turn light.
        # The skin under the hair and its new tone: the bare skin around (cover < 5 %),
        # low-passed 3x wider so that it reaches into a brow, and the shift it was given.
        c = cover[..., None]
        bare = mask & (cover < 0.05)
        if not bare.any():
            bare = skin
        skin_base = _masked_lowpass(lab, bare, 3.0 * sigma)
        shift = _masked_lowpass(matched - base, bare, 3.0 * sigma)
        old_skin = lab_to_linear_srgb(skin_base).astype(np.float64)
        new_skin = lab_to_linear_srgb(skin_base + weight * shift).astype(np.float64)
        hair_rgb = np.clip((albedo - (1.0 - c) * old_skin) / np.maximum(c, 1e-6), 0.0, 1.0)
        out = np.where(c > 0.02, (1.0 - c) * new_skin + c * hair_rgb, out)
    out = np.where(mask[..., None], np.clip(out, 0.0, 1.0).astype(np.float32), albedo)
    return ToneMatch(out, ita_degrees(albedo, mask), ita_degrees(out, mask))


def _hair_cover(hair: np.ndarray | None, mask: np.ndarray) -> np.ndarray:
    if hair is None:
        return np.zeros(mask.shape)
    cover = np.asarray(hair, np.float64)
    if cover.shape != mask.shape:
        raise ValueError(f"hair must be {mask.shape}, got {cover.shape}")
    if not np.isfinite(cover).all():
        raise ValueError("hair contains NaN or infinity")
    return np.clip(cover, 0.0, 1.0)


def _as_reference(target: ToneReference | SkinTone | tuple) -> ToneReference:
    if isinstance(target, ToneReference):
        return target
    if isinstance(target, tuple) and len(target) == 2:
        if np.ndim(target[0]) == 0 and np.ndim(target[1]) == 0:
            return biophysical_reference(SkinTone(float(target[0]), float(target[1])))
        return ToneReference(target[0], target[1])
    raise TypeError(
        "target must be a ToneReference, an (albedo, mask) pair or a (melanin, haemoglobin) pair"
    )
