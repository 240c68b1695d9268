"""Denoisers: the one interface every sampler in ``relightify.inpaint`` calls.

A denoiser is a callable ``(z_t, t) -> (eps, z0_hat)``: ``z_t`` (B, ...) is a batch at the
integer level ``t`` (0-based, as in ``relightify.schedule``), ``eps`` the predicted noise and
``z0_hat`` the clean sample it implies (DDPM Eq. 15), both shaped like ``z_t``. The samplers
own their loops and call the denoiser themselves, with autograd on when they need a gradient
through it (MCG); the harness wraps the denoiser in ``CountingDenoiser`` to count the calls.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import torch

from relightify.schedule import NoiseSchedule

__all__ = ["CountingDenoiser", "Denoiser", "EpsDenoiser"]


class Denoiser(Protocol):
    def __call__(self, z_t: torch.Tensor, t: int) -> tuple[torch.Tensor, torch.Tensor]:
        """z_t (B, ...) at level t -> (eps, z0_hat), both (B, ...)."""
        ...


class EpsDenoiser:
    """Wraps an eps-prediction network ``eps_fn(z_t (B, ...), t (B,) long) -> eps (B, ...)``
    and its schedule: z0_hat = (z_t - sqrt(1 - alpha_bar_t) eps) / sqrt(alpha_bar_t)."""

    def __init__(
        self, eps_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], schedule: NoiseSchedule
    ) -> None:
        self.eps_fn = eps_fn
        self.schedule = schedule

    def __call__(self, z_t: torch.Tensor, t: int) -> tuple[torch.Tensor, torch.Tensor]:
        if not 0 <= t < self.schedule.num_steps:
            raise ValueError(f"level t={t} outside the schedule's 0..{self.schedule.num_steps - 1}")
        t_batch = torch.full((z_t.shape[0],), t, dtype=torch.long, device=z_t.device)
        eps = self.eps_fn(z_t, t_batch)
        if eps.shape != z_t.shape:
            raise ValueError(f"eps_fn returned shape {tuple(eps.shape)} for z_t {tuple(z_t.shape)}")
        return eps, self.schedule.x0_from_eps(z_t, t, eps)


class CountingDenoiser:
    """Counts the calls made to a denoiser: ``calls`` (network evaluations), ``grad_calls``
    (those made with autograd on, i.e. followed by a backward pass) and ``levels`` (the t of
    each call, in order)."""

    def __init__(self, denoiser: Denoiser) -> None:
        self.denoiser = denoiser
        self.calls = 0
        self.grad_calls = 0
        self.levels: list[int] = []

    def __call__(self, z_t: torch.Tensor, t: int) -> tuple[torch.Tensor, torch.Tensor]:
        self.calls += 1
        self.grad_calls += int(torch.is_grad_enabled())
        self.levels.append(int(t))
        return self.denoiser(z_t, t)

    def reset(self) -> None:
        self.calls = self.grad_calls = 0
        self.levels.clear()
