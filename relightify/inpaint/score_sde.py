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

from relightify.inpaint import _steps

__all__ = ["Params", "sample"]


class Params(_steps.LevelParams):
    """num_steps: reverse steps; None: every level of the schedule (T); fewer: a strided
    chain."""


sample = _steps.replacement_sampler(Params)
"""``sample(denoiser, z_T, schedule, constraint, params=None, *, generator, callback=None)
-> z0``: a replacement step (``_steps.replacement_step``) at every level."""
