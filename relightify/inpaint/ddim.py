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

from relightify.inpaint import _steps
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


sample = _steps.prior_sampler("ddim", Params, _steps.ddim_reverse)
"""``sample(denoiser, z_T, schedule, constraint, params=None, *, generator, callback=None)
-> z0``: DDIM steps (``_steps.ddim_step``, Params.eta) down the sub-sequence; no constraint."""
