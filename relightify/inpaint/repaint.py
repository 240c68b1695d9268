"""RePaint (Lugmayr et al. 2022, "RePaint: Inpainting using Denoising Diffusion Probabilistic
Models"): replacement steps with resampling. The chain walks down the levels; at every
resampling point it is re-noised ``jump_length`` levels up and denoised again, so that the
unknown part can harmonise with the pasted known part; each point does this
``jump_n_sample - 1`` times. Defaults 10 and 10, as its authors suggest.

Code name -> paper symbol (RePaint Algorithm 1, Sec. 4.2 "Resampling"):

    z_T             x_T ~ N(0, I), the start noise (given by the harness)
    jump_length     j, the jump length; jump_n_sample: U, the number of resamplings
    down step       lines 4-8: x_{t-1}^known (Eq. 9b here), x_{t-1}^unknown (Eq. 9a), pasted
                    through m (as Score-SDE: _steps.replacement_step; line 5 with the noise
                    scale sqrt(1 - alpha_bar), as in the authors' code)
    up step         line 10: x_t ~ N(sqrt(1 - beta) x_{t-1}, beta I), one level at a time
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import torch

from relightify.denoiser import Denoiser
from relightify.inpaint import _steps
from relightify.inpaint.constraint import Constraint
from relightify.schedule import NoiseSchedule

__all__ = ["Params", "jump_schedule", "sample"]


@dataclass(frozen=True)
class Params:
    num_steps: int | None = None
    """Levels of the chain; None: every level of the schedule (T); fewer: a strided chain
    (RePaint's own runs use 250 of a 1000-level model)."""
    jump_length: int = 10
    jump_n_sample: int = 10

    def __post_init__(self) -> None:
        _steps.check_num_steps(self.num_steps)
        if self.jump_length < 1 or self.jump_n_sample < 1:
            raise ValueError(
                f"jump_length and jump_n_sample must be >= 1, got {self.jump_length},"
                f" {self.jump_n_sample}"
            )

    def model_calls(self, schedule: NoiseSchedule) -> int:
        return _down_steps(
            jump_schedule(self._length(schedule), self.jump_length, self.jump_n_sample)
        )

    def _length(self, schedule: NoiseSchedule) -> int:
        return self.num_steps or schedule.num_steps


def jump_schedule(num_steps: int, jump_length: int, jump_n_sample: int) -> list[int]:
    """The positions the chain visits, as indices into its N = num_steps levels: from N - 1
    (the noisiest) to -1 (clean), each move +1 (re-noise) or -1 (a model call).

    Resampling points sit every jump_length levels counted from the clean end (positions
    -1, jump_length - 1, ...), below the top block (a point needs jump_length levels above it
    that are not the start); arriving at one from above, the chain goes back up jump_length
    levels and down again, jump_n_sample - 1 times. N = 250, 10, 10 gives 2,410 down steps.
    """
    if num_steps < 1 or jump_length < 1 or jump_n_sample < 1:
        raise ValueError("num_steps, jump_length and jump_n_sample must all be >= 1")
    # remaining[p]: resamplings left at the point p levels above clean (position p - 1).
    remaining = {p: jump_n_sample - 1 for p in range(0, num_steps - jump_length, jump_length)}
    path, p = [num_steps - 1], num_steps
    while p > 0:
        p -= 1
        path.append(p - 1)
        if remaining.get(p, 0) > 0:
            remaining[p] -= 1
            path.extend(range(p, p + jump_length))  # up to position p + jump_length - 1
            p += jump_length
    return path


def _down_steps(path: list[int]) -> int:
    return sum(b < a for a, b in pairwise(path))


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
    constraint.known. callback gets {step, num_steps, t, t_next, z, z0_hat, residual (B,)}
    after each down step (model call); up steps are not reported."""
    params = params or Params()
    constraint = _steps.active(constraint, z_T)
    lv = _steps.levels(schedule, params.num_steps)
    ascending = lv[-2::-1]  # position k -> level; position -1 -> clean
    path = jump_schedule(len(ascending), params.jump_length, params.jump_n_sample)
    total = _down_steps(path)
    z, step = z_T, 0
    for a, b in pairwise(path):
        t, s = (ascending[a] if a >= 0 else -1), (ascending[b] if b >= 0 else -1)
        if b > a:
            z = _steps.renoise(schedule, z, t, s, generator)
            continue
        z, pred, info = _steps.replacement_step(schedule, denoiser, z, t, s, constraint, generator)
        _steps.report_step(callback, step, total, t, s, z, pred, info)
        step += 1
    return z
