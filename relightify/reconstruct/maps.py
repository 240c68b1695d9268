"""The maps of one face: the completion of its partial texture at the model's resolution (K
draws, their per-texel mean and standard deviation) and the maps exported at ``--tex-res``."""

from __future__ import annotations

import numpy as np

from relightify.reconstruct.albedo import (
    DETAIL_CLIP,
    DETAIL_SIGMA,
    albedo_detail,
    sh_shading,
    world_normals,
)
from relightify.reconstruct.texels import BLEND_BAND, blend_texture, extend_outside, upsample
from uvmaps.conventions import (
    MAP_CHANNELS,
    decode_normals,
    encode_normals,
    linear_to_srgb,
    srgb_to_linear,
    to_network,
)

__all__ = ["complete_maps", "export_maps", "posterior_stats"]


def complete_maps(model, partial: np.ndarray, known: np.ndarray, layout: np.ndarray, cfg):
    """(res, res, 3) partial texture in [0, 1], its mask and the layout's face region ->
    (K, res, res, 10) completions in model space [0, 1] (the observed texels pasted back)."""
    import torch

    from relightify.complete import complete, default_params

    res = model.res
    maps = torch.zeros(1, 10, res, res)
    a, b = MAP_CHANNELS["texture"]
    maps[:, a:b] = to_network(torch.from_numpy(partial).permute(2, 0, 1))[None]
    mask = torch.from_numpy(known.astype(np.float32))[None, None]
    lay = torch.from_numpy(layout.astype(np.float32))[None, None]
    result = complete(model, maps, {"texture": mask}, layout_mask=lay, algorithm=cfg.algorithm,
                      params=default_params(cfg.algorithm), samples=cfg.samples,
                      seed=cfg.seed)  # fmt: skip
    return result.unit_maps().permute(0, 2, 3, 1).cpu().numpy().astype(np.float32)


def posterior_stats(unit_maps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, H, W, 10) completions in [0, 1] -> per-texel mean and standard deviation (the
    normals' mean renormalised after decoding)."""
    mean = unit_maps.mean(0)
    std = unit_maps.std(0)
    a, b = MAP_CHANNELS["normals"]
    n = decode_normals(mean[..., a:b])
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-6)
    mean[..., a:b] = encode_normals(n)
    return mean.astype(np.float32), std.astype(np.float32)


def export_maps(
    mean, partial_hi, known_hi, region_hi, tex_res: int, res: int,
    detail_sigma: float | None = DETAIL_SIGMA, detail_clip: float = DETAIL_CLIP,
    raster=None,
) -> dict:  # fmt: skip
    """The maps written out, each (tex_res, tex_res, C) in model space [0, 1]: the texture
    blended from the photo and the completion (``texels.blend_texture``), the reflectance
    upsampled (the normals renormalised; with ``detail_sigma`` (in model texels; None: off),
    the diffuse albedo times ``albedo.albedo_detail`` where observed, the photo first divided
    by ``albedo.sh_shading`` on the completed normals when ``raster``, the fitted mesh's
    :class:`~datagen.uv_raster.UVRaster` at ``tex_res`` in the maps' layout, is given); texels
    outside the face region take the nearest inside one."""
    out = {}
    f = tex_res // res
    texture = None
    a, b = MAP_CHANNELS["normals"]
    normals = decode_normals(upsample(mean[..., a:b], tex_res))  # unit: the export and the SH
    normals = normals / np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-6)
    for name, (a, b) in MAP_CHANNELS.items():
        up = encode_normals(normals) if name == "normals" else upsample(mean[..., a:b], tex_res)
        if name == "texture":
            up = texture = blend_texture(partial_hi, known_hi, up, BLEND_BAND * f)
        if name == "diffuse_albedo" and detail_sigma and f > 1:
            shading = None
            if raster is not None:
                shading = sh_shading(texture, up, world_normals(normals, raster), known_hi)
            gain = albedo_detail(texture, up, known_hi, detail_sigma * f, BLEND_BAND * f,
                                 detail_clip, shading)  # fmt: skip
            up = linear_to_srgb(np.clip(srgb_to_linear(np.clip(up, 0, 1)) * gain, 0.0, 1.0))
        out[name] = extend_outside(np.clip(up, 0.0, 1.0).astype(np.float32), region_hi)
    return out
