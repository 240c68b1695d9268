"""PSNR and SSIM of one map over a region, as the evaluation reports them.

Maps are (H, W, C) in model space [0, 1] (``uvmaps.conventions``: T and Ad sRGB-encoded, As
linear, N as (n + 1) / 2), data range 1. PSNR is ``10 log10(1 / MSE)`` with the MSE over the
region's texels and channels. SSIM is Wang et al. (2004) with an 11 x 11 Gaussian window of
sigma 1.5 (``relightify.image_metrics.ssim_map``, computed on the whole map with reflected
borders), averaged over the region's texels. Each sample is scored alone; tables average the
per-sample figures (never pooled over a batch).
"""

from __future__ import annotations

import numpy as np
import torch

from relightify.image_metrics import masked_mean, psnr, ssim_map

__all__ = ["psnr_region", "ssim_region"]


def _t(x: np.ndarray) -> torch.Tensor:
    x = np.asarray(x, np.float64)
    if x.ndim == 2:
        x = x[..., None]
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None]


def _region(region: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.asarray(region, np.float64))[None, None]


def psnr_region(x: np.ndarray, y: np.ndarray, region: np.ndarray) -> float:
    """PSNR (dB) of x against y, both (H, W[, C]) in [0, 1], over region (H, W) bool;
    NaN when the region is empty."""
    if not np.any(region):
        return float("nan")
    return float(psnr(_t(x), _t(y), _region(region))[0])


def ssim_region(x: np.ndarray, y: np.ndarray, region: np.ndarray) -> float:
    """Mean SSIM of x against y (H, W[, C]) in [0, 1] over region (H, W) bool; NaN when empty."""
    if not np.any(region):
        return float("nan")
    return float(masked_mean(ssim_map(_t(x), _t(y)), _region(region))[0])
