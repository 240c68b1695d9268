"""Shared pieces of the tests of relightify.inpaint: a small random eps-network and a fixture
that runs a module on one thread (the samplers' tiny tensors lose more to thread hand-offs on
a shared 2-core machine than they gain)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import torch
from torch import nn


class TinyEps(nn.Module):
    """A small random eps-network on (B, 12, h, w), time-conditioned (t / num_steps)."""

    def __init__(self, seed: int = 0, num_steps: int = 1000) -> None:
        super().__init__()
        torch.manual_seed(seed)
        self.inp = nn.Conv2d(12, 16, 3, padding=1)
        self.time = nn.Linear(1, 16)
        self.out = nn.Conv2d(16, 12, 3, padding=1)
        self.num_steps = num_steps
        self.requires_grad_(False)

    def forward(self, z: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        level = t[:, None].float() / self.num_steps
        return self.out(torch.tanh(self.inp(z) + self.time(level)[:, :, None, None]))


@pytest.fixture(scope="module", autouse=True)
def single_thread() -> Iterator[None]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def write_partial_texture(folder, res: int) -> tuple[np.ndarray, np.ndarray]:
    """Write ``partial.png`` (random colours on the left half) and ``known_mask.png`` of size
    res into ``folder``; returns (texture (res, res, 3), known (res, res)) as written."""
    from uvmaps.image_io import write_png

    rng = np.random.default_rng(0)
    known = np.zeros((res, res), np.float32)
    known[:, : res // 2] = 1.0
    texture = rng.uniform(0.2, 0.8, (res, res, 3)).astype(np.float32) * known[..., None]
    write_png(folder / "partial.png", texture)
    write_png(folder / "known_mask.png", known)
    return texture, known
