"""From a partial UV texture to a latent constraint, and back: the encode-side helpers.

Latent inpainting leaks at the mask border unless three things are done:

1. the known mask goes from UV to latent resolution *conservatively*: a latent cell counts as
   known only when every texel it covers is known (``downsample_known_mask``);
2. the partial map is hole-filled before encoding (``fill_holes``): zeros in the holes would
   bleed into the latents of border cells through the encoder's receptive field. Holes are
   the unknown texels *of the UV layout's face region* (``layout_mask``): outside it the map
   is kept as given, which is what the autoencoder saw in training (the texture is black
   there). Filling the background too makes the encoder's input unlike any training map, and
   that corrupts the known cells themselves (measured figures: docs/samplers.md);
3. after decoding, the observed texels can be pasted back (``paste_observed``), since the
   autoencoder does not reproduce them exactly; ``seamless_paste`` does it without the colour
   step that a plain paste leaves at the mask edge (the completion's gradients are kept in the
   holes, its level is taken from the observed texels around them).

Maps are (B, 10, H, W) in [-1, 1] in the model's channel order; groups ("texture",
"diffuse_albedo", "specular_albedo", "normals") are named by the model's ``map_channels`` and
``latent_channels``. Observed groups come as ``{group: known_mask (B|1, 1, H, W)}``: the texture
only by default, or also e.g. normals known everywhere from a 3DMM fit.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import numpy as np
import torch
import torch.nn.functional as F

from relightify.inpaint.constraint import Constraint

__all__ = [
    "LatentCodec",
    "downsample_known_mask",
    "encode_partial",
    "fill_holes",
    "paste_observed",
    "seamless_paste",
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


def _hole_system(hole: np.ndarray, region: np.ndarray, tie: float):
    """The 5-point Poisson system of Perez, Gangnet and Blake (2003, "Poisson image editing",
    Eq. 7) on the holes: for each hole texel p and each neighbour q in the region, the equation
    X_p - X_q = v_pq; neighbours outside the region are left out (a Neumann border). Returns the
    factorised matrix (with ``tie`` on the diagonal: X_p is pulled weakly towards the guide, so
    that a hole with no observed neighbour keeps the guide), the hole indices, and per direction
    (dy, dx) the neighbour masks (hole neighbour, observed neighbour)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl

    h, w = hole.shape
    index = np.full(hole.shape, -1, dtype=np.int64)
    index[hole] = np.arange(int(hole.sum()))
    rows, cols, diag = [], [], np.full(int(hole.sum()), tie)
    links = []
    ys, xs = np.nonzero(hole)
    for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        qy, qx = ys + dy, xs + dx
        inside = (qy >= 0) & (qy < h) & (qx >= 0) & (qx < w)
        qy, qx = np.clip(qy, 0, h - 1), np.clip(qx, 0, w - 1)
        in_region = inside & region[qy, qx]
        to_hole = in_region & hole[qy, qx]
        to_known = in_region & ~hole[qy, qx]
        diag += in_region
        rows.append(np.nonzero(to_hole)[0])
        cols.append(index[qy[to_hole], qx[to_hole]])
        links.append((qy, qx, to_hole, to_known))
    n = len(diag)
    off = sp.csr_matrix(
        (-np.ones(sum(len(r) for r in rows)), (np.concatenate(rows), np.concatenate(cols))),
        shape=(n, n),
    )
    matrix = (sp.diags(diag) + off).tocsc()
    return spl.splu(matrix), (ys, xs), links


def seamless_paste(
    maps: torch.Tensor,
    partial: torch.Tensor,
    observed: Mapping[str, torch.Tensor],
    map_channels: Mapping[str, tuple[int, int]],
    layout_mask: torch.Tensor | None = None,
    tie: float = 1e-7,
) -> torch.Tensor:
    """maps (decoded completions), partial (B, 10, H, W) -> maps with each observed group's
    observed texels replaced by the input's and its hole texels (unobserved, inside the layout)
    re-solved as a Poisson equation (Perez et al. 2003, seamless cloning with the completion as
    the source): the completion's own differences between neighbouring texels are kept (across
    the mask edge too, where the completion's value at the observed texel is the decoder's
    reconstruction of it), the observed texels are the boundary values, and outside the layout
    nothing changes. A plain paste
    (``paste_observed``) leaves the decoder's colour offset as a step at the mask edge; here the
    offset is spread smoothly over the holes instead (a harmonic correction field).

    layout_mask (B|1, 1, H, W): the region the equation lives in (None: the whole map); tie:
    the weak pull of each hole texel towards the completion (a hole region with no observed
    neighbour keeps the completion)."""
    out = paste_observed(maps, partial, observed, map_channels)
    b, _, h, w = maps.shape
    region = (
        np.ones((b, h, w), bool)
        if layout_mask is None
        else (layout_mask > 0.5).expand(b, 1, h, w)[:, 0].cpu().numpy()
    )
    guide_all = maps.detach().cpu().double().numpy()
    result = out.detach().cpu().double().numpy()
    cache: dict[bytes, tuple] = {}
    for name, m in observed.items():
        a, c = map_channels[name]
        known = (m > 0.5).expand(b, 1, h, w)[:, 0].cpu().numpy()
        for i in range(b):
            hole = region[i] & ~known[i]
            if not hole.any() or not known[i].any():
                continue
            key = hole.tobytes() + region[i].tobytes()
            if key not in cache:
                cache[key] = _hole_system(hole, region[i], tie)
            solver, (ys, xs), links = cache[key]
            guide = guide_all[i, a:c].transpose(1, 2, 0)  # (H, W, C)
            fixed = result[i, a:c].transpose(1, 2, 0)
            g_p = guide[ys, xs]
            rhs = tie * g_p
            for qy, qx, to_hole, to_known in links:
                # X_p - X_q = v_pq, v_pq = the completion's own difference on every edge
                # (X_q fixed to the input's texel where q is observed).
                rhs += (to_hole | to_known)[:, None] * (g_p - guide[qy, qx])
                rhs += to_known[:, None] * fixed[qy, qx]
            view = result[i, a:c]  # (C, H, W), a view into result
            view[:, ys, xs] = solver.solve(rhs).T
    return torch.from_numpy(result).to(out)
