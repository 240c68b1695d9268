"""DDIM sampling of the prior (Song, Meng and Ermon 2021), eta configurable, no constraint.

Code name -> paper symbol (DDIM):

    z_T             x_T ~ N(0, I), the start noise (given by the harness)
    t, s            tau_i and tau_{i-1} of the sub-sequence (Sec. 4.2); s = -1 is clean
    pred.eps        eps_theta^(t)(x_t)
    pred.z0_hat     the "predicted x_0" of Eq. 12
    eta             eta of Eq. 16 (0: deterministic DDIM; 1: DDPM-like)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from relightify.denoiser import Denoiser
from relightify.inpaint import _steps
from relightify.inpaint.constraint import Constraint
from relightify.schedule import NoiseSchedule

__all__ = ["Params", "sample"]


@dataclass(frozen=True)
class Params:
    num_steps: int = 200
    """N, the length of the sub-sequence (LDM's uniform spacing, relightify.schedule)."""
    eta: float = 0.0

    def __post_init__(self) -> None:
        _steps.check_num_steps(self.num_steps)
        _steps.check_eta(self.eta)

    def model_calls(self, schedule: NoiseSchedule) -> int:
        return self.num_steps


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
    _steps.require_unconditional(constraint, "ddim")
    params = params or Params()

    def reverse(z_t: torch.Tensor, t: int, s: int, pred: _steps.Prediction) -> torch.Tensor:
        return _steps.ddim_step(schedule, z_t, t, s, pred.eps, pred.z0_hat, params.eta, generator)

    return _steps.run_prior(schedule, denoiser, reverse, z_T, params.num_steps, callback)
