"""Exactness on a prior where everything is known: Gaussian data x ~ N(mu, Sigma) in 6 dims,
the optimal noise predictor in closed form (relightify.inpaint.gaussian_oracle), the first 3
dims known. Each sampler's output is compared with (a) its own exact law, propagated by
moments, within sampling error (the implementation does what the algorithm says), and (b)
the exact conditional N(mu_u + S_uk S_kk^-1 (x_k - mu_k), S_uu - S_uk S_kk^-1 S_ku) (how far
the algorithm itself is from exact). KL(fitted || reference) in nats throughout."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from relightify.denoiser import EpsDenoiser
from relightify.inpaint import Constraint, algorithm
from relightify.inpaint.gaussian_oracle import (
    GaussianEps,
    SamplerLaw,
    conditional,
    fit,
    kl_divergence,
)
from relightify.schedule import linear_schedule
from tests.inpaint_helpers import single_thread  # noqa: F401 (autouse fixture)

D, K, N = 6, 3, 4000
SCHEDULE = linear_schedule(1000)
STEPS = 200
# The fitted Gaussian of n dims from N samples has E[KL] ~ (n + n (n + 1) / 2) / (2 N):
# 0.0011 for the 3 unknown dims, 0.0034 for all 6; the bounds allow for its spread.
SAMPLING_KL_3, SAMPLING_KL_6 = 0.006, 0.012


def problem(seed: int = 0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(D, D)) * 0.6
    cov = a @ a.T + 0.1 * np.eye(D)  # correlations up to 0.84
    mean = rng.normal(size=D) * 0.5
    known = np.arange(D) < K
    values = rng.multivariate_normal(mean, cov)[known]
    return mean, cov, known, values


MEAN, COV, KNOWN, VALUES = problem()
TARGET = conditional(MEAN, COV, KNOWN, VALUES)
LAW = SamplerLaw(MEAN, COV, SCHEDULE, KNOWN, VALUES)
DENOISER = EpsDenoiser(GaussianEps(MEAN, COV, SCHEDULE), SCHEDULE)


def draw(name: str, seed: int = 1, **params) -> np.ndarray:
    mod = algorithm(name)
    g = torch.Generator().manual_seed(seed)
    z_T = torch.randn(N, D, generator=g, dtype=torch.float64)
    constraint = None
    if name not in ("ddpm", "ddim"):
        known = torch.zeros(1, D, dtype=torch.float64)
        known[0, :K] = torch.from_numpy(VALUES)
        mask = torch.from_numpy(KNOWN.astype(np.float64))[None]
        constraint = Constraint(known, mask)
    z0 = mod.sample(DENOISER, z_T, SCHEDULE, constraint, mod.Params(**params), generator=g)
    return z0.numpy()


def unknown_block(mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return mean[~KNOWN], cov[np.ix_(~KNOWN, ~KNOWN)]


def law(name: str, **params) -> tuple[np.ndarray, np.ndarray]:
    return LAW.run(name, algorithm(name).Params(**params))


def test_oracle_is_the_optimal_predictor() -> None:
    """Orthogonality: the error eps - E[eps | x_t] is uncorrelated with x_t, at every level."""
    g = torch.Generator().manual_seed(0)
    chol = torch.from_numpy(np.linalg.cholesky(COV))
    x0 = torch.from_numpy(MEAN) + torch.randn(200_000, D, generator=g, dtype=torch.float64) @ chol.T
    eps = torch.randn(x0.shape, generator=g, dtype=torch.float64)
    for t in (0, 300, 999):
        x_t = SCHEDULE.q_sample(x0, t, eps)
        err = eps - DENOISER.eps_fn(x_t, torch.full((len(x0),), t))
        cross = (err.T @ (x_t - x_t.mean(0))) / len(x0)
        assert cross.abs().max() < 0.01
        assert err.mean(0).abs().max() < 0.01


def test_conditional_of_a_sampled_joint() -> None:
    """The closed-form conditional against its definition on a 2-D example."""
    mean, cov = np.array([1.0, -1.0]), np.array([[2.0, 0.6], [0.6, 0.5]])
    m, c = conditional(mean, cov, np.array([True, False]), np.array([2.0]))
    assert np.allclose(m, [-1.0 + 0.6 / 2.0 * 1.0]) and np.allclose(c, [[0.5 - 0.36 / 2.0]])
    assert kl_divergence(m, c, m, c) == 0.0


@pytest.mark.parametrize("name, params", [("ddpm", {"num_steps": STEPS}), ("ddim", {})])
def test_prior_samples_match_the_prior(name: str, params: dict) -> None:
    fitted = fit(draw(name, **params))
    assert kl_divergence(*fitted, *law(name, **params)) < SAMPLING_KL_6
    assert kl_divergence(*fitted, MEAN, COV) < 0.01 + SAMPLING_KL_6


# Conditional samplers at 200 steps of the 1000-level schedule. MCG uses the squared norm (Eq.
# 9d) with alpha = 4 / N (1.7 / N with DDIM steps), near the best constant step on this prior
# (found by minimising the law's KL for N = 50 to 1000; see benchmarks/bench_gaussian_kl.py).
CONDITIONAL = [
    ("score_sde", {"num_steps": STEPS}),
    ("repaint", {"num_steps": 100}),
    ("mcg", {"num_steps": STEPS, "step_size": 4 / STEPS, "norm": "squared"}),
    ("mcg_ddim", {"num_steps": STEPS, "step_size": 1.7 / STEPS, "norm": "squared", "eta": 0.0}),
    # with RePaint's resampling on its levels
    (
        "mcg_ddim",
        {
            "num_steps": 50,
            "step_size": 1.7 / 50,
            "norm": "squared",
            "jump_length": 5,
            "jump_n_sample": 3,
        },
    ),
]


@pytest.mark.parametrize("name, params", CONDITIONAL)
def test_samples_follow_the_algorithms_law(name: str, params: dict) -> None:
    z0 = draw(name, **params)
    assert np.array_equal(z0[:, KNOWN], np.broadcast_to(VALUES, (N, K)))
    fitted = fit(z0[:, ~KNOWN])
    assert kl_divergence(*fitted, *unknown_block(*law(name, **params))) < SAMPLING_KL_3


# How far each algorithm's law is from the exact conditional (no sampling error); the table
# in the README lists more settings.
@pytest.mark.parametrize(
    "name, params, low, high",
    [
        # Replacement under-conditions: the unknown dims see the known ones only through
        # independently re-noised copies (Song et al. 2021, App. I.2, an approximation).
        ("score_sde", {"num_steps": STEPS}, 0.3, 0.7),
        ("score_sde", {}, 0.3, 0.7),
        ("repaint", {"num_steps": 100}, 0.0, 0.05),
        ("mcg", {"num_steps": STEPS, "step_size": 4 / STEPS, "norm": "squared"}, 0.0, 0.01),
        ("mcg", {"step_size": 4 / 1000, "norm": "squared"}, 0.0, 0.005),
        # A constant alpha too large for the number of steps over-conditions.
        ("mcg", {"step_size": 20 / 1000, "norm": "squared"}, 0.3, 2.0),
        # With deterministic DDIM steps (eta 0) the best constant alpha is about 1.7 / N.
        ("mcg_ddim", {"num_steps": STEPS, "step_size": 1.7 / STEPS, "norm": "squared"}, 0.0, 0.01),
        ("ddpm", {}, 0.0, 0.002),
    ],
)
def test_distance_from_exact(name: str, params: dict, low: float, high: float) -> None:
    m, c = law(name, **params)
    kl = kl_divergence(m, c, MEAN, COV) if name == "ddpm" else kl_divergence(
        *unknown_block(m, c), *TARGET)  # fmt: skip
    assert low <= kl < high, kl


def test_mcg_improves_with_steps_at_a_matched_alpha() -> None:
    """With alpha = 4 / N the law's KL from exact falls as N grows: "MCG at enough steps"."""
    kls = []
    for n in (50, 200, 1000):
        m, c = law("mcg", num_steps=n, step_size=4 / n, norm="squared")
        kls.append(kl_divergence(*unknown_block(m, c), *TARGET))
    assert kls[0] > kls[1] > kls[2]


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, params",
    [
        ("score_sde", {}),
        ("mcg", {"step_size": 4 / 1000, "norm": "squared"}),
        ("repaint", {"num_steps": 250}),
    ],
)
def test_full_schedule_samples_follow_the_law(name: str, params: dict) -> None:
    fitted = fit(draw(name, **params)[:, ~KNOWN])
    assert kl_divergence(*fitted, *unknown_block(*law(name, **params))) < SAMPLING_KL_3


def test_non_squared_norm_has_no_law() -> None:
    with pytest.raises(ValueError, match="affine"):
        law("mcg", num_steps=10)
