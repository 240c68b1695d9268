"""What an inpainting sampler holds fixed: the known latents and where they are known.

The mask is kept per element (channel and cell), so that one object says both *where* the
texture is observed (the spatial known mask) and *which channels* are observed (texture only,
texture plus normals, any subset): the paper's "channel-wise inpainting", where the
reflectance channels are completed from noise alongside the unobserved texture.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

__all__ = ["Constraint"]


@dataclass(frozen=True)
class Constraint:
    """known: (B|1, C, ...) clean latents z_{T_0} (zero outside the mask); known_mask: the same
    shape, 1.0 where an entry is observed and 0.0 elsewhere. Both broadcast against the
    sampler's z (B, C, ...). Build with ``from_channels``."""

    known: torch.Tensor
    known_mask: torch.Tensor

    def __post_init__(self) -> None:
        if self.known.shape != self.known_mask.shape:
            raise ValueError(
                f"known {tuple(self.known.shape)} and known_mask {tuple(self.known_mask.shape)}"
                " must have the same shape"
            )
        if not ((self.known_mask == 0) | (self.known_mask == 1)).all():
            raise ValueError("known_mask must hold only 0 and 1")

    @classmethod
    def from_channels(
        cls, known: torch.Tensor, known_mask: torch.Tensor, channels: Sequence[int]
    ) -> Constraint:
        """known (B, C, ...) latents; known_mask (B|1, 1|C, ...) bool or {0, 1}, the cells where
        they are observed (one spatial mask, or one per channel); channels: the indices along
        dim 1 that are observed (the others are completed from noise everywhere)."""
        if known_mask.ndim != known.ndim:
            raise ValueError(
                f"known_mask has {known_mask.ndim} dims, known has {known.ndim}; expected"
                " (B|1, 1|C, ...) against (B, C, ...)"
            )
        num_channels = known.shape[1]
        if not channels or any(not 0 <= c < num_channels for c in channels):
            raise ValueError(
                f"channels {list(channels)} must be a non-empty subset of 0..{num_channels - 1}"
            )
        selected = torch.zeros(num_channels, dtype=known.dtype, device=known.device)
        selected[list(channels)] = 1.0
        selected = selected.reshape(1, -1, *([1] * (known.ndim - 2)))
        mask = (known_mask.to(known.dtype) > 0.5).to(known.dtype) * selected
        try:
            mask = torch.broadcast_to(mask, known.shape).contiguous()
        except RuntimeError as err:
            raise ValueError(
                f"known_mask {tuple(known_mask.shape)} does not broadcast to known"
                f" {tuple(known.shape)}"
            ) from err
        return cls(known * mask, mask)

    @property
    def is_empty(self) -> bool:
        """True when nothing is observed (the samplers then run unconditionally)."""
        return not bool(self.known_mask.any())

    @property
    def observed_channels(self) -> tuple[int, ...]:
        """Indices along dim 1 with at least one observed entry."""
        per_channel = self.known_mask.transpose(0, 1).reshape(self.known_mask.shape[1], -1)
        return tuple(int(c) for c in torch.nonzero(per_channel.any(1)).flatten())

    def check_against(self, z: torch.Tensor) -> None:
        """Raise unless the constraint broadcasts against z (B, C, ...)."""
        try:
            shape = torch.broadcast_shapes(self.known.shape, z.shape)
        except RuntimeError as err:
            raise ValueError(
                f"constraint of shape {tuple(self.known.shape)} does not fit z {tuple(z.shape)}"
            ) from err
        if shape != z.shape:
            raise ValueError(
                f"constraint {tuple(self.known.shape)} is larger than z {tuple(z.shape)}"
            )
