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

from relightify.inpaint import _steps
from relightify.inpaint._steps import jump_schedule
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
        _steps.check_jumps(self.jump_length, self.jump_n_sample)

    def model_calls(self, schedule: NoiseSchedule) -> int:
        return _steps.down_steps(
            jump_schedule(self._length(schedule), self.jump_length, self.jump_n_sample)
        )

    def _length(self, schedule: NoiseSchedule) -> int:
        return self.num_steps or schedule.num_steps


sample = _steps.replacement_sampler(Params, resampling=True)
"""``sample(denoiser, z_T, schedule, constraint, params=None, *, generator, callback=None)
-> z0``: replacement steps on RePaint's path of jumps (``_steps.run_path``)."""
