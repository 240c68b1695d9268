"""Bake Mitsuba 3's ``sunsky`` emitter (Hosek-Wilkie sky and sun) into a lat-long map.

Mitsuba's ``sunsky`` works in a local frame whose zenith is +Z; the project's world is +Y up,
so the emitter gets ``to_world`` = a -90 degree rotation about +X (local +Z to world +Y). Its
``sun_direction`` is given in world space (Mitsuba transforms it to the local frame itself).

The sky (``sun_scale = 0``) is evaluated over the map's directions, with supersampling, and the
sun separately: its 0.53-degree disc is far smaller than a texel, so its power (the integral
of its radiance over the disc, in radiance x steradian units) is integrated by dense stratified
evaluation inside the disc and then splatted into a disc of a few texels around the sun
direction, conserving that power exactly (:func:`envmaps.latlong.splat_disc`). Below the
horizon, where ``sunsky`` gives zero, the map shows a grey Lambertian ground of radiance
albedo x E_h / pi, E_h being the horizontal irradiance of sky and sun. Units are Mitsuba's
(RGB-variant radiance, roughly W m^-2 sr^-1 nm^-1 scaled to luminance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from envmaps.latlong import direction_from_angles, directions, irradiance, splat_disc

__all__ = [
    "SUN_APERTURE_DEG",
    "SunskyInfo",
    "bake_sky",
    "bake_sunsky",
    "evaluate_emitter",
    "sun_power",
    "sunsky_emitter",
]

SUN_APERTURE_DEG = 0.5338
"""Angular diameter of the sun in Mitsuba's ``sunsky`` (its default ``sun_aperture``)."""


def _mitsuba():
    from mitsuba_backend import load_mitsuba

    mi = load_mitsuba()
    # The bake evaluates whole arrays of directions in RGB: a JIT RGB variant is needed.
    if not mi.variant().endswith("_rgb") or mi.variant().startswith("scalar"):
        raise RuntimeError(
            f"baking sunsky maps needs llvm_ad_rgb or cuda_ad_rgb, not {mi.variant()!r} "
            "(unset RELIGHTIFY_MITSUBA_VARIANT)"
        )
    return mi


def sunsky_emitter(
    elevation: float,
    azimuth: float,
    turbidity: float = 3.0,
    albedo: float = 0.2,
    sun_scale: float = 1.0,
    sky_scale: float = 1.0,
):
    """A Mitsuba ``sunsky`` emitter in the +Y-up world with the sun at (elevation, azimuth)
    in degrees (azimuth from +Z towards +X). ``turbidity`` in [1, 10], ``albedo`` the ground
    albedo the sky model assumes."""
    mi = _mitsuba()
    if not 1.0 <= turbidity <= 10.0:
        raise ValueError(f"sunsky turbidity must be in [1, 10], got {turbidity}")
    sun = direction_from_angles(elevation, azimuth)
    return mi.load_dict(
        {
            "type": "sunsky",
            "sun_direction": mi.ScalarVector3f(*sun.tolist()),
            "turbidity": float(turbidity),
            "albedo": float(albedo),
            "sun_scale": float(sun_scale),
            "sky_scale": float(sky_scale),
            "sun_aperture": SUN_APERTURE_DEG,
            "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90),  # local +Z -> world +Y
        }
    )


def evaluate_emitter(emitter, dirs: np.ndarray) -> np.ndarray:
    """Radiance (N, 3) float64 that an infinite ``emitter`` sends from world directions (N, 3)
    (the direction one looks in: the emitter is evaluated with ``wi = -d``)."""
    mi = _mitsuba()
    import drjit as dr

    d = np.ascontiguousarray(np.asarray(dirs, dtype=np.float32).reshape(-1, 3))
    si = dr.zeros(mi.SurfaceInteraction3f, d.shape[0])
    si.wi = mi.Vector3f(-d[:, 0], -d[:, 1], -d[:, 2])
    return np.asarray(emitter.eval(si), dtype=np.float64).T.reshape(-1, 3)


