"""Score-SDE-style inpainting by replacement (Song et al. 2021, "Score-Based Generative
Modeling through Stochastic Differential Equations", Sec. 5 and App. I.2): each step is an
ancestral reverse step of every channel, then the known latent, forward-diffused to the new
level, pasted over the observed entries. Relightify Eq. 9 without the gradient term.

Code name -> paper symbol (Relightify Eq. 9):

    z_T             z_T ~ N(0, I), the start noise (given by the harness)
    t, s            t and t - 1 (or the next level of a strided chain)
    z_unknown       z_{t-1}^unknown (Eq. 9a), inside _steps.replacement_step
    known, M        z_{T_0} and m over the observed channels (constraint)
    z               m . z_{T_{t-1}}^known + (1 - m) . z_{t-1}^unknown (Eq. 9b, 9e, 9f, alpha = 0)

The replacement is an approximation (Song et al. approximate the conditional score by the
joint score at a noised copy of the known part): it is not exact even for Gaussian data.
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
    """z_T (B, C, ...) start noise -> z0 (B, C, ...) with the observed entries equal to
    constraint.known. callback gets {step, num_steps, t, t_next, z, z0_hat, residual (B,)}."""
    params = params or Params()
    constraint = _steps.active(constraint, z_T)

    def step(z_t: torch.Tensor, t: int, s: int) -> tuple[torch.Tensor, _steps.Prediction, dict]:
        return _steps.replacement_step(schedule, denoiser, z_t, t, s, constraint, generator)

    return _steps.run_chain(schedule, params.num_steps, z_T, step, callback)
