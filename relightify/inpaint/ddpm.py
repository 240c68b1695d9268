"""Ancestral DDPM sampling of the prior (Ho et al. 2020, Algorithm 2), no constraint.

Code name -> paper symbol (DDPM):

    z_T             x_T ~ N(0, I), the start noise (given by the harness)
    t, s            the level t and the next one, t - 1 (or the next of a strided chain)
    pred.eps        eps_theta(x_t, t)
    z               x_{t-1} = mu_theta(x_t, t) + sigma_t noise (Eq. 11, sigma_t^2 of Eq. 7)
"""

from __future__ import annotations

from relightify.inpaint import _steps

__all__ = ["Params", "sample"]


class Params(_steps.LevelParams):
    """num_steps: reverse steps; None: every level of the schedule (T); fewer: a strided
    chain."""


sample = _steps.prior_sampler("ddpm", Params, _steps.ddpm_reverse)
"""``sample(denoiser, z_T, schedule, constraint, params=None, *, generator, callback=None)
-> z0``: the ancestral step (``_steps.ddpm_step``) from level to level; no constraint."""
