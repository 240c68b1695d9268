"""From a partial UV texture to a latent constraint, and back: the encode-side helpers.

Latent inpainting leaks at the mask border unless three things are done:

1. the known mask goes from UV to latent resolution *conservatively*: a latent cell counts as
   known only when every texel it covers is known (``downsample_known_mask``);
2. the partial map is hole-filled before encoding (``fill_holes``): zeros in the holes would
   bleed into the latents of border cells through the encoder's receptive field. Holes are
   the unknown texels *of the UV layout's face region* (``layout_mask``): outside it the map
   is kept as given, which is what the autoencoder saw in training (the texture is black
   there). Filling the background too makes the encoder's input unlike any training map, and
   that corrupts the known cells themselves (measured figures: README, "Inpainting
   samplers");
3. after decoding, the observed texels can be pasted back (``paste_observed``), since the
   autoencoder does not reproduce them exactly.

Maps are (B, 10, H, W) in [-1, 1] in the model's channel order; groups ("texture",
"diffuse_albedo", "specular_albedo", "normals") are named by the model's ``map_channels`` and
``latent_channels``. Observed groups come as ``{group: known_mask (B|1, 1, H, W)}``: the texture
only by default, or also e.g. normals known everywhere from a 3DMM fit.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import torch
import torch.nn.functional as F

from relightify.inpaint.constraint import Constraint

__all__ = [
    "LatentCodec",
    "downsample_known_mask",
    "encode_partial",
    "fill_holes",
    "paste_observed",
]


class LatentCodec(Protocol):
    """The part of ``relightify.model.LatentModel`` these helpers use."""

    res: int
    latent_shape: tuple[int, int, int]
    map_channels: dict[str, tuple[int, int]]
    latent_channels: dict[str, tuple[int, int]]

    def encode(self, maps: torch.Tensor) -> torch.Tensor: ...


def downsample_known_mask(known_mask: torch.Tensor, factor: int) -> torch.Tensor:
    """known_mask (B, 1, H, W) bool or {0, 1} -> (B, 1, H/f, W/f) float {0, 1}: a cell is 1 only
    when all f x f texels under it are known (a min-pool), so that no latent cell that mixes
    known and unknown texels is held fixed."""
    if known_mask.ndim != 4 or known_mask.shape[1] != 1:
        raise ValueError(f"known_mask must be (B, 1, H, W), got {tuple(known_mask.shape)}")
    h, w = known_mask.shape[-2:]
    if factor < 1 or h % factor or w % factor:
        raise ValueError(f"known_mask {h}x{w} is not divisible by the latent factor {factor}")
    known = (known_mask > 0.5).float()
    return -F.max_pool2d(-known, factor)


def fill_holes(image: torch.Tensor, known_mask: torch.Tensor) -> torch.Tensor:
    """image (B, C, H, W), known_mask (B|1, 1, H, W) -> (B, C, H, W): the known texels as they
    are, each hole filled smoothly from the known texels around it by pull-push (Gortler et
    al. 1996, "The Lumigraph", Sec. 3.4): coverage-weighted averages are pulled down a 2x
    pyramid, then pushed back up, each level filling what its own texels do not cover."""
    weight = (known_mask > 0.5).to(image.dtype).expand(image.shape[0], 1, *image.shape[-2:])
    pyramid = [(image * weight, weight)]
    while min(pyramid[-1][1].shape[-2:]) > 1:
        c, w = pyramid[-1]
        pyramid.append((F.avg_pool2d(c, 2, ceil_mode=True), F.avg_pool2d(w, 2, ceil_mode=True)))
    c, w = pyramid[-1]
    filled = c / w.clamp_min(1e-12)  # all-holes: zeros
    for c, w in reversed(pyramid[:-1]):
        coarse = F.interpolate(filled, size=c.shape[-2:], mode="bilinear", align_corners=False)
        # c is coverage times the covered mean; the uncovered fraction comes from the coarser level.
        filled = c + (1.0 - w) * coarse
    return torch.where(weight > 0, image, filled)


def _check_groups(model: LatentCodec, observed: Mapping[str, torch.Tensor], maps: torch.Tensor):
    if not observed:
        raise ValueError("observed must name at least one map (e.g. {'texture': known_mask})")
    for name, m in observed.items():
        if name not in model.map_channels:
            raise ValueError(
                f"unknown map {name!r}; expected one of {', '.join(model.map_channels)}"
            )
        _check_mask(m, maps, f"known mask of {name}")


def _check_mask(mask: torch.Tensor, maps: torch.Tensor, what: str) -> None:
    if mask.ndim != 4 or mask.shape[1] != 1 or mask.shape[-2:] != maps.shape[-2:]:
        raise ValueError(
            f"{what} is {tuple(mask.shape)}; expected (B|1, 1, {maps.shape[-2]},"
            f" {maps.shape[-1]}) like the maps"
        )


def encode_partial(
    model: LatentCodec,
    maps: torch.Tensor,
    observed: Mapping[str, torch.Tensor],
    layout_mask: torch.Tensor | None = None,
) -> Constraint:
    """maps (B, 10, H, W) in [-1, 1], observed {group: known_mask (B|1, 1, H, W)} -> the latent
    constraint: hole-filled observed maps encoded, known where the latent cell is fully known
    (and only in the observed groups' latent channels). Unobserved maps are ignored (each
    latent group comes from its own autoencoder, so their contents do not matter).

    layout_mask (B|1, 1, H, W): the UV layout's face region (``FaceModel.face_mask_texture``,
    the dataset's ``face_mask``); holes are filled only inside it and the maps are kept as
    given outside (see the module notes: pass it whenever the layout has a background). None:
    the whole map is the layout."""
    if maps.ndim != 4 or maps.shape[1] != 10 or maps.shape[-1] != model.res:
        raise ValueError(f"maps must be (B, 10, {model.res}, {model.res}), got {tuple(maps.shape)}")
    _check_groups(model, observed, maps)
    if layout_mask is not None:
        _check_mask(layout_mask, maps, "layout_mask")
        inside = (layout_mask > 0.5).expand(maps.shape[0], 1, *maps.shape[-2:])
    factor = model.res // model.latent_shape[-1]
    prepared = torch.zeros_like(maps)
    latent_mask = torch.zeros(maps.shape[0], *model.latent_shape, dtype=maps.dtype)
    for name, m in observed.items():
        a, b = model.map_channels[name]
        filled = fill_holes(maps[:, a:b], m)
        prepared[:, a:b] = (
            filled if layout_mask is None else torch.where(inside, filled, maps[:, a:b])
        )
        la, lb = model.latent_channels[name]
        latent_mask[:, la:lb] = downsample_known_mask(m.expand(maps.shape[0], -1, -1, -1), factor)
    if not latent_mask.any():
        raise ValueError(
            f"no latent cell is fully known: every {factor}x{factor} block of texels has an"
            " unknown texel; the known mask is too sparse or fragmented"
        )
    with torch.no_grad():
        z = model.encode(prepared)
    latent_mask = latent_mask.to(z)
    return Constraint(z * latent_mask, latent_mask)


def paste_observed(
    maps: torch.Tensor,
    partial: torch.Tensor,
    observed: Mapping[str, torch.Tensor],
    map_channels: Mapping[str, tuple[int, int]],
) -> torch.Tensor:
    """maps, partial (B, 10, H, W) -> maps with the observed texels of each observed group
    replaced by the input's (the decoder does not reproduce them exactly)."""
    out = maps.clone()
    for name, m in observed.items():
        a, b = map_channels[name]
        known = (m > 0.5).to(maps.dtype)
        out[:, a:b] = known * partial[:, a:b] + (1.0 - known) * maps[:, a:b]
    return out
