"""A prior where every quantity is known in closed form: Gaussian data x ~ N(mu, Sigma) in d
dimensions. Used to test the samplers for exactness (tests and benchmarks/bench_gaussian_kl.py).

The optimal noise predictor. With x_t = sqrt(a) x_0 + sqrt(1 - a) eps (a = alpha_bar_t),
x_0 ~ N(mu, Sigma) and eps ~ N(0, I) independent, (eps, x_t) is jointly Gaussian with
Cov(eps, x_t) = sqrt(1 - a) I and Cov(x_t) = a Sigma + (1 - a) I, so Gaussian conditioning
(Bishop, "Pattern Recognition and Machine Learning", Eq. 2.81) gives the minimiser of the
training loss E||eps - eps_theta(x_t, t)||^2:

    E[eps | x_t] = sqrt(1 - a) (a Sigma + (1 - a) I)^{-1} (x_t - sqrt(a) mu),

and hence E[x_0 | x_t] by DDPM Eq. 15 (Tweedie's formula). The exact inpainting target for
known dims k and unknown dims u is the conditional (Bishop Eq. 2.81-2.82)

    N(mu_u + S_uk S_kk^{-1} (x_k - mu_k),  S_uu - S_uk S_kk^{-1} S_ku).
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import torch

from relightify.schedule import NoiseSchedule

__all__ = ["GaussianEps", "SamplerLaw", "conditional", "fit", "kl_divergence"]


class GaussianEps:
    """eps_fn(x_t (B, d), t (B,) long) -> E[eps | x_t] (B, d) for data N(mean (d,), cov (d, d))
    under ``schedule``; float64 tables, output in the dtype of x_t."""

    def __init__(self, mean: np.ndarray, cov: np.ndarray, schedule: NoiseSchedule) -> None:
        mean, cov = np.asarray(mean, np.float64), np.asarray(cov, np.float64)
        d = len(mean)
        if cov.shape != (d, d) or not np.allclose(cov, cov.T):
            raise ValueError(f"cov must be a symmetric ({d}, {d}) matrix, got {cov.shape}")
        a = schedule.alphas_cumprod[:, None, None]
        gain = np.sqrt(1.0 - a) * np.linalg.inv(a * cov + (1.0 - a) * np.eye(d))  # (T, d, d)
        self.gain = torch.from_numpy(gain)
        self.offset = torch.from_numpy(np.sqrt(a[:, :, 0]) * mean)  # sqrt(a) mu, (T, d)

    def __call__(self, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        gain, offset = self.gain.to(x_t), self.offset.to(x_t)
        if bool((t == t[0]).all()):  # the samplers' case: one matrix for the whole batch
            return (x_t - offset[t[0]]) @ gain[t[0]].T
        return torch.einsum("bij,bj->bi", gain[t], x_t - offset[t])


def conditional(
    mean: np.ndarray, cov: np.ndarray, known: np.ndarray, values: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mean (u,) and covariance (u, u) of the unknown dims given x[known] = values; known is
    a boolean (d,) mask, the unknown dims are the others in order."""
    k, u = np.asarray(known, bool), ~np.asarray(known, bool)
    gain = cov[np.ix_(u, k)] @ np.linalg.inv(cov[np.ix_(k, k)])
    return mean[u] + gain @ (values - mean[k]), cov[np.ix_(u, u)] - gain @ cov[np.ix_(k, u)]


