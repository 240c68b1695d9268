"""MCG inpainting as Relightify's Eq. 9 (after Chung et al. 2022, "Improving Diffusion Models
for Inverse Problems using Manifold Constraints"), with channel-wise inpainting: every step is
an ancestral reverse step of all channels, the known texture latent forward-diffused to the
new level and pasted through the known mask, and the gradient of the known-region residual of
z0_hat (predicted from z_t) subtracted from the unknown texture and from every reflectance
channel (every entry the constraint does not observe).

Code name -> paper symbol (Relightify Eq. 9):

    z_T             z_T ~ N(0, I), the start noise (given by the harness)
    t, s            t and t - 1 (or the next level of a strided chain)
    z_unknown       z_{t-1}^unknown ~ N(mu_theta(z_t, t), Sigma_theta) (Eq. 9a)
    pred.z0_hat     hat z_0 = (z_t - sqrt(1 - alpha_bar_t) eps_theta) / sqrt(alpha_bar_t) (9c)
    pred.residual   ||(z_{T_0} - hat z_{T_0}) . m||, so L = residual^2 (Eq. 9d)
    pred.grad       dL/dz_t (norm="squared") or d sqrt(L)/dz_t (norm="l2")
    step_size       alpha (Eq. 9e, 9f)
    z               m . z_{T_{t-1}}^known + (1 - m) . (z_{t-1}^unknown - alpha grad) (9b, 9e, 9f)

Step-size convention. Eq. 9 differentiates the squared norm with a constant alpha. The
official MCG code (and DPS) differentiate the non-squared norm ||r|| with step 1.0, which is
the squared loss with alpha = step / (2 ||r||): the step no longer scales with the residual.
Both are here; the default is the official norm (norm="l2"), since Eq. 9 gives no value of
alpha and the squared form's useful alpha depends on the latent scale and the size of the
known region, with step_size 0.5 rather than the official 1.0, the value chosen on the
shipped compact checkpoint by ``benchmarks/tune_mcg_step.py --algorithm mcg``. The callback
reports the residual and the effective alpha every step. A constant alpha (norm="squared")
accumulates over the steps, so scale it with 1 / N when the number of steps N changes; the
best multiple of 1 / N was measured on the Gaussian exactness test
(``benchmarks/bench_gaussian_kl.py``). z0_hat is not clamped (latents are not bounded to
[-1, 1]); every step is detached, so memory does not grow with the number of steps.

Measured figures (PSNR of each step on the trained model, KL on the Gaussian):
docs/samplers.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from relightify.inpaint import _steps
from relightify.schedule import NoiseSchedule

__all__ = ["Params", "sample"]


@dataclass(frozen=True)
class Params:
    num_steps: int | None = None
    """Reverse steps; None: every level of the schedule (T, the paper's MCG)."""
    step_size: float = 0.5
    """alpha of Eq. 9e-9f (for norm="l2": the step along the normalised gradient)."""
    norm: _steps.Norm = "l2"
    """"l2": differentiate ||r|| (official MCG/DPS code); "squared": ||r||^2 (Eq. 9d)."""
    reflectance_step: float = 1.0
    """Multiplier of alpha on the channels observed nowhere (the reflectance maps' latents):
    1 is Eq. 9f as written; 0 leaves them to the reverse step (``_steps.channel_step``)."""

    def __post_init__(self) -> None:
        _steps.check_num_steps(self.num_steps)
        _steps.check_gradient_params(self.step_size, self.norm, self.reflectance_step)

    def model_calls(self, schedule: NoiseSchedule) -> int:
        return self.num_steps or schedule.num_steps


sample = _steps.mcg_sampler(Params, _steps.ddpm_reverse)
"""``sample(denoiser, z_T, schedule, constraint, params=None, *, generator, callback=None)
-> z0``: an MCG step (``_steps.mcg_step``) on the ancestral step at every level."""
