"""Ancestral DDPM sampling of the prior (Ho et al. 2020, Algorithm 2), no constraint.

Code name -> paper symbol (DDPM):

    z_T             x_T ~ N(0, I), the start noise (given by the harness)
    t, s            the level t and the next one, t - 1 (or the next of a strided chain)
    pred.eps        eps_theta(x_t, t)
    z               x_{t-1} = mu_theta(x_t, t) + sigma_t noise (Eq. 11, sigma_t^2 of Eq. 7)
"""

from __future__ import annotations

import torch

from relightify.denoiser import Denoiser
from relightify.inpaint import _steps
from relightify.inpaint.constraint import Constraint
from relightify.schedule import NoiseSchedule

__all__ = ["Params", "sample"]


class Params(_steps.LevelParams):
    """num_steps: reverse steps; None: every level of the schedule (T); fewer: a strided
    chain."""


def sample(
    denoiser: Denoiser,
    z_T: torch.Tensor,
    schedule: NoiseSchedule,
    constraint: Constraint | None,
    params: Params | None = None,
    *,
    generator: torch.Generator,
    callback: _steps.Callback | None = None,
) -> torch.Tensor:
    """z_T (B, ...) start noise -> z0 (B, ...), a sample of the prior. constraint must be
    None or empty. callback gets {step, num_steps, t, t_next, z, z0_hat} after each step."""
    _steps.require_unconditional(constraint, "ddpm")
    params = params or Params()

    def reverse(z_t: torch.Tensor, t: int, s: int, pred: _steps.Prediction) -> torch.Tensor:
        return _steps.ddpm_step(schedule, z_t, t, s, pred.eps, generator)

    return _steps.run_prior(schedule, denoiser, reverse, z_T, params.num_steps, callback)
