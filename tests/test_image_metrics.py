"""SSIM against scikit-image's reference implementation, PSNR against its closed form."""

from __future__ import annotations

import numpy as np
import torch
from skimage.metrics import structural_similarity

from relightify.image_metrics import masked_mean, psnr, ssim_map


def _pair(seed: int = 0, shape=(3, 40, 48)):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, shape)
    y = np.clip(x + rng.normal(0, 0.1, shape), 0, 1)
    return x, y


def test_ssim_matches_scikit_image_away_from_the_borders():
    x, y = _pair()
    _, ref = structural_similarity(x, y, data_range=1.0, channel_axis=0, gaussian_weights=True,
                                   sigma=1.5, use_sample_covariance=False, full=True)  # fmt: skip
    ours = ssim_map(torch.from_numpy(x)[None], torch.from_numpy(y)[None])[0, 0].numpy()
    r = 5  # the window radius: scikit-image pads borders differently, and crops them itself
    np.testing.assert_allclose(ours[r:-r, r:-r], ref.mean(0)[r:-r, r:-r], atol=1e-6)


def test_ssim_of_an_image_with_itself_is_one():
    x, _ = _pair(1)
    s = ssim_map(torch.from_numpy(x)[None], torch.from_numpy(x)[None])
    torch.testing.assert_close(s, torch.ones_like(s), atol=1e-9, rtol=0)


def test_psnr_and_masked_mean_over_the_face_region():
    x = torch.zeros(2, 3, 8, 8, dtype=torch.float64)
    y = x.clone()
    face = torch.zeros(2, 1, 8, 8, dtype=torch.float64)
    face[:, :, 2:6, 2:6] = 1
    y[0, :, 2:6, 2:6] = 0.1  # error 0.1 on the face: MSE 0.01, PSNR 20 dB
    y[1, :, 2:6, 2:6] = 0.01  # MSE 1e-4: 40 dB
    y[:, :, 0, 0] = 1.0  # outside the face: ignored
    torch.testing.assert_close(psnr(y, x, face), torch.tensor([20.0, 40.0], dtype=torch.float64))
    torch.testing.assert_close(masked_mean(y, face), torch.tensor([0.1, 0.01], dtype=torch.float64))
