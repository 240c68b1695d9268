"""Inpainting samplers on one latent diffusion model: one module per algorithm, each with the
same public loop ``sample(denoiser, z_T, schedule, constraint, params, *, generator,
callback=None) -> z0`` and its own ``Params``.

    ddpm, ddim              the prior, unconditionally (constraint None or empty)
    score_sde               replacement (Eq. 9 without the gradient term)
    repaint                 replacement with resampling (jump_length, jump_n_sample)
    mcg, mcg_ddim           Relightify Eq. 9 (manifold-constrained gradient), DDPM or DDIM steps;
                            mcg_ddim optionally with RePaint's resampling (jump_n_sample > 1)
"""

from __future__ import annotations

from types import ModuleType

from relightify.inpaint import ddim, ddpm, mcg, mcg_ddim, repaint, score_sde
from relightify.inpaint.constraint import Constraint

__all__ = ["ALGORITHMS", "INPAINTING", "UNCONDITIONAL", "Constraint", "algorithm"]

ALGORITHMS: dict[str, ModuleType] = {
    "ddpm": ddpm,
    "ddim": ddim,
    "score_sde": score_sde,
    "repaint": repaint,
    "mcg": mcg,
    "mcg_ddim": mcg_ddim,
}
INPAINTING = ("mcg", "mcg_ddim", "score_sde", "repaint")
UNCONDITIONAL = ("ddpm", "ddim")


def algorithm(name: str) -> ModuleType:
    """The module of a sampler by name (it has ``sample`` and ``Params``)."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; expected one of {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]