def bake_sky(
    h: int,
    elevation: float,
    azimuth: float,
    turbidity: float = 3.0,
    albedo: float = 0.2,
    supersample: int = 2,
) -> np.ndarray:
    """The sky alone (no sun), (h, 2h, 3) float64, averaged over ss x ss sub-texels weighted
    by their solid angle; zero below the horizon, as ``sunsky`` gives it."""
    emitter = sunsky_emitter(elevation, azimuth, turbidity, albedo, sun_scale=0.0)
    hs, ws = h * supersample, 2 * h * supersample
    sky = evaluate_emitter(emitter, directions(hs, ws).reshape(-1, 3)).reshape(hs, ws, 3)
    weight = np.sin(np.pi * (np.arange(hs) + 0.5) / hs)[:, None, None]
    num = (sky * weight).reshape(h, supersample, 2 * h, supersample, 3).sum(axis=(1, 3))
    den = weight.reshape(h, supersample).sum(axis=1)[:, None, None] * supersample
    return num / den


def sun_power(
    elevation: float,
    azimuth: float,
    turbidity: float = 3.0,
    albedo: float = 0.2,
    rings: int = 48,
    segments: int = 48,
) -> np.ndarray:
    """Integral of the sun's radiance over its disc, (3,) float64 (radiance x sr).

    Stratified quadrature: ``rings`` x ``segments`` cells of equal solid angle inside the
    disc (uniform in cos(angle) and azimuth about the sun), times the disc's solid angle.
    The limb darkening is part of Mitsuba's sun radiance, so it is integrated too.
    """
    emitter = sunsky_emitter(elevation, azimuth, turbidity, albedo, sky_scale=0.0)
    half = np.radians(SUN_APERTURE_DEG / 2)
    # Stay just inside the disc edge, where float32 rounding decides hit or miss.
    cos_edge = np.cos(half * 0.999)
    cos_t = 1.0 - (np.arange(rings) + 0.5) / rings * (1.0 - cos_edge)
    phi = 2 * np.pi * (np.arange(segments) + 0.5) / segments
    sin_t = np.sqrt(1.0 - cos_t**2)[:, None]
    local = np.stack(
        np.broadcast_arrays(sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t[:, None]), axis=-1
    ).reshape(-1, 3)
    sun = direction_from_angles(elevation, azimuth)
    ref = np.array([0.0, 1.0, 0.0]) if abs(sun[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
    t1 = np.cross(ref, sun)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(sun, t1)
    world = local @ np.stack([t1, t2, sun])
    radiance = evaluate_emitter(emitter, world)
    solid_angle = 2 * np.pi * (1.0 - np.cos(half))
    return radiance.mean(axis=0) * solid_angle


@dataclass(frozen=True)
class SunskyInfo:
    """What :func:`bake_sunsky` did: the parameters and the sun's power (radiance x sr)."""

    elevation: float
    azimuth: float
    turbidity: float
    albedo: float
    sun_power: tuple[float, float, float]
    splat_radius_deg: float
    ground_radiance: tuple[float, float, float]


def bake_sunsky(
    h: int,
    elevation: float,
    azimuth: float,
    turbidity: float = 3.0,
    albedo: float = 0.2,
    supersample: int = 2,
    splat_radius_deg: float | None = None,
    ground: bool = True,
) -> tuple[np.ndarray, SunskyInfo]:
    """Sky + splatted sun (+ Lambertian ground) as an (h, 2h, 3) float32 map, and its info.

    The default splat radius is 1.5 texel heights but at least 0.6 degrees (so that the
    peak radiance stays well inside float16 at high resolutions).
    """
    if not 0.0 < elevation < 90.0:
        raise ValueError(f"sun elevation must be in (0, 90) degrees, got {elevation}")
    radius = splat_radius_deg or max(1.5 * 180.0 / h, 0.6)
    sky = bake_sky(h, elevation, azimuth, turbidity, albedo, supersample)
    power = sun_power(elevation, azimuth, turbidity, albedo)
    sun = direction_from_angles(elevation, azimuth)
    out = splat_disc(sky, sun, power, radius, upper_only=True).astype(np.float64)
    ground_radiance = np.zeros(3)
    if ground:
        below = directions(h, 2 * h)[..., 1] < 0
        ground_radiance = albedo * irradiance(out, np.array([0.0, 1.0, 0.0])) / np.pi
        out[below] = ground_radiance
    info = SunskyInfo(
        elevation=float(elevation),
        azimuth=float(azimuth),
        turbidity=float(turbidity),
        albedo=float(albedo),
        sun_power=tuple(float(v) for v in power),
        splat_radius_deg=float(radius),
        ground_radiance=tuple(float(v) for v in ground_radiance),
    )
    return out.astype(np.float32), info
