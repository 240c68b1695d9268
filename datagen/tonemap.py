"""From rendered radiance to what a camera records (the space the model sees ``T`` in).

DESIGN: ``T`` is "exposure-normalised linear radiance, sRGB encoded, clipped to [0, 1]: the
same space as a texture unwrapped from a photo". The exposure normalisation is that of the
lighting: every environment map is scaled to mean radiance 1 over the sphere before its random
exposure factor (``--exposure-ev``, +-1 stop by default) is applied, so a white Lambertian
surface under uniform light of the normalised map records exactly 1.0. The camera then applies
a fixed gain, ``CAMERA_GAIN``, and the sRGB curve. A per-image auto-exposure (e.g. of the face's
brightest texels) would instead erase the skin's absolute albedo from ``T``: a dark and a light
face would record alike.
"""

from __future__ import annotations

import numpy as np

from envmaps.image_io import linear_to_srgb

__all__ = ["CAMERA_GAIN", "camera_encode"]

CAMERA_GAIN = 1.0


def camera_encode(radiance: np.ndarray, gain: float = CAMERA_GAIN) -> np.ndarray:
    """(H, W, 3) linear radiance (under an exposure-normalised map) -> sRGB in [0, 1]."""
    return linear_to_srgb(np.asarray(radiance) * gain)
