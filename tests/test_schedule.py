"""Schedules: closed-form round trips and invariants."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from relightify.schedule import NoiseSchedule, ddim_timesteps, linear_schedule


def test_linear_schedule_matches_ldm_definition() -> None:
    s = linear_schedule(1000)
    assert np.isclose(s.betas[0], 0.0015) and np.isclose(s.betas[-1], 0.0195)
    assert np.allclose(np.sqrt(s.betas), np.linspace(0.0015**0.5, 0.0195**0.5, 1000))
    a = s.alphas_cumprod
    assert (np.diff(a) < 0).all() and 0 < a[-1] < 0.01


def test_x0_eps_round_trip() -> None:
    s = linear_schedule(50)
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(4, 3, 5, 5, generator=g, dtype=torch.float64)
    eps = torch.randn(x0.shape, generator=g, dtype=torch.float64)
    t = torch.tensor([0, 7, 30, 49])
    xt = s.q_sample(x0, t, eps)
    assert torch.allclose(s.x0_from_eps(xt, t, eps), x0, atol=1e-10)
    assert torch.allclose(s.eps_from_x0(xt, t, x0), eps, atol=1e-10)
    # t = -1 is the clean level.
    assert torch.equal(s.q_sample(x0, -1, eps), x0)


def test_q_sample_variance() -> None:
    s = linear_schedule(100)
    x0 = torch.zeros(200_000, dtype=torch.float64)
    eps = torch.randn(200_000, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    xt = s.q_sample(x0, 60, eps)
    assert abs(xt.var().item() - (1 - s.alphas_cumprod[60])) < 0.01


def test_ddim_timesteps() -> None:
    steps = ddim_timesteps(1000, 200)
    assert steps[0] == 1 and steps[-1] == 996 and len(steps) == 200
    assert (np.diff(steps) == 5).all()
    for t, n in ((10, 10), (1000, 1000), (1000, 7), (1000, 1)):
        steps = ddim_timesteps(t, n)
        assert len(steps) == n and (np.diff(steps) > 0).all() and 0 <= steps[0] < steps[-1] + 1
        assert steps[-1] < t
    with pytest.raises(ValueError):
        ddim_timesteps(10, 11)


def test_bad_betas() -> None:
    with pytest.raises(ValueError):
        NoiseSchedule(np.array([0.1, 1.0]))
