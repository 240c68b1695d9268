"""relightify.spherical_harmonics: the basis against closed forms (orthonormality on the sphere,
Y_lm along the axes), the torch variant against the NumPy one, the Lambertian radiance against
the numerically integrated irradiance, and the fits against independent least squares."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from relightify.spherical_harmonics import (
    SH_BANDS,
    fit_sh_lstsq,
    fit_sh_ridge,
    lambertian_weights,
    sh_basis,
    sh_basis_torch,
    sh_radiance_torch,
)


def _sphere(n_theta: int = 400, n_phi: int = 800):
    """Directions (N, 3) and solid angles (N,) of a midpoint lat-long grid of the sphere."""
    theta = (np.arange(n_theta) + 0.5) * np.pi / n_theta
    phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    t, p = np.meshgrid(theta, phi, indexing="ij")
    dirs = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    area = (np.sin(t) * (np.pi / n_theta) * (2 * np.pi / n_phi)).reshape(-1)
    return dirs, area


def _unit(rng, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_basis_is_orthonormal_on_the_sphere() -> None:
    dirs, area = _sphere()
    assert area.sum() == pytest.approx(4 * np.pi, rel=1e-5)
    Y = sh_basis(dirs)
    np.testing.assert_allclose((Y * area[:, None]).T @ Y, np.eye(9), atol=2e-4)


def test_basis_along_the_axes_has_its_closed_form() -> None:
    """Y_lm at the poles and along x and y, from the normalisation constants
    sqrt((2l + 1) / 4 pi (l - |m|)! / (l + |m|)!) (times sqrt 2 for m != 0) and the
    associated Legendre polynomials, written out: Y_00 = 1 / (2 sqrt pi), Y_10(z) = sqrt(3 / 4 pi),
    Y_20(z) = sqrt(5 / 16 pi) (3 - 1), Y_20(x) = -sqrt(5 / 16 pi), Y_22(x) = sqrt(15 / 16 pi)."""
    y00 = 0.5 / math.sqrt(math.pi)
    y1 = math.sqrt(3 / (4 * math.pi))
    c20 = math.sqrt(5 / (16 * math.pi))
    c22 = math.sqrt(15 / (16 * math.pi))
    axes = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1, 0]], np.float64)
    want = np.array([
        [y00, 0, y1, 0, 0, 0, 2 * c20, 0, 0],
        [y00, 0, -y1, 0, 0, 0, 2 * c20, 0, 0],
        [y00, 0, 0, y1, 0, 0, -c20, 0, c22],
        [y00, y1, 0, 0, 0, 0, -c20, 0, -c22],
    ])  # fmt: skip
    np.testing.assert_allclose(sh_basis(axes), want, atol=1e-6)  # the basis's 6-digit constants


def test_torch_basis_equals_the_numpy_basis() -> None:
    n = _unit(np.random.default_rng(0), 500)
    np.testing.assert_array_equal(sh_basis_torch(torch.from_numpy(n)).numpy(), sh_basis(n))
    n32 = n.astype(np.float32)
    torch32 = sh_basis_torch(torch.from_numpy(n32))
    assert torch32.dtype == torch.float32 and sh_basis(n32).dtype == np.float32
    np.testing.assert_allclose(torch32.numpy(), sh_basis(n32), rtol=1e-6, atol=1e-7)
    # Differentiable: d Y_10 / dz = 0.488603.
    z = torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64, requires_grad=True)
    sh_basis_torch(z)[0, 2].backward()
    np.testing.assert_allclose(z.grad.numpy(), [[0.0, 0.0, 0.488603]])


def test_lambertian_radiance_has_its_closed_form() -> None:
    """Under a constant environment of radiance L a white Lambertian surface reflects L
    whatever its normal (the furnace); for a random light of bands 0-2, E(n) / pi equals the
    cosine-weighted integral of the light over pi, integrated numerically (Ramamoorthi and
    Hanrahan's formula is exact for a light of bands 0-2)."""
    assert lambertian_weights() == pytest.approx([1.0, *[2 / 3] * 3, *[1 / 4] * 5])
    assert lambertian_weights(4) == lambertian_weights()[:4] and len(SH_BANDS) == 9
    dirs, area = _sphere()
    normals = torch.from_numpy(_unit(np.random.default_rng(1), 20))
    constant = torch.zeros(9, 3, dtype=torch.float64)
    constant[0] = 2.0 * math.sqrt(math.pi) * torch.tensor([0.5, 1.0, 2.0])  # L_00 of L
    np.testing.assert_allclose(sh_radiance_torch(normals, constant).numpy(),
                               np.tile([0.5, 1.0, 2.0], (20, 1)), rtol=1e-5)  # fmt: skip
    light = np.random.default_rng(0).normal(0.0, 1.0, (9, 3))
    radiance = sh_basis(dirs) @ light  # (N, 3) the light in each direction
    cosine = np.clip(normals.numpy() @ dirs.T, 0.0, None)  # (20, N)
    irradiance = cosine @ (radiance * area[:, None])
    np.testing.assert_allclose(sh_radiance_torch(normals, torch.from_numpy(light)).numpy(),
                               irradiance / math.pi, atol=2e-3)  # fmt: skip


def test_fits_recover_the_coefficients_of_exact_data() -> None:
    rng = np.random.default_rng(2)
    basis = sh_basis(_unit(rng, 300))
    coef = rng.normal(size=(9, 3))
    albedo = rng.uniform(0.2, 0.8, (300, 3))
    np.testing.assert_allclose(fit_sh_lstsq(basis, basis @ coef), coef, atol=1e-10)
    np.testing.assert_allclose(fit_sh_lstsq(basis, albedo * (basis @ coef), albedo), coef,
                               atol=1e-10)  # fmt: skip
    tiny = 1e-12 * np.eye(9)
    np.testing.assert_allclose(fit_sh_ridge(basis, basis @ coef, tiny), coef, atol=1e-8)
    for c in range(3):
        target = albedo[:, c] * (basis @ coef[:, c])
        weights = rng.uniform(0.1, 1.0, 300)
        got = fit_sh_ridge(basis, target, tiny, weights, albedo[:, c])
        np.testing.assert_allclose(got, coef[:, c], atol=1e-8)
        got = fit_sh_ridge(basis, basis @ coef[:, c], tiny, np.ones(300))  # unit weights
        np.testing.assert_allclose(got, coef[:, c], atol=1e-8)


def test_ridge_fit_is_the_augmented_least_squares() -> None:
    """min ||W^1/2 (S B c - t)||^2 + c^T P c is the least squares of the rows W^1/2 S B over
    W^1/2 t stacked on P^1/2 over 0 (P diagonal), solved independently by np.linalg.lstsq."""
    rng = np.random.default_rng(3)
    basis = sh_basis(_unit(rng, 80))
    target = rng.normal(size=80)
    weights, scale = rng.uniform(0.1, 1.0, 80), rng.uniform(0.3, 1.0, 80)
    penalty = np.diag([0.0, *[5.0] * 8])
    rows = np.sqrt(weights)[:, None] * scale[:, None] * basis
    design = np.concatenate([rows, np.sqrt(penalty)])
    want = np.linalg.lstsq(design, np.r_[np.sqrt(weights) * target, np.zeros(9)], rcond=None)[0]
    np.testing.assert_allclose(fit_sh_ridge(basis, target, penalty, weights, scale), want,
                               rtol=1e-9, atol=1e-12)  # fmt: skip
    # Several right-hand sides at once, unweighted: one column each.
    targets = rng.normal(size=(80, 3))
    design = np.concatenate([basis, np.sqrt(penalty)])
    want = np.linalg.lstsq(design, np.r_[targets, np.zeros((9, 3))], rcond=None)[0]
    np.testing.assert_allclose(fit_sh_ridge(basis, targets, penalty), want, rtol=1e-9,
                               atol=1e-12)  # fmt: skip