def fit(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample mean (n,) and unbiased covariance (n, n) of samples (N, n)."""
    samples = np.asarray(samples, np.float64)
    return samples.mean(0), np.atleast_2d(np.cov(samples, rowvar=False))


def kl_divergence(
    mean_p: np.ndarray, cov_p: np.ndarray, mean_q: np.ndarray, cov_q: np.ndarray
) -> float:
    """KL(N_p || N_q) in nats: (tr(Q^-1 P) + dm^T Q^-1 dm - n + ln det Q - ln det P) / 2."""
    n = len(mean_p)
    q_inv = np.linalg.inv(cov_q)
    dm = mean_q - mean_p
    _, logdet_p = np.linalg.slogdet(cov_p)
    _, logdet_q = np.linalg.slogdet(cov_q)
    return float(0.5 * (np.trace(q_inv @ cov_p) + dm @ q_inv @ dm - n + logdet_q - logdet_p))


class SamplerLaw:
    """The exact output distribution of a sampler on this prior, by moments (no sampling).

    With the optimal predictor every step is affine in the state plus fresh Gaussian noise:
    eps(x) = G_t x + e_t, hat x_0(x) = J_t x + c_t; an ancestral or DDIM step, the pasting of
    the forward-diffused known part and the MCG gradient of the *squared* norm (affine too:
    d||m (y - hat x_0)||^2 / dx = -2 J^T m (y - hat x_0)) map a Gaussian state to a Gaussian
    state. So the law of the output is N(mean, cov), propagated exactly; MCG with the
    non-squared norm is not affine and has no law here. An independent derivation of the
    samplers' steps (moments, not samples), to test them against and to separate an
    algorithm's bias from sampling error.

    known: boolean (d,) mask of the observed dims, values: their values (k,).
    """

    def __init__(
        self, mean: np.ndarray, cov: np.ndarray, schedule: NoiseSchedule,
        known: np.ndarray, values: np.ndarray,
    ) -> None:  # fmt: skip
        self.mu, self.cov = np.asarray(mean, np.float64), np.asarray(cov, np.float64)
        self.ab = np.concatenate([schedule.alphas_cumprod, [1.0]])  # index -1: clean
        self.schedule = schedule
        self.known = np.asarray(known, bool)
        self.y = np.zeros(len(self.mu))
        self.y[self.known] = values

    def _affine(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(G, e, J, c) with eps = G x + e and hat x_0 = J x + c at level t."""
        a, d = self.ab[t], len(self.mu)
        g = np.sqrt(1.0 - a) * np.linalg.inv(a * self.cov + (1.0 - a) * np.eye(d))
        e = -np.sqrt(a) * g @ self.mu
        return (
            g,
            e,
            (np.eye(d) - np.sqrt(1.0 - a) * g) / np.sqrt(a),
            -np.sqrt(1.0 - a) * e / np.sqrt(a),
        )

    def _reverse(self, t: int, s: int, eta: float | None) -> tuple[np.ndarray, np.ndarray, float]:
        """(A, b, var): the step t -> s as A x + b + sqrt(var) noise; eta None: ancestral."""
        g, e, j, c = self._affine(t)
        a_t, a_s = self.ab[t], self.ab[s]
        if eta is None:
            alpha = a_t / a_s
            k = (1.0 - alpha) / np.sqrt(1.0 - a_t)
            var = (1.0 - alpha) * (1.0 - a_s) / (1.0 - a_t)
            return (np.eye(len(self.mu)) - k * g) / np.sqrt(alpha), -k * e / np.sqrt(alpha), var
        var = eta**2 * (1.0 - a_s) / (1.0 - a_t) * (1.0 - a_t / a_s)
        dirn = np.sqrt(max(1.0 - a_s - var, 0.0))
        return np.sqrt(a_s) * j + dirn * g, np.sqrt(a_s) * c + dirn * e, var

    def _gradient_step(self, t: int, alpha: float) -> tuple[np.ndarray, np.ndarray]:
        """-alpha dL/dx for L = ||m (y - hat x_0)||^2, as (A, b)."""
        _, _, j, c = self._affine(t)
        jm = j.T * self.known  # J^T m
        return -2.0 * alpha * jm @ j, -2.0 * alpha * jm @ (c - self.y)

    def run(self, name: str, params) -> tuple[np.ndarray, np.ndarray]:
        """Mean (d,) and cov (d, d) of the output of sampler ``name`` with ``params``."""
        from relightify.inpaint import _steps

        if getattr(params, "norm", "squared") != "squared":
            raise ValueError("only MCG with norm='squared' is affine; no closed-form law")
        conditional = name not in ("ddpm", "ddim")
        eta = getattr(params, "eta", None) if name in ("ddim", "mcg_ddim") else None
        lv = _steps.levels(self.schedule, params.num_steps)
        if getattr(params, "jump_n_sample", 1) > 1:  # RePaint; MCG+DDIM with resampling
            asc = lv[-2::-1]
            path = _steps.jump_schedule(len(asc), params.jump_length, params.jump_n_sample)
            moves = [
                (asc[a] if a >= 0 else -1, asc[b] if b >= 0 else -1) for a, b in pairwise(path)
            ]
        else:
            moves = list(pairwise(lv))
        m, s_ = np.zeros(len(self.mu)), np.eye(len(self.mu))
        for t, s in moves:
            if s > t:  # RePaint's re-noising
                r = self.ab[s] / self.ab[t]
                m, s_ = np.sqrt(r) * m, r * s_ + (1.0 - r) * np.eye(len(m))
                continue
            a, b, var = self._reverse(t, s, eta)
            if name in ("mcg", "mcg_ddim"):
                ga, gb = self._gradient_step(t, params.step_size)
                a, b = a + ga, b + gb
            m, s_ = a @ m + b, a @ s_ @ a.T + var * np.eye(len(m))
            if conditional:
                m, s_ = self._paste(m, s_, s)
        return m, s_

    def _paste(self, m: np.ndarray, cov: np.ndarray, s: int) -> tuple[np.ndarray, np.ndarray]:
        """Known dims replaced by N(sqrt(a_s) y, (1 - a_s) I), independent of the rest."""
        k = self.known
        m, cov = m.copy(), cov.copy()
        m[k] = np.sqrt(self.ab[s]) * self.y[k]
        cov[k, :] = 0.0
        cov[:, k] = 0.0
        cov[np.ix_(k, k)] = (1.0 - self.ab[s]) * np.eye(int(k.sum()))
        return m, cov
