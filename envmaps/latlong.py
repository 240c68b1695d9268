"""The lat-long (equirectangular) convention, and the maths on maps that use it.

The convention is that of Mitsuba 3's ``envmap`` emitter, in the project's world frame (+Y up,
the face looks towards +Z):

- an (H, W) map covers the sphere; row 0 is the top (+Y), column u = 0 looks towards -Z,
  u = 0.25 towards +X, u = 0.5 towards +Z (in front of the face), u = 0.75 towards -X;
- texel (row, col) has its centre at theta = pi (row + 0.5) / H (polar angle from +Y) and
  phi = 2 pi (col + 0.5) / W, and direction d = (sin theta sin phi, cos theta, -sin theta cos phi);
- the inverse is u = atan2(d.x, -d.z) / (2 pi) (wrapped to [0, 1)), v = acos(d.y) / pi, as in
  Mitsuba's ``direction_to_uv``.

One difference remains: Mitsuba 3.9's ``envmap`` interpolates rows as samples at
theta = pi row / (H - 1) (the first and last rows on the poles), not at the texel centres above;
columns agree. :func:`to_mitsuba_rows` resamples a map for that plugin when the half-texel
difference matters (it does not for lighting at 128 rows or more: under 0.7 degrees).

Maps are float32 (H, W, 3) linear RGB radiance (linear sRGB / Rec. 709 primaries). Azimuths in
this package are measured about +Y from +Z (in front of the face) towards +X; elevation is
measured from the horizon: direction = (cos el sin az, sin el, cos el cos az).

All functions here are pure (no I/O) and take randomness only from a ``numpy.random.Generator``.
"""

from __future__ import annotations

import numpy as np

from uvmaps.conventions import luminance

__all__ = [
    "direction_from_angles",
    "direction_to_pixel",
    "direction_to_uv",
    "directions",
    "irradiance",
    "mean_radiance",
    "normalise_exposure",
    "rotate_envmap",
    "sample_exposure",
    "sample_rotation",
    "solid_angles",
    "splat_disc",
    "to_mitsuba_rows",
]


