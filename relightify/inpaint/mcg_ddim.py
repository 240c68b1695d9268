"""MCG with DDIM steps (Relightify, Sec. 3.3 "Note on inpainting algorithm" and Sec. 4.6: N = 200
of the T = 1000 levels, "roughly 12 seconds" on an RTX 2080 Ti): Eq. 9 with the ancestral
reverse step (Eq. 9a) replaced by a DDIM step between the levels of a sub-sequence.

Code name -> paper symbol (Relightify Eq. 9; DDIM: Song, Meng and Ermon 2021):

    z_T             z_T ~ N(0, I), the start noise (given by the harness)
    t, s            tau_i and tau_{i-1} of the DDIM sub-sequence (DDIM Sec. 4.2)
    z_unknown       the DDIM step from z_t (DDIM Eq. 12, sigma of Eq. 16 with eta), for Eq. 9a
    pred.z0_hat     hat z_0 (Eq. 9c), also DDIM's "predicted x_0"
    pred.residual   ||(z_{T_0} - hat z_{T_0}) . m|| (Eq. 9d: L = residual^2)
    step_size       alpha (Eq. 9e, 9f), applied once per DDIM step
    z               m . z_{T_s}^known + (1 - m) . (z_s^unknown - alpha grad) (9b, 9e, 9f)

The step-size convention is the one of ``relightify.inpaint.mcg`` (the non-squared norm, as
the official MCG code); see there. The default step, 0.5, was measured on the committed
compact checkpoint (``benchmarks/tune_mcg_step.py``: 8 val subjects, the texture seen on 62% or
45% of the face): against no gradient (step 0, the replacement method) it gains 4.8 and 7.2 dB
on the hidden texture, 1.4 and 2.3 dB on the diffuse albedo and 0.4 and 1.0 dB on the specular
albedo; 1.0 gains a further 0.1-0.2 dB on the texture and 0.2-0.5 dB on the specular albedo
but loses 0.1 and 1.3 dB on the diffuse albedo; steps of 2 and more lose texture and diffuse
albedo. With deterministic steps (eta = 0)
the best constant alpha on the Gaussian exactness test is about 1.7 / N (squared norm), with
eta = 1 (where this is strided MCG) about 4 / N. The known latent is pasted forward-diffused
with fresh noise at every level, as in Eq. 9b, whatever eta is.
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
    """N, the DDIM sub-sequence length (the paper's 200)."""
    eta: float = 0.0
    """eta of DDIM Eq. 16: 0 (default) deterministic DDIM; 1 makes this strided MCG."""
    step_size: float = 0.5
    """alpha of Eq. 9e-9f (for norm="l2": the step along the normalised gradient); 0.5 measured
    best on the compact checkpoint (module notes)."""
    norm: _steps.Norm = "l2"
    """"l2": differentiate ||r|| (official MCG/DPS code); "squared": ||r||^2 (Eq. 9d)."""

    def __post_init__(self) -> None:
        _steps.check_num_steps(self.num_steps)
        _steps.check_eta(self.eta)
        _steps.check_gradient_params(self.step_size, self.norm)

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
    """z_T (B, C, ...) start noise -> z0 (B, C, ...) with the observed entries equal to
    constraint.known. callback gets {step, num_steps, t, t_next, z, z0_hat, residual (B,),
    step_size (B,): the effective alpha for the squared loss} after each step. Without a
    constraint this is DDIM sampling."""
    params = params or Params()

    def reverse(z_t: torch.Tensor, t: int, s: int, pred: _steps.Prediction) -> torch.Tensor:
        return _steps.ddim_step(schedule, z_t, t, s, pred.eps, pred.z0_hat, params.eta, generator)

    return _steps.run_mcg(schedule, denoiser, reverse, z_T, constraint, params, generator, callback)
