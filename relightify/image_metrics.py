"""PSNR and SSIM in torch: the structural term of the autoencoder loss and the validation
metrics share this one SSIM.

SSIM follows Wang et al. 2004 ("Image quality assessment: from error visibility to structural
similarity", Eq. 13) with their constants: an 11 x 11 Gaussian window of sigma 1.5 (truncated
at 3.5 sigma, as scikit-image's ``gaussian_weights=True``), K1 = 0.01, K2 = 0.03, population
(co)variances, computed per channel and averaged over channels. Borders are reflect-padded so
that the SSIM map has the image's size; a face-region mean then weighs every texel once.
Images are in [0, 1] (``data_range`` 1).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["masked_mean", "psnr", "ssim_map"]

_SIGMA, _TRUNCATE, _K1, _K2 = 1.5, 3.5, 0.01, 0.03


def _window(sigma: float, dtype, device) -> torch.Tensor:
    radius = int(_TRUNCATE * sigma + 0.5)
    x = torch.arange(-radius, radius + 1, dtype=dtype, device=device)
    g = torch.exp(-0.5 * (x / sigma) ** 2)
    return g / g.sum()


def _blur(x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """Separable Gaussian blur of (B, C, H, W), reflect-padded, same size out."""
    c, r = x.shape[1], (len(g) - 1) // 2
    x = F.pad(x, (r, r, r, r), mode="reflect")
    x = F.conv2d(x, g.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    return F.conv2d(x, g.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)


def ssim_map(x: torch.Tensor, y: torch.Tensor, data_range: float = 1.0) -> torch.Tensor:
    """SSIM per texel: x, y (B, C, H, W) in [0, data_range], H and W > 5 -> (B, 1, H, W),
    averaged over channels. Differentiable."""
    g = _window(_SIGMA, x.dtype, x.device)
    c1, c2 = (_K1 * data_range) ** 2, (_K2 * data_range) ** 2
    mu_x, mu_y = _blur(x, g), _blur(y, g)
    var_x = _blur(x * x, g) - mu_x**2
    var_y = _blur(y * y, g) - mu_y**2
    cov = _blur(x * y, g) - mu_x * mu_y
    s = ((2 * mu_x * mu_y + c1) * (2 * cov + c2)) / (
        (mu_x**2 + mu_y**2 + c1) * (var_x + var_y + c2)
    )
    return s.mean(1, keepdim=True)


def masked_mean(values: torch.Tensor, face_mask: torch.Tensor) -> torch.Tensor:
    """Per-sample mean of values (B, C, H, W) over the texels where face_mask (B, 1, H, W) is
    1, and over channels -> (B,)."""
    w = face_mask.expand_as(values)
    return (values * w).flatten(1).sum(1) / w.flatten(1).sum(1).clamp_min(1.0)


def psnr(x: torch.Tensor, y: torch.Tensor, face_mask: torch.Tensor) -> torch.Tensor:
    """PSNR in dB per sample over the face region: x, y (B, C, H, W) in [0, 1] -> (B,)."""
    mse = masked_mean((x - y) ** 2, face_mask)
    return 10.0 * torch.log10(1.0 / mse.clamp_min(1e-12))