def _angles(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    if h <= 0 or w <= 0:
        raise ValueError(f"map size must be positive, got {h} x {w} (H x W)")
    theta = np.pi * (np.arange(h) + 0.5) / h
    phi = 2.0 * np.pi * (np.arange(w) + 0.5) / w
    return theta, phi


def directions(h: int, w: int) -> np.ndarray:
    """Unit directions of the texel centres, (H, W, 3) float64."""
    theta, phi = _angles(h, w)
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    sp, cp = np.sin(phi)[None, :], np.cos(phi)[None, :]
    return np.stack(np.broadcast_arrays(st * sp, ct * np.ones_like(sp), -st * cp), axis=-1).astype(
        np.float64
    )


def solid_angles(h: int, w: int) -> np.ndarray:
    """Exact solid angle of each texel, (H, W) float64, in steradians; the sum is 4 pi.

    A texel spans [theta0, theta1] x [phi0, phi1], so its solid angle is
    (phi1 - phi0) (cos theta0 - cos theta1).
    """
    _angles(h, w)
    edges = np.cos(np.pi * np.arange(h + 1) / h)
    band = (edges[:-1] - edges[1:]) * (2.0 * np.pi / w)
    return np.repeat(band[:, None], w, axis=1)


def direction_from_angles(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit (3,) direction for an elevation above the horizon and an azimuth from +Z to +X."""
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])


def direction_to_uv(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3) directions (need not be unit) to lat-long (u, v), each (...) in [0, 1)."""
    d = np.asarray(d, dtype=np.float64)
    norm = np.linalg.norm(d, axis=-1)
    if np.any(norm == 0):
        raise ValueError("direction_to_uv: zero-length direction")
    u = np.mod(np.arctan2(d[..., 0], -d[..., 2]) / (2.0 * np.pi), 1.0)
    v = np.arccos(np.clip(d[..., 1] / norm, -1.0, 1.0)) / np.pi
    return u, v


def direction_to_pixel(d: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer (row, col) of the texel containing each (..., 3) direction of an (H, W) map."""
    u, v = direction_to_uv(d)
    row = np.clip(np.floor(v * h).astype(np.int64), 0, h - 1)
    col = np.floor(u * w).astype(np.int64) % w
    return row, col


def rotate_envmap(envmap: np.ndarray, degrees: float) -> np.ndarray:
    """Rotate a map about +Y by ``degrees``: the map an ``envmap`` emitter would show with
    ``to_world = mi.ScalarTransform4f().rotate([0, 1, 0], degrees)``.

    A right-handed rotation by a about +Y takes azimuth phi to phi - a in this layout, so the
    rotated map at phi looks up the original at phi + a: a periodic shift of a / 360 * W columns
    with linear interpolation along u (exact for whole-texel shifts). (H, W, C) in, float32 out.
    """
    data = np.asarray(envmap, dtype=np.float32)
    w = data.shape[1]
    shift = np.mod(float(degrees) / 360.0 * w, w)
    whole = int(np.floor(shift))
    frac = shift - whole
    if frac < 1e-9 or frac > 1.0 - 1e-9:  # whole-texel shift: exact, no interpolation blur
        return np.roll(data, -round(shift) % w, axis=1)
    left = np.roll(data, -whole, axis=1)
    right = np.roll(data, -(whole + 1), axis=1)
    return ((1.0 - frac) * left + frac * right).astype(np.float32)


def irradiance(envmap: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Irradiance E(n) = sum over texels of L max(0, n . d) dOmega, by numerical quadrature.

    ``envmap`` (H, W, C) radiance; ``normal`` (3,) or (N, 3), normalised here. Returns (C,) or
    (N, C) float64, in radiance units times steradians (e.g. W m^-2 for W m^-2 sr^-1).
    """
    data = np.asarray(envmap, dtype=np.float64)
    h, w = data.shape[:2]
    n = np.asarray(normal, dtype=np.float64)
    single = n.ndim == 1
    n = np.atleast_2d(n)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    d = directions(h, w).reshape(-1, 3)
    weights = np.maximum(n @ d.T, 0.0) * solid_angles(h, w).reshape(1, -1)  # (N, H*W)
    result = weights @ data.reshape(h * w, -1)
    return result[0] if single else result


def mean_radiance(envmap: np.ndarray) -> float:
    """Solid-angle-weighted mean luminance over the sphere, (1 / 4 pi) integral of Y dOmega.

    Equivalently, the radiance of a white Lambertian sphere lit by the map, averaged over the
    sphere (its mean irradiance over all orientations is pi times this).
    """
    data = np.asarray(envmap, dtype=np.float64)
    h, w = data.shape[:2]
    return float((luminance(data) * solid_angles(h, w)).sum() / (4.0 * np.pi))


def normalise_exposure(envmap: np.ndarray, target: float = 1.0) -> np.ndarray:
    """Scale a map so that its :func:`mean_radiance` equals ``target``; float32 out.

    The normalisation is invariant to any rotation of the map and counts the sun and lamps with
    their full power, so maps of very different absolute brightness light a face with similar
    overall exposure (a rendered face's mean is close to albedo times this mean for diffuse
    skin). Raises ValueError for an all-black map.
    """
    if target <= 0:
        raise ValueError(f"target mean radiance must be positive, got {target}")
    mean = mean_radiance(envmap)
    if mean <= 0:
        raise ValueError("cannot normalise the exposure of an all-black environment map")
    return (np.asarray(envmap, dtype=np.float64) * (target / mean)).astype(np.float32)


def sample_rotation(rng: np.random.Generator) -> float:
    """A rotation about +Y in degrees, uniform in [0, 360)."""
    return float(rng.uniform(0.0, 360.0))


def sample_exposure(rng: np.random.Generator, low_ev: float = -1.0, high_ev: float = 1.0) -> float:
    """A linear exposure factor 2**U(low_ev, high_ev) (uniform in photographic stops)."""
    if low_ev > high_ev:
        raise ValueError(f"low_ev {low_ev} must not exceed high_ev {high_ev}")
    return float(2.0 ** rng.uniform(low_ev, high_ev))


def splat_disc(
    envmap: np.ndarray,
    direction: np.ndarray,
    power: np.ndarray,
    radius_deg: float,
    upper_only: bool = False,
) -> np.ndarray:
    """Add a small source of total ``power`` (its radiance integrated over its solid angle,
    (C,)) to a map as a smooth disc of angular ``radius_deg`` around ``direction``.

    Used for sources smaller than a texel (the sun's 0.53-degree disc): the weights
    w = 1 - (angle / radius)^2 are normalised by their solid-angle sum, so that the sum over
    texels of added radiance times solid angle equals ``power`` exactly. ``upper_only`` keeps
    the splat above the horizon (d.y > 0). Falls back to the texel containing ``direction``
    when the radius is smaller than the texel spacing. Returns a new float32 map.
    """
    data = np.array(envmap, dtype=np.float64)
    h, w = data.shape[:2]
    target = np.asarray(direction, dtype=np.float64)
    target = target / np.linalg.norm(target)
    d = directions(h, w)
    angle = np.arccos(np.clip(d @ target, -1.0, 1.0))
    weights = np.maximum(1.0 - (angle / np.radians(radius_deg)) ** 2, 0.0)
    if upper_only:
        weights[d[..., 1] <= 0] = 0.0
    if not weights.any():
        row, col = direction_to_pixel(target, h, w)
        weights[row, col] = 1.0
    weights /= (weights * solid_angles(h, w)).sum()
    data += weights[..., None] * np.asarray(power, dtype=np.float64)
    return data.astype(np.float32)


def to_mitsuba_rows(envmap: np.ndarray) -> np.ndarray:
    """Resample rows so that Mitsuba 3.9's ``envmap`` plugin, which places row r at
    theta = pi r / (H - 1), shows this map as defined at the texel centres.

    Linear interpolation in theta, clamped at the poles; columns are unchanged. (H, W, C) in,
    float32 out.
    """
    data = np.asarray(envmap, dtype=np.float32)
    h = data.shape[0]
    if h < 2:
        return data.copy()
    coord = np.arange(h) / (h - 1) * h - 0.5  # row coordinate in this map's texel-centre units
    coord = np.clip(coord, 0.0, h - 1.0)
    lo = np.minimum(np.floor(coord).astype(np.int64), h - 2)
    frac = (coord - lo)[:, None, None].astype(np.float32)
    return ((1.0 - frac) * data[lo] + frac * data[lo + 1]).astype(np.float32)
