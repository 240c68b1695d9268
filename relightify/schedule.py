"""Diffusion noise schedules and the closed-form relations between x0, x_t and eps.

Notation (DDPM, Ho et al. 2020): ``alpha_bar_t = prod_{s<=t} (1 - beta_s)``, and the forward
process ``q(x_t | x_0) = N(sqrt(alpha_bar_t) x_0, (1 - alpha_bar_t) I)`` (Eq. 4), so that

    x_t = sqrt(alpha_bar_t) x_0 + sqrt(1 - alpha_bar_t) eps          (q_sample)
    x_0 = (x_t - sqrt(1 - alpha_bar_t) eps) / sqrt(alpha_bar_t)      (x0_from_eps; Eq. 15)

Timesteps are 0-based indices into ``alpha_bar`` (t = 0 is the least noisy level, T - 1 the
most), as in the LDM code. Everything here is pure: no I/O, no randomness of its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["NoiseSchedule", "ddim_timesteps", "linear_schedule"]


@dataclass(frozen=True)
class NoiseSchedule:
    """betas (T,) float64 in (0, 1)."""

    betas: np.ndarray

    def __post_init__(self) -> None:
        b = np.asarray(self.betas, np.float64)
        if b.ndim != 1 or len(b) < 1 or (b <= 0).any() or (b >= 1).any():
            raise ValueError("betas must be a non-empty 1-D array in (0, 1)")
        object.__setattr__(self, "betas", b)
        # alpha_bar with 1.0 appended (index -1), and its torch copies per (dtype, device):
        # the samplers look levels up several times per step.
        object.__setattr__(self, "_table", np.concatenate([np.cumprod(1.0 - b), [1.0]]))
        object.__setattr__(self, "_tables", {})

    @property
    def num_steps(self) -> int:
        return len(self.betas)

    @property
    def alphas_cumprod(self) -> np.ndarray:
        """alpha_bar_t, (T,) float64, decreasing (a copy)."""
        return self._table[:-1].copy()

    def alpha_bar(self, t: torch.Tensor | int, like: torch.Tensor) -> torch.Tensor:
        """alpha_bar at integer timesteps t (scalar or (B,)), shaped to broadcast with ``like``
        (B, ...) and of its dtype and device. t = -1 means alpha_bar = 1 (no noise)."""
        key = (like.dtype, like.device)
        table = self._tables.get(key)
        if table is None:
            table = self._tables[key] = torch.as_tensor(
                self._table, dtype=like.dtype, device=like.device
            )
        t = torch.as_tensor(t, device=like.device, dtype=torch.long)
        a = table[t]  # index -1 picks the appended 1.0
        return a.reshape(-1, *([1] * (like.ndim - 1))) if a.ndim else a

    def q_sample(self, x0: torch.Tensor, t, noise: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(alpha_bar_t) x0 + sqrt(1 - alpha_bar_t) noise (DDPM Eq. 4)."""
        a = self.alpha_bar(t, x0)
        return a.sqrt() * x0 + (1.0 - a).sqrt() * noise

    def x0_from_eps(self, x_t: torch.Tensor, t, eps: torch.Tensor) -> torch.Tensor:
        """The x0 that, noised with eps to level t, gives x_t (DDPM Eq. 15)."""
        a = self.alpha_bar(t, x_t)
        return (x_t - (1.0 - a).sqrt() * eps) / a.sqrt()

    def eps_from_x0(self, x_t: torch.Tensor, t, x0: torch.Tensor) -> torch.Tensor:
        a = self.alpha_bar(t, x_t)
        return (x_t - a.sqrt() * x0) / (1.0 - a).sqrt()


def linear_schedule(
    num_steps: int = 1000, beta_start: float = 0.0015, beta_end: float = 0.0195
) -> NoiseSchedule:
    """LDM's "linear" schedule: betas = linspace(sqrt(start), sqrt(end), T) ** 2 (the CompVis
    latent-diffusion default for 64x64 latents: 0.0015 to 0.0195, T = 1000)."""
    if num_steps < 1:
        raise ValueError(f"num_steps must be positive, got {num_steps}")
    return NoiseSchedule(np.linspace(beta_start**0.5, beta_end**0.5, num_steps) ** 2)


def ddim_timesteps(num_train_steps: int, num_steps: int) -> np.ndarray:
    """LDM's uniform DDIM sub-sequence, strictly increasing: c = T // N, steps 0, c, 2c, ...
    plus 1 (for T = 1000 and N = 200: 1, 6, ..., 996); without the +1 when it would reach T."""
    if not 1 <= num_steps <= num_train_steps:
        raise ValueError(f"need 1 <= num_steps <= {num_train_steps}, got {num_steps}")
    c = num_train_steps // num_steps
    steps = np.arange(0, num_train_steps, c)[:num_steps]
    return steps + 1 if steps[-1] + 1 < num_train_steps else steps
