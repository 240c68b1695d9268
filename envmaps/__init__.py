"""HDR lat-long environment maps: I/O and validation, the lat-long convention, the shipped set.

Above the bottom floor (it imports numpy, :mod:`uvmaps` and, for the ``sunsky`` bake in
:mod:`envmaps.sunsky`, :mod:`mitsuba_backend`). Maps are float32 (H, W = 2H, 3) linear-sRGB
radiance, row 0 up, the centre column in front of the face (+Z); see :mod:`envmaps.latlong`.
"""

from pathlib import Path

from envmaps import io, latlong
from envmaps.io import *  # noqa: F403 (the package's names are io's and latlong's __all__)
from envmaps.latlong import *  # noqa: F403
from uvmaps.conventions import luminance

DEFAULT_FOLDER = Path(__file__).resolve().parent
"""The folder of the shipped maps (and where user HDRIs may be dropped)."""

FAMILIES = (("sunsky", "sun and sky"), ("overcast", "overcast"), ("studio", "studio"),
            ("interior", "interior"))  # fmt: skip
"""(file-name prefix, family) of the shipped maps (``envmaps.generate``'s four kinds)."""


def envmap_family(name: str) -> str:
    """The lighting family of a map from its file name: one of FAMILIES' names, else "other"."""
    stem = Path(name).stem
    for prefix, family in FAMILIES:
        if stem.startswith(prefix):
            return family
    return "other"


__all__ = [
    "DEFAULT_FOLDER",
    "FAMILIES",
    "envmap_family",
    "luminance",
    *io.__all__,
    *latlong.__all__,
]
