"""Real spherical harmonics of bands 0-2 and the Lambertian irradiance they describe.

Ramamoorthi and Hanrahan, "An Efficient Representation for Irradiance Environment Maps",
SIGGRAPH 2001: the irradiance of any distant light on a Lambertian surface lies within a few
percent in the span of the 9 real harmonics Y_lm, l <= 2, of the unit normal n = (x, y, z):

    Y_00 = 0.282095;  Y_1m = 0.488603 (y, z, x);  Y_2-2 = 1.092548 xy;  Y_2-1 = 1.092548 yz;
    Y_20 = 0.315392 (3 z^2 - 1);  Y_21 = 1.092548 xz;  Y_22 = 0.546274 (x^2 - y^2)   (eq. 3)
    E(n) = sum_{l<=2, m} A_l L_lm Y_lm(n)                                            (eq. 7)
    A_0 = pi,  A_1 = 2 pi / 3,  A_2 = pi / 4                                         (eq. 8)

with L_lm the light's radiance coefficients. Coefficients come in the order Y_00, Y_1-1, Y_10,
Y_11, Y_2-2, Y_2-1, Y_20, Y_21, Y_22 (:data:`SH_BANDS` gives the band l of each).

The basis comes in NumPy (:func:`sh_basis`) and torch (:func:`sh_basis_torch`, for autograd),
both from the one list of terms, so equal values. The fits solve for coefficients by
least squares on observed samples: :func:`fit_sh_lstsq` through LAPACK's least squares and
:func:`fit_sh_ridge` through the normal equations with a penalty. The two round differently,
so which one a caller uses is part of its results.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "SH_BANDS",
    "SH_BAND_WEIGHTS",
    "SH_COEFFICIENTS",
    "fit_sh_lstsq",
    "fit_sh_ridge",
    "lambertian_weights",
    "sh_basis",
    "sh_basis_torch",
    "sh_radiance_torch",
]

SH_COEFFICIENTS = 9
"""Coefficients of bands 0-2."""
SH_BAND_WEIGHTS = (math.pi, 2.0 * math.pi / 3.0, math.pi / 4.0)
"""A_l of the module notes (eq. 8): the clamped cosine's SH band weights."""
SH_BANDS = (0, 1, 1, 1, 2, 2, 2, 2, 2)
"""The band l of each of the 9 coefficients, in the basis order."""


def _basis_terms(normals, constant):
    """The 9 terms of eq. 3 at unit normals (..., 3), Y_00 given as ``constant`` (an array
    of the normals' shape and type, filled with 0.282095): NumPy and torch alike."""
    x, y, z = normals[..., 0], normals[..., 1], normals[..., 2]
    return [constant, 0.488603 * y, 0.488603 * z, 0.488603 * x,
            1.092548 * x * y, 1.092548 * y * z, 0.315392 * (3.0 * z * z - 1.0),
            1.092548 * x * z, 0.546274 * (x * x - y * y)]  # fmt: skip


def sh_basis(normals: np.ndarray) -> np.ndarray:
    """The 9 real spherical harmonics Y_lm (..., 9) at unit normals (..., 3) (NumPy; the dtype
    of ``normals``)."""
    return np.stack(_basis_terms(normals, np.full_like(normals[..., 0], 0.282095)), -1)


def sh_basis_torch(normals):
    """:func:`sh_basis` for a torch tensor of unit normals (..., 3) -> (..., 9), differentiable."""
    import torch

    return torch.stack(_basis_terms(normals, torch.full_like(normals[..., 0], 0.282095)), -1)


def lambertian_weights(n: int = SH_COEFFICIENTS) -> list[float]:
    """A_l / pi of each of the first ``n`` coefficients: a white Lambertian surface's radiance
    E(n) / pi is the basis times these, dotted with the light's coefficients."""
    return [SH_BAND_WEIGHTS[band] / math.pi for band in SH_BANDS[:n]]


def sh_radiance_torch(normals, light):
    """E(n) / pi (..., C): the radiance of a white Lambertian surface with unit normals
    (..., 3) (torch) under the distant light of SH radiance coefficients ``light`` (9, C)."""
    import torch

    band = torch.tensor(lambertian_weights(), dtype=light.dtype)
    return (sh_basis_torch(normals) * band) @ light


def fit_sh_lstsq(
    basis: np.ndarray, target: np.ndarray, scale: np.ndarray | None = None
) -> np.ndarray:
    """Coefficients (K, C) of the least-squares fit of ``target`` (M, C) by ``basis`` (M, K)
    (LAPACK's ``lstsq``, no regularisation). With ``scale`` (M, C), per channel c the model is
    scale[:, c] x basis . coef[:, c] (an albedo times the shading), each channel solved on its
    own; without it the channels are one solve with C right-hand sides."""
    if scale is None:
        return np.linalg.lstsq(basis, target, rcond=None)[0]
    return np.stack([np.linalg.lstsq(scale[:, c][:, None] * basis, target[:, c], rcond=None)[0]
                     for c in range(target.shape[-1])], -1)  # fmt: skip


def fit_sh_ridge(
    basis: np.ndarray,
    target: np.ndarray,
    penalty: np.ndarray,
    weights: np.ndarray | None = None,
    scale: np.ndarray | None = None,
) -> np.ndarray:
    """Coefficients c minimising sum_i w_i (s_i basis_i . c - t_i)^2 + c^T P c, by the normal
    equations (basis^T W S^2 basis + P) c = basis^T W S t.

    ``basis`` (M, K), ``penalty`` P (K, K) (e.g. a ridge on some bands; a small multiple of the
    identity keeps the solve regular). Without ``weights`` and ``scale``, ``target`` may be
    (M, C): C right-hand sides, -> (K, C). With them, one channel: ``target``, ``weights`` w
    and ``scale`` s (M,) -> (K,); ``weights`` alone (s = 1) leaves the right-hand side
    unweighted, basis^T t, which is the weighted fit for unit weights only."""
    if weights is None and scale is None:
        return np.linalg.solve(basis.T @ basis + penalty, basis.T @ target)
    if scale is None:
        weighted, rhs = basis * weights[:, None], basis.T @ target
    else:
        weighted = basis * (weights * scale**2)[:, None]
        rhs = basis.T @ (weights * scale * target)
    return np.linalg.solve(basis.T @ weighted + penalty, rhs)
