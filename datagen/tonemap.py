"""From rendered radiance to what a camera records (the space the model sees ``T`` in).

DESIGN: ``T`` is "exposure-normalised linear radiance, sRGB encoded, clipped to [0, 1]: the
same space as a texture unwrapped from a photo". The exposure is set per sample, like a
camera's auto-exposure: the 95th percentile of the face region's luminance maps to
``AUTO_EXPOSURE_TARGET`` (so highlights may clip, as in photos, but skin does not).
"""

from __future__ import annotations

import numpy as np

from envmaps.image_io import linear_to_srgb
from envmaps.latlong import LUMINANCE_WEIGHTS

__all__ = ["AUTO_EXPOSURE_TARGET", "auto_exposure", "camera_encode"]

AUTO_EXPOSURE_TARGET = 0.8
PERCENTILE = 95.0


def auto_exposure(radiance: np.ndarray, face_mask: np.ndarray) -> float:
    """Scale that maps the face's 95th-percentile luminance to AUTO_EXPOSURE_TARGET.

    radiance: (H, W, 3) linear; face_mask: (H, W) bool. Returns 1.0 for an empty or black face.
    """
    lum = np.asarray(radiance, np.float64)[face_mask] @ LUMINANCE_WEIGHTS
    if lum.size == 0:
        return 1.0
    level = float(np.percentile(lum, PERCENTILE))
    return AUTO_EXPOSURE_TARGET / level if level > 0 else 1.0


def camera_encode(radiance: np.ndarray, face_mask: np.ndarray, scale: float | None = None):
    """(H, W, 3) linear radiance -> sRGB-encoded values in [0, 1], and the scale used."""
    scale = auto_exposure(radiance, face_mask) if scale is None else scale
    return linear_to_srgb(np.asarray(radiance) * scale), scale
