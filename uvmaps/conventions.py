"""The maps of a sample and how each is encoded: the one definition every layer uses.

A sample is the quadruple ``x = [T, Ad, As, N]`` (DESIGN.md, "Conventions"):

    name              symbol  stored (EXR, linear)                          model space [0, 1]
    texture           T       linear radiance under the exposure-scaled map  camera_encode (sRGB)
    diffuse_albedo    Ad      linear sRGB reflectance in [0, 1]              sRGB-encoded
    specular_albedo   As      one channel of linear reflectance in [0, 1]    as is
    normals           N       tangent-space unit vectors, OpenGL (+Y green)  (n + 1) / 2

"Model space" is what the packed arrays hold, what PNGs for engines and metrics hold, and
what the metrics compare: every map in [0, 1]. The networks see it as ``2 x - 1`` in
[-1, 1] (``to_network`` / ``from_network``). The channels of the quadruple in model space
are ``MAP_CHANNELS`` (10 in all: 3 + 3 + 1 + 3).

``T`` as a camera records it: radiance under a map normalised to mean radiance 1 (then its
random exposure factor), times the fixed ``CAMERA_GAIN``, sRGB-encoded and clipped to [0, 1].
A per-image auto-exposure would erase the skin's absolute albedo from ``T`` (a dark and a
light face would record alike), so the gain is fixed. This is also the space of a texture
unwrapped from a photo.

Every function here works on numpy arrays; the affine ones (``encode_normals``,
``to_network``, ...) work on torch tensors too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "CAMERA_GAIN",
    "FACE_MASK_CHANNEL",
    "LUMINANCE_WEIGHTS",
    "MAPS",
    "MAP_CHANNELS",
    "MAP_NAMES",
    "NUM_CHANNELS",
    "PACKED_CHANNELS",
    "MapSpec",
    "camera_encode",
    "channel_mismatches",
    "decode_normals",
    "encode_normals",
    "from_network",
    "linear_to_srgb",
    "luminance",
    "manifest_channels",
    "model_space",
    "split_maps",
    "srgb_to_linear",
    "to_network",
]

CAMERA_GAIN = 1.0
LUMINANCE_WEIGHTS = np.array([0.2126, 0.7152, 0.0722], dtype=np.float64)
"""Relative luminance Y of linear Rec. 709 / sRGB primaries (ITU-R BT.709)."""


@dataclass(frozen=True)
class MapSpec:
    """One map of the quadruple: its file in a sample folder, its EXR channels, what the
    stored (linear) values are, their range, and its channel names in model space."""

    name: str
    symbol: str
    file: str
    exr_channels: tuple[str, ...]
    colour_space: str
    value_range: tuple[float, float | None]
    packed_channels: tuple[str, ...]

    @property
    def width(self) -> int:
        return len(self.packed_channels)

    def manifest_entry(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "file": self.file,
            "channels": list(self.exr_channels),
            "colour_space": self.colour_space,
            "range": list(self.value_range),
        }


MAPS: dict[str, MapSpec] = {
    m.name: m
    for m in (
        MapSpec("texture", "T", "texture.exr", ("R", "G", "B"),
                "linear radiance, Rec. 709 primaries, under the exposure-scaled map",
                (0.0, None), ("T_srgb_r", "T_srgb_g", "T_srgb_b")),
        MapSpec("diffuse_albedo", "Ad", "diffuse_albedo.exr", ("R", "G", "B"),
                "linear sRGB reflectance", (0.0, 1.0), ("Ad_srgb_r", "Ad_srgb_g", "Ad_srgb_b")),
        MapSpec("specular_albedo", "As", "specular_albedo.exr", ("Y",), "linear reflectance",
                (0.0, 1.0), ("As",)),
        MapSpec("normals", "N", "normals.exr", ("R", "G", "B"),
                "tangent-space unit vectors (x, y, z), OpenGL (+Y up the texture)",
                (-1.0, 1.0), ("N_x01", "N_y01", "N_z01")),
    )
}  # fmt: skip
MAP_NAMES: tuple[str, ...] = tuple(MAPS)


def _slices() -> dict[str, tuple[int, int]]:
    out, start = {}, 0
    for name, spec in MAPS.items():
        out[name] = (start, start + spec.width)
        start += spec.width
    return out


MAP_CHANNELS: dict[str, tuple[int, int]] = _slices()
"""Channel slice ``(a, b)`` of each map in the quadruple (model space and network space)."""
NUM_CHANNELS = sum(spec.width for spec in MAPS.values())
PACKED_CHANNELS: list[str] = [c for spec in MAPS.values() for c in spec.packed_channels]
FACE_MASK_CHANNEL: dict[str, Any] = {
    "name": "face_mask",
    "file": "face_mask.png",
    "channels": ["Y"],
    "colour_space": "8-bit, 255 on the face region",
    "range": [0, 1],
}


def manifest_channels() -> list[dict[str, Any]]:
    """The manifest's ``channels`` list: every map's file, channels, colour space and range."""
    return [spec.manifest_entry() for spec in MAPS.values()] + [dict(FACE_MASK_CHANNEL)]


def channel_mismatches(manifest: dict[str, Any]) -> list[str]:
    """What a dataset manifest says about its maps that differs from these conventions: one
    line per difference (empty when it agrees). Checks ``packed.channels`` (names, which say
    each channel's encoding) and each map's colour space and range in ``channels``."""
    problems = []
    packed = manifest.get("packed", {}).get("channels")
    if packed != PACKED_CHANNELS:
        if not isinstance(packed, list):
            problems.append(f"packed.channels is {packed!r}; expected {PACKED_CHANNELS}")
        else:
            for i in range(max(len(packed), len(PACKED_CHANNELS))):
                have = packed[i] if i < len(packed) else None
                want = PACKED_CHANNELS[i] if i < len(PACKED_CHANNELS) else None
                if have != want:
                    problems.append(f"packed channel {i} is {have!r}, expected {want!r}")
    stored = {c.get("name"): c for c in manifest.get("channels", []) if isinstance(c, dict)}
    for name, spec in MAPS.items():
        entry = stored.get(name)
        if entry is None:
            problems.append(f"channels has no entry for {name}")
            continue
        want = spec.manifest_entry()
        for key in ("colour_space", "range", "channels"):
            if entry.get(key) != want[key]:
                problems.append(f"{name}.{key} is {entry.get(key)!r}, expected {want[key]!r}")
    return problems


# ----------------------------------------------------------------------------- encodings


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB decoding of values in [0, 1]."""
    x = np.asarray(x, dtype=np.float32)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB encoding; input clipped to [0, 1]."""
    x = np.clip(np.asarray(x, dtype=np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055).astype(np.float32)


def camera_encode(radiance: np.ndarray, gain: float = CAMERA_GAIN) -> np.ndarray:
    """(H, W, 3) linear radiance (under an exposure-normalised map) -> T: sRGB in [0, 1]."""
    return linear_to_srgb(np.asarray(radiance) * gain)


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 relative luminance of (..., 3) linear RGB: (...) float64 array."""
    return np.asarray(rgb, dtype=np.float64) @ LUMINANCE_WEIGHTS


def encode_normals(normals):
    """Tangent-space unit normals in [-1, 1] -> (n + 1) / 2 in [0, 1] (not clipped)."""
    return (normals + 1.0) * 0.5


def decode_normals(encoded):
    """(n + 1) / 2 in [0, 1] -> n in [-1, 1] (not renormalised)."""
    return encoded * 2.0 - 1.0


def to_network(x):
    """Model space [0, 1] -> the networks' [-1, 1]."""
    return x * 2.0 - 1.0


def from_network(x):
    """The networks' [-1, 1] -> model space [0, 1] (not clipped)."""
    return (x + 1.0) * 0.5


def model_space(
    texture: np.ndarray,
    diffuse_albedo: np.ndarray,
    specular_albedo: np.ndarray,
    normals: np.ndarray,
    gain: float = CAMERA_GAIN,
) -> np.ndarray:
    """The stored (linear) maps, each (H, W, C), -> the quadruple (H, W, 10) float32 in
    [0, 1]: T camera-encoded, Ad sRGB-encoded, As clipped, N as (n + 1) / 2 clipped."""
    t_srgb = camera_encode(texture, gain)
    ad = linear_to_srgb(diffuse_albedo)
    spec = np.clip(specular_albedo, 0.0, 1.0)
    n = np.clip(encode_normals(normals), 0.0, 1.0)
    return np.concatenate([t_srgb, ad, spec, n], -1)


def split_maps(x, axis: int = -1) -> dict[str, Any]:
    """A quadruple (numpy or torch, channels along ``axis``) -> {map name: its channels}."""
    index: list[Any] = [slice(None)] * x.ndim
    out = {}
    for name, (a, b) in MAP_CHANNELS.items():
        index[axis] = slice(a, b)
        out[name] = x[tuple(index)]
    return out
