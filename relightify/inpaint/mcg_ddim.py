"""MCG with DDIM steps (Relightify, Sec. 3.3 "Note on inpainting algorithm" and Sec. 4.6: N = 200
of the T = 1000 levels): Eq. 9 with the ancestral reverse step (Eq. 9a) replaced by a DDIM step
between the levels of a sub-sequence.

Code name -> paper symbol (Relightify Eq. 9; DDIM: Song, Meng and Ermon 2021):

    z_T             z_T ~ N(0, I), the start noise (given by the harness)
    t, s            tau_i and tau_{i-1} of the DDIM sub-sequence (DDIM Sec. 4.2)
    z_unknown       the DDIM step from z_t (DDIM Eq. 12, sigma of Eq. 16 with eta), for Eq. 9a
    pred.z0_hat     hat z_0 (Eq. 9c), also DDIM's "predicted x_0"
    pred.residual   ||(z_{T_0} - hat z_{T_0}) . m|| (Eq. 9d: L = residual^2)
    step_size       alpha (Eq. 9e, 9f), applied once per DDIM step
    z               m . z_{T_s}^known + (1 - m) . (z_s^unknown - alpha grad) (9b, 9e, 9f)

The step-size convention is the one of ``relightify.inpaint.mcg`` (the non-squared norm, as
the official MCG code); see there. The default step, 0.5, was chosen on the shipped compact
checkpoint with ``benchmarks/tune_mcg_step.py``. A constant alpha (norm="squared") is applied
once per DDIM step: scale it with 1 / N; its best multiple depends on eta (deterministic steps,
eta = 0, want a smaller one than eta = 1, where this is strided MCG). The known latent is
pasted forward-diffused with fresh noise at every level, as in Eq. 9b, whatever eta is.

Resampling (``jump_n_sample`` > 1; off by default): RePaint's schedule of jumps (Lugmayr et
al. 2022, Sec. 4.2 and Algorithm 1; ``_steps.jump_schedule``) walked on the DDIM levels, every
move down an MCG+DDIM step and every move up the forward jump q(z_t | z_s), as RePaint's.
RePaint resamples so that the unknown part can harmonise with the pasted known part; here the
manifold-constraint gradient is kept on every step as well.

Measured figures (PSNR against the step on the trained model, KL on the Gaussian, run time):
docs/samplers.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from relightify.inpaint import _steps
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
    reflectance_step: float = 1.0
    """Multiplier of alpha on the channels observed nowhere (the reflectance maps' latents):
    1 is Eq. 9f as written; 0 leaves them to the reverse step (``_steps.channel_step``)."""
    jump_n_sample: int = 1
    """RePaint's resampling on the DDIM levels (``_steps.run_path``): at every jump_length-th
    level the chain is re-noised jump_length levels up and walked down again, jump_n_sample - 1
    times; 1 (default) is the paper's MCG+DDIM, without resampling."""
    jump_length: int = 10
    """Levels of the DDIM sub-sequence per jump (used when jump_n_sample > 1)."""

    def __post_init__(self) -> None:
        _steps.check_num_steps(self.num_steps)
        _steps.check_eta(self.eta)
        _steps.check_gradient_params(self.step_size, self.norm, self.reflectance_step)
        _steps.check_jumps(self.jump_length, self.jump_n_sample)

    def model_calls(self, schedule: NoiseSchedule) -> int:
        path = _steps.jump_schedule(self.num_steps, self.jump_length, self.jump_n_sample)
        return _steps.down_steps(path)


sample = _steps.mcg_sampler(Params, _steps.ddim_reverse, resampling=True)
"""``sample(denoiser, z_T, schedule, constraint, params=None, *, generator, callback=None)
-> z0``: an MCG step (``_steps.mcg_step``) on the DDIM step at every move
down the sub-sequence, on RePaint's path of jumps when Params.jump_n_sample > 1."""
