"""The photo's detail in the exported diffuse albedo: the texture over a smooth shading
estimate, after dividing out the shading that the fitted geometry explains under an order-2
spherical-harmonics light (:mod:`relightify.spherical_harmonics`)."""

from __future__ import annotations

import numpy as np

from relightify.reconstruct.texels import blend_texture
from relightify.spherical_harmonics import fit_sh_lstsq, sh_basis
from uvmaps.conventions import srgb_to_linear

__all__ = [
    "DETAIL_CLIP",
    "DETAIL_SIGMA",
    "albedo_detail",
    "sh_light",
    "sh_shading",
    "world_normals",
]

DETAIL_SIGMA = 2.0
"""Default scale of ``--albedo-detail-sigma``: the Gaussian (in model texels) over which the
shading is taken to be smooth (chosen by measurement, with :data:`DETAIL_CLIP`: the most
accurate setting measured whose relit renders of both sample photos dlib takes for the person;
``experiments/albedo_detail_sigma_clip/wide_clip``)."""
DETAIL_CLIP = 8.0
"""Default of ``--albedo-detail-clip``: the photo's detail scales the albedo by at most this
factor either way (wide enough to let hair, brows and glasses frames through)."""


def albedo_detail(
    texture_hi: np.ndarray, albedo_hi: np.ndarray, known_hi: np.ndarray, sigma_px: float,
    band_px: float, clip: float = 2.0, shading: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """The gain (tex_res, tex_res, 3) that puts the photo's albedo detail into the upsampled
    diffuse albedo ``albedo_hi`` (sRGB [0, 1], as ``texture_hi``). ``shading``: a linear
    shading estimate (tex_res, tex_res, 3) the texture is divided by first (:func:`sh_shading`
    of the fitted geometry), so that the local ratio below only has what it misses to remove.

    In linear radiance the texture is albedo x shading; with the shading smooth over a
    Gaussian of ``sigma_px`` texels, it is estimated as the ratio of the two local means
    S = G(T k) / G(A k) over the observed texels k (a normalised convolution, so the hidden
    side does not leak in), and the albedo where observed is T / S. The gain is that over
    ``albedo_hi``, clipped to [1/clip, clip] (a specular highlight or a cast shadow is not
    albedo), and faded to 1 outside the observed region with the blend weight of
    ``texels.blend_texture``. So the coarse level stays the model's and the detail finer
    than ``sigma_px`` is the photo's: brows, lips, lashes and pores that a 64 px model cannot
    hold. A larger ``sigma_px`` takes more of the photo (and more of its shading)."""
    from scipy.ndimage import gaussian_filter

    if not (sigma_px > 0 and clip >= 1):
        raise ValueError(f"albedo detail needs sigma_px > 0 and clip >= 1, got {sigma_px}, {clip}")
    tex = srgb_to_linear(np.clip(texture_hi, 0.0, 1.0)).astype(np.float64)
    if shading is not None:
        tex = tex / np.maximum(shading, 1e-6)
    alb = np.maximum(srgb_to_linear(np.clip(albedo_hi, 0.0, 1.0)).astype(np.float64), 1e-4)
    k = known_hi.astype(np.float64)

    def local_sum(x: np.ndarray) -> np.ndarray:
        return np.stack([gaussian_filter(x[..., c] * k, sigma_px, mode="constant")
                         for c in range(x.shape[-1])], -1)  # fmt: skip

    # The normalisation G(k) of each local mean cancels in the ratio G(T k) / G(A k).
    local = np.maximum(local_sum(tex), 1e-8) / np.maximum(local_sum(alb), 1e-8)
    gain = np.where(known_hi[..., None], np.clip(tex / local / alb, 1.0 / clip, clip), 1.0)
    return blend_texture(gain, known_hi, np.ones_like(gain), band_px).astype(np.float32)


def sh_light(
    texture_hi: np.ndarray, albedo_hi: np.ndarray, basis: np.ndarray, known_hi: np.ndarray
) -> np.ndarray:
    """The order-2 SH light (9, C), per channel, that best explains the observed linear
    texture as albedo x basis . L (least squares over ``known_hi``; texture and albedo sRGB in
    [0, 1], ``basis`` the
    :func:`~relightify.spherical_harmonics.sh_basis` (..., 9) of each texel's unit normal)."""
    tex = srgb_to_linear(np.clip(texture_hi, 0.0, 1.0)).astype(np.float64)
    alb = srgb_to_linear(np.clip(albedo_hi, 0.0, 1.0)).astype(np.float64)
    return fit_sh_lstsq(basis[known_hi], tex[known_hi], alb[known_hi])


def sh_shading(
    texture_hi: np.ndarray, albedo_hi: np.ndarray, normals: np.ndarray, known_hi: np.ndarray
) -> np.ndarray:
    """The photo's shading on the fitted geometry: per channel, the order-2 spherical-harmonic
    light L (9 coefficients) that best explains the observed linear texture as albedo x
    SH(n) . L (least squares over the observed texels, the albedo the model's, ``albedo_hi``
    sRGB), evaluated on every texel's unit world-space normal (tex_res, tex_res, 3) ->
    (tex_res, tex_res, 3) linear shading, at least 5 % of its median where observed. It holds
    the shading that the normals explain (the side of the nose, the brow ridge, the light's
    direction), not cast shadows."""
    basis = sh_basis(normals.astype(np.float64))
    shading = basis @ sh_light(texture_hi, albedo_hi, basis, known_hi)
    floor = 0.05 * np.median(shading[known_hi], axis=0) if known_hi.any() else 1e-3
    return np.maximum(shading, np.maximum(floor, 1e-6)).astype(np.float32)


def world_normals(tangent_normals: np.ndarray, raster) -> np.ndarray:
    """(H, W, 3) tangent-space unit normals (OpenGL) -> world space through the frame of a
    :class:`datagen.uv_raster.UVRaster` of the same size (the mesh's own normal where the
    raster has no triangle)."""
    n = (tangent_normals[..., :1] * raster.tangent + tangent_normals[..., 1:2] * raster.bitangent
         + tangent_normals[..., 2:3] * raster.normal)  # fmt: skip
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    return np.where(length > 1e-6, n / np.maximum(length, 1e-6), raster.normal).astype(np.float32)
