"""PSNR and SSIM of one map over a region, as the evaluation reports them.

Maps are (H, W, C) in model space [0, 1] (``uvmaps.conventions``: T and Ad sRGB-encoded, As
linear, N as (n + 1) / 2), data range 1. PSNR is ``10 log10(1 / MSE)`` with the MSE over the
region's texels and channels. SSIM is Wang et al. (2004) with an 11 x 11 Gaussian window of
sigma 1.5 (``relightify.image_metrics.ssim_map``, computed on the whole map with reflected
borders), averaged over the region's texels. Each sample is scored alone; tables average the
per-sample figures (never pooled over a batch).

``psnr_gain_invariant`` scores an sRGB-encoded colour map up to a gain: the prediction's linear
values are first multiplied by the least-squares gain onto the truth's over the region (one
scalar, or one per channel), then re-encoded and scored with ``psnr_region``. A photo fixes the
diffuse albedo only up to such a gain: radiance is albedo times irradiance times the camera's
exposure, so halving the albedo and doubling the exposure gives the same photo (one scalar),
and a light of another colour is a gain per channel. Intrinsic-image benchmarks score albedo
up to scale for this reason (Grosse, Johnson, Adelson and Freeman 2009, "Ground truth dataset
and baseline evaluations for intrinsic image algorithms", their scale-invariant LMSE).
"""

from __future__ import annotations

import numpy as np
import torch

from relightify.image_metrics import masked_mean, psnr, ssim_map
from uvmaps.conventions import linear_to_srgb, srgb_to_linear

__all__ = ["psnr_gain_invariant", "psnr_region", "ssim_region"]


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


def psnr_gain_invariant(x: np.ndarray, y: np.ndarray, region: np.ndarray,
                        per_channel: bool = False) -> float:  # fmt: skip
    """PSNR (dB) of the sRGB-encoded map x (H, W, C) against y up to a linear gain (one scalar,
    or one per channel with ``per_channel``): x's linear values times the least-squares gain
    onto y's over region (H, W) bool, re-encoded, then ``psnr_region``; NaN when empty."""
    if not np.any(region):
        return float("nan")
    lx, ly = srgb_to_linear(x).astype(np.float64), srgb_to_linear(y).astype(np.float64)
    px, py = lx[region], ly[region]  # (n, C)
    axis = 0 if per_channel else None
    den = np.sum(px * px, axis=axis)
    gain = np.where(den > 0, np.sum(px * py, axis=axis) / np.maximum(den, 1e-30), 1.0)
    return psnr_region(linear_to_srgb(lx * gain), y, region)
