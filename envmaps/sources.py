"""Procedural, physically motivated lat-long maps: overcast skies, studios and interiors.

Every function returns a float32 (H, W, 3) linear-sRGB radiance map in the layout of
:mod:`envmaps.latlong` (row 0 up, u = 0.5 towards +Z, in front of the face). Units are relative
(the studio key light or the sky's zenith has radiance of order 1); consumers normalise the
exposure with :func:`envmaps.latlong.normalise_exposure`. Randomness (interiors) comes only from
the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from envmaps.latlong import directions, irradiance, mean_radiance
from uvmaps.conventions import luminance

__all__ = [
    "AreaLight",
    "PointLamp",
    "Room",
    "Softbox",
    "blackbody_rgb",
    "cie_overcast",
    "daylight_rgb",
    "interior",
    "overcast_sky",
    "studio",
]


# --------------------------------------------------------------------------------------------
# Colour of light sources


def _xyz_to_linear_srgb(xyz: np.ndarray) -> np.ndarray:
    import colour

    matrix = colour.RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB  # IEC 61966-2-1, D65 white
    return np.asarray(matrix, dtype=np.float64) @ np.asarray(xyz, dtype=np.float64)


def _unit_luminance(rgb: np.ndarray) -> np.ndarray:
    # Colours outside the sRGB gamut (very warm sources) lose their negative part.
    rgb = np.maximum(rgb, 0.0)
    return rgb / luminance(rgb)


@lru_cache(maxsize=64)
def _blackbody(kelvin: float) -> tuple[float, float, float]:
    import colour

    # Planck's law integrated against the CIE 1931 2-degree observer.
    xyz = colour.sd_to_XYZ(colour.sd_blackbody(kelvin))
    return tuple(_unit_luminance(_xyz_to_linear_srgb(xyz)).tolist())


@lru_cache(maxsize=64)
def _daylight(kelvin: float) -> tuple[float, float, float]:
    import colour

    xy = colour.CCT_to_xy(kelvin, method="CIE Illuminant D Series")
    return tuple(_unit_luminance(_xyz_to_linear_srgb(colour.xy_to_XYZ(xy))).tolist())


def blackbody_rgb(kelvin: float) -> np.ndarray:
    """Linear-sRGB colour (3,) of a blackbody (tungsten, candle) at ``kelvin``; luminance 1.

    White point D65 with no chromatic adaptation, so 6500 K is near-white and 2700 K orange.
    """
    if not 1000.0 <= kelvin <= 40000.0:
        raise ValueError(f"colour temperature {kelvin} K outside [1000, 40000]")
    return np.array(_blackbody(float(kelvin)))


def daylight_rgb(kelvin: float) -> np.ndarray:
    """Linear-sRGB colour (3,) of CIE daylight (D series) at ``kelvin`` in [4000, 25000]; Y = 1.

    Used for skies and fluorescent "daylight" tubes, which sit near the daylight locus.
    """
    if not 4000.0 <= kelvin <= 25000.0:
        raise ValueError(f"daylight colour temperature {kelvin} K outside [4000, 25000]")
    return np.array(_daylight(float(kelvin)))


# --------------------------------------------------------------------------------------------
# Overcast sky


def cie_overcast(cos_theta: np.ndarray, zenith: float = 1.0) -> np.ndarray:
    """CIE standard overcast sky, L(theta) = Lz (1 + 2 cos theta) / 3 (Moon & Spencer 1942).

    ``cos_theta`` is the cosine of the angle from the zenith; zero below the horizon. The zenith
    is three times as bright as the horizon, and the horizontal irradiance is 7 pi Lz / 9.
    """
    c = np.asarray(cos_theta, dtype=np.float64)
    return np.where(c >= 0, zenith * (1.0 + 2.0 * c) / 3.0, 0.0)


def overcast_sky(
    h: int, zenith: float = 1.0, kelvin: float = 6500.0, ground_albedo: float = 0.2
) -> np.ndarray:
    """An (h, 2h) CIE overcast sky with daylight colour and a Lambertian ground below.

    The ground's radiance is albedo x E_h / pi, with E_h the horizontal irradiance of the sky.
    """
    d = directions(h, 2 * h)
    up = d[..., 1]
    sky = cie_overcast(up, zenith)[..., None] * daylight_rgb(kelvin)
    ground = ground_albedo * irradiance(sky, np.array([0.0, 1.0, 0.0])) / np.pi
    out = np.where((up < 0)[..., None], ground, sky)
    return out.astype(np.float32)


# --------------------------------------------------------------------------------------------
# Studio


@dataclass(frozen=True)
class Softbox:
    """A flat rectangular light facing the subject, seen from the subject.

    ``elevation``/``azimuth`` (degrees) of its centre (azimuth from +Z, in front of the face,
    towards +X); ``width``/``height`` its angular size (degrees); ``radiance`` relative;
    ``kelvin`` its blackbody colour temperature; ``falloff`` the fraction by which its
    radiance drops from the centre to the edge (real diffusers have a hot centre).
    """

    elevation: float
    azimuth: float
    width: float
    height: float
    radiance: float = 1.0
    kelvin: float = 5600.0
    falloff: float = 0.2
    name: str = "light"


def _frame(forward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Right and up vectors orthogonal to ``forward``, with up as close to +Y as possible."""
    ref = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.99 else np.array([0.0, 0.0, 1.0])
    right = np.cross(ref, forward)
    right /= np.linalg.norm(right)
    return right, np.cross(forward, right)


def _supersampled_directions(h: int, w: int, ss: int) -> np.ndarray:
    return directions(h * ss, w * ss)


def _box_filter(image: np.ndarray, ss: int) -> np.ndarray:
    """Average ss x ss blocks, weighting each sub-texel by its solid angle (sin theta)."""
    hs, ws = image.shape[:2]
    theta = np.pi * (np.arange(hs) + 0.5) / hs
    weight = np.sin(theta)[:, None, None]
    num = (image * weight).reshape(hs // ss, ss, ws // ss, ss, -1).sum(axis=(1, 3))
    den = weight.reshape(hs // ss, ss).sum(axis=1)[:, None, None] * ss
    return num / den


def _softbox_radiance(d: np.ndarray, box: Softbox) -> np.ndarray:
    """Radiance (..., 3) of one softbox over directions (..., 3) (gnomonic rectangle test)."""
    from envmaps.latlong import direction_from_angles

    forward = direction_from_angles(box.elevation, box.azimuth)
    right, up = _frame(forward)
    depth = d @ forward
    safe = np.where(depth > 1e-6, depth, 1.0)
    x = (d @ right) / safe / np.tan(np.radians(box.width) / 2)
    y = (d @ up) / safe / np.tan(np.radians(box.height) / 2)
    inside = (depth > 1e-6) & (np.abs(x) <= 1) & (np.abs(y) <= 1)
    profile = 1.0 - box.falloff * np.maximum(np.abs(x), np.abs(y)) ** 2
    return (np.where(inside, profile * box.radiance, 0.0))[..., None] * blackbody_rgb(box.kelvin)


def studio(
    h: int,
    boxes: list[Softbox],
    floor_albedo: float = 0.25,
    wall_albedo: float = 0.04,
    supersample: int = 4,
) -> np.ndarray:
    """An (h, 2h) studio: softboxes on a dark room with a floor lit by them.

    The walls (dark, ``wall_albedo``) glow with the integrating-sphere estimate
    albedo x mean radiance of the lights; the floor (below the horizon) with
    albedo x E_floor / pi, E_floor the lights' irradiance on an upward-facing surface.
    Edges of the boxes are anti-aliased by ``supersample`` x ``supersample`` sub-texels.
    """
    d = _supersampled_directions(h, 2 * h, supersample)
    lights = sum(_softbox_radiance(d, box) for box in boxes)
    lights = _box_filter(lights, supersample)
    background = wall_albedo * mean_radiance(lights)
    floor = floor_albedo * irradiance(lights, np.array([0.0, 1.0, 0.0])) / np.pi
    below = directions(h, 2 * h)[..., 1] < 0
    base = np.where(below[..., None], floor, background)
    # The lights are in front of the background: replace, weighted by coverage.
    coverage = np.clip(_box_filter(_coverage(d, boxes)[..., None], supersample), 0.0, 1.0)
    return (lights + (1.0 - coverage) * base).astype(np.float32)


def _coverage(d: np.ndarray, boxes: list[Softbox]) -> np.ndarray:
    covered = np.zeros(d.shape[:-1], dtype=bool)
    for box in boxes:
        unit = Softbox(box.elevation, box.azimuth, box.width, box.height, 1.0, 6500.0, 0.0)
        covered |= _softbox_radiance(d, unit)[..., 1] > 0
    return covered.astype(np.float64)


# --------------------------------------------------------------------------------------------
# Interiors


@dataclass(frozen=True)
class PointLamp:
    """A spherical lamp (globe or shade) of ``power`` (relative flux), ``radius`` metres."""

    position: tuple[float, float, float]
    power: float
    kelvin: float = 2700.0
    radius: float = 0.12


@dataclass(frozen=True)
class AreaLight:
    """A rectangle on a room surface that emits (a window or a ceiling panel).

    ``surface`` is one of 'x-', 'x+', 'z-', 'z+' (walls) or 'ceiling'; ``centre`` and ``size``
    are the rectangle's centre and extent in that surface's two in-plane coordinates
    (walls: horizontal, then height above the floor; ceiling: x then z), metres.
    ``window`` rectangles show daylight (radiance times daylight colour, with a frame);
    otherwise it is a diffuser of uniform radiance (a ceiling panel), coloured as daylight at
    4000 K and above (fluorescent and LED panels sit near the daylight locus), else blackbody.
    """

    surface: str
    centre: tuple[float, float]
    size: tuple[float, float]
    radiance: float
    kelvin: float = 6500.0
    window: bool = False


@dataclass(frozen=True)
class Room:
    """A box room [-sx/2, sx/2] x [0, sy] x [-sz/2, sz/2] seen from ``eye``, with albedos."""

    size: tuple[float, float, float]
    eye: tuple[float, float, float]
    wall_albedo: tuple[float, float, float] = (0.65, 0.58, 0.48)
    floor_albedo: tuple[float, float, float] = (0.35, 0.22, 0.12)
    ceiling_albedo: tuple[float, float, float] = (0.8, 0.8, 0.78)
    lamps: tuple[PointLamp, ...] = ()
    areas: tuple[AreaLight, ...] = ()
    plank_width: float = 0.14
    """Width of the floor's wooden planks (metres); 0 for a plain floor."""
    noise: float = 0.12
    """Amplitude of the smooth multiplicative albedo noise on every surface."""
    outdoor_ground: tuple[float, float, float] = field(default=(0.08, 0.09, 0.06))


_SURFACES = ("x-", "x+", "floor", "ceiling", "z-", "z+")
_NORMALS = {  # inward normals
    "x-": np.array([1.0, 0, 0]),
    "x+": np.array([-1.0, 0, 0]),
    "floor": np.array([0, 1.0, 0]),
    "ceiling": np.array([0, -1.0, 0]),
    "z-": np.array([0, 0, 1.0]),
    "z+": np.array([0, 0, -1.0]),
}


def _light_colour(light: AreaLight | PointLamp) -> np.ndarray:
    if isinstance(light, AreaLight) and (light.window or light.kelvin >= 4000):
        return daylight_rgb(min(max(light.kelvin, 4000.0), 25000.0))
    return blackbody_rgb(light.kelvin)


def _intersect_room(room: Room, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance and surface index (into _SURFACES) of each ray from the eye to the box."""
    eye = np.asarray(room.eye, dtype=np.float64)
    lo = np.array([-room.size[0] / 2, 0.0, -room.size[2] / 2])
    hi = np.array([room.size[0] / 2, room.size[1], room.size[2] / 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo = (lo - eye) / d
        t_hi = (hi - eye) / d
    t_axis = np.where(d > 0, t_hi, t_lo)  # the exit plane of each axis
    t_axis = np.where(np.isfinite(t_axis) & (t_axis > 0), t_axis, np.inf)
    axis = np.argmin(t_axis, axis=-1)
    t = np.take_along_axis(t_axis, axis[..., None], axis=-1)[..., 0]
    positive = np.take_along_axis(d, axis[..., None], axis=-1)[..., 0] > 0
    # Surface index: x -> 0/1, y -> 2/3, z -> 4/5 (minus side first).
    return t, 2 * axis + positive.astype(np.int64)


def _plane_coords(surface: str, p: np.ndarray) -> np.ndarray:
    """In-plane (a, b) coordinates of points p (..., 3) on a surface (see AreaLight)."""
    if surface in ("x-", "x+"):
        return np.stack([p[..., 2], p[..., 1]], axis=-1)
    if surface in ("z-", "z+"):
        return np.stack([p[..., 0], p[..., 1]], axis=-1)
    return np.stack([p[..., 0], p[..., 2]], axis=-1)


def _plane_point(room: Room, surface: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    sx, sy, sz = room.size
    fixed = {"x-": -sx / 2, "x+": sx / 2, "z-": -sz / 2, "z+": sz / 2, "ceiling": sy}[surface]
    f = np.full_like(a, fixed)
    if surface in ("x-", "x+"):
        return np.stack([f, b, a], axis=-1)
    if surface in ("z-", "z+"):
        return np.stack([a, b, f], axis=-1)
    return np.stack([a, f, b], axis=-1)


def _value_noise(rng: np.random.Generator, p: np.ndarray, cell: float) -> np.ndarray:
    """Smooth 3D value noise in [-1, 1] at points p (..., 3): a seeded lattice of values at
    spacing ``cell`` metres, interpolated trilinearly with smoothstep weights."""
    q = (p - p.reshape(-1, 3).min(axis=0)) / cell  # lattice indices from 0
    base = np.floor(q).astype(np.int64)
    f = q - base
    f = f * f * (3.0 - 2.0 * f)
    size = int(base.max()) + 2
    lattice = rng.uniform(-1.0, 1.0, (size, size, size))
    out = np.zeros(p.shape[:-1])
    for corner in np.ndindex(2, 2, 2):
        idx = base + np.array(corner)
        weight = np.prod(np.where(np.array(corner) == 1, f, 1.0 - f), axis=-1)
        out += weight * lattice[idx[..., 0], idx[..., 1], idx[..., 2]]
    return out


def _area_samples(room: Room, light: AreaLight, n: int = 4) -> tuple[np.ndarray, np.ndarray, float]:
    """Centres (n*n, 3), inward normal and patch area of an n x n split of an area light."""
    offsets = (np.arange(n) + 0.5) / n - 0.5
    a = light.centre[0] + offsets[:, None] * light.size[0] + 0 * offsets[None, :]
    b = light.centre[1] + offsets[None, :] * light.size[1] + 0 * offsets[:, None]
    points = _plane_point(room, light.surface, a.ravel(), b.ravel())
    return points, _NORMALS[light.surface], light.size[0] * light.size[1] / (n * n)


def _direct_irradiance(room: Room, p: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Direct irradiance (..., 3) at points p with normals from lamps and area lights.

    Point lamps: I cos / r^2 with I = power / 4 pi. Area lights: the small-patch form factor
    L A cos cos' / r^2 summed over 4 x 4 patches. The room is convex, so nothing is occluded.
    """
    e = np.zeros((*p.shape[:-1], 3))
    for lamp in room.lamps:
        v = np.asarray(lamp.position) - p
        r2 = np.maximum((v * v).sum(-1), lamp.radius**2)
        cos = np.maximum((v * normal).sum(-1), 0.0) / np.sqrt(r2)
        e += (lamp.power / (4 * np.pi) * cos / r2)[..., None] * _light_colour(lamp)
    for light in room.areas:
        points, light_normal, patch = _area_samples(room, light)
        for q in points:
            v = q - p
            r2 = np.maximum((v * v).sum(-1), patch)
            r = np.sqrt(r2)
            cos_p = np.maximum((v * normal).sum(-1), 0.0) / r
            cos_l = np.maximum(-(v @ light_normal), 0.0) / r
            e += (light.radiance * patch * cos_p * cos_l / r2)[..., None] * _light_colour(light)
    return e


def _total_flux(room: Room) -> np.ndarray:
    """Flux (3,) that the lights put into the room: lamp powers plus pi L A per area light."""
    flux = np.zeros(3)
    for lamp in room.lamps:
        flux += lamp.power * _light_colour(lamp)
    for light in room.areas:
        flux += np.pi * light.radiance * light.size[0] * light.size[1] * _light_colour(light)
    return flux


def _albedo_map(
    room: Room, rng: np.random.Generator, p: np.ndarray, surf: np.ndarray
) -> np.ndarray:
    """Per-hit albedo (..., 3): base colours, wood planks on the floor, smooth noise."""
    albedo = np.empty((*p.shape[:-1], 3))
    for index, name in enumerate(_SURFACES):
        base = {"floor": room.floor_albedo, "ceiling": room.ceiling_albedo}.get(
            name, room.wall_albedo
        )
        albedo[surf == index] = base
    # Floor planks along z, each with its own tint, to give the floor some structure.
    tints = rng.uniform(0.8, 1.2, 512)
    if room.plank_width > 0:
        floor = surf == _SURFACES.index("floor")
        plank = np.floor(p[floor][:, 0] / room.plank_width).astype(np.int64)
        albedo[floor] *= tints[plank % 512][:, None]
    coarse = _value_noise(rng, p, 0.6)
    fine = _value_noise(rng, p, 0.1)
    albedo *= (1.0 + room.noise * (0.7 * coarse + 0.3 * fine))[..., None]
    return np.clip(albedo, 0.0, 0.95)


def _emitters_seen(room: Room, d: np.ndarray, t: np.ndarray, surf: np.ndarray) -> np.ndarray:
    """Radiance (..., 3) of area lights, windows and lamps where rays see them, else NaN."""
    eye = np.asarray(room.eye, dtype=np.float64)
    p = eye + t[..., None] * d
    seen = np.full((*d.shape[:-1], 3), np.nan)
    for light in room.areas:
        on = surf == _SURFACES.index(light.surface)
        ab = _plane_coords(light.surface, p)
        rel = (ab - np.array(light.centre)) / (np.array(light.size) / 2)
        inside = on & (np.abs(rel) <= 1).all(axis=-1)
        if light.window:
            radiance = _window_view(room, light, d, rel)
        else:
            radiance = np.broadcast_to(light.radiance * _light_colour(light), d.shape)
        seen[inside] = radiance[inside]
    t_lamp = np.full(d.shape[:-1], np.inf)
    for lamp in room.lamps:
        # Ray-sphere intersection |eye + t d - c| = r (d is unit length).
        oc = eye - np.asarray(lamp.position)
        b = d @ oc
        disc = b * b - (oc @ oc - lamp.radius**2)
        hit = disc >= 0
        t_hit = np.where(hit, -b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        nearer = (t_hit > 0) & (t_hit < np.minimum(t, t_lamp))
        # A uniformly emitting sphere of flux P has radiance P / (4 pi^2 r^2).
        seen[nearer] = lamp.power / (4 * np.pi**2 * lamp.radius**2) * _light_colour(lamp)
        t_lamp = np.where(nearer, t_hit, t_lamp)
    return seen


def _window_view(room: Room, light: AreaLight, d: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """What a window shows: an overcast-like sky above the horizon, dim ground below, and a
    dark frame (border and a central cross) at the rectangle's edges."""
    up = d[..., 1]
    sky = cie_overcast(up, 1.0)[..., None] * daylight_rgb(light.kelvin)
    ground = np.asarray(room.outdoor_ground) * np.ones_like(sky)
    outside = np.where((up > 0)[..., None], sky, ground) * (light.radiance * 9.0 / 7.0)
    frame = (np.abs(rel) > 0.94).any(axis=-1) | (np.abs(rel) < 0.025).any(axis=-1)
    return np.where(frame[..., None], 0.02 * light.radiance, outside)


def interior(h: int, room: Room, rng: np.random.Generator, supersample: int = 2) -> np.ndarray:
    """An (h, 2h) map of a box room seen from ``room.eye``, lit by its lamps and area lights.

    Surfaces are Lambertian: radiance = albedo / pi x (direct + indirect irradiance), where the
    indirect part is the integrating-sphere estimate rho_avg Phi / (A (1 - rho_avg)) of the
    inter-reflections (rho_avg the area-weighted mean albedo, Phi the flux of the lights, A the
    room's surface area). Windows show daylight, lamps their emitted radiance.
    """
    d = _supersampled_directions(h, 2 * h, supersample)
    t, surf = _intersect_room(room, d)
    p = np.asarray(room.eye) + t[..., None] * d
    normal = np.stack([_NORMALS[s] for s in _SURFACES])[surf]
    albedo = _albedo_map(room, rng, p, surf)
    e_direct = _direct_irradiance(room, p, normal)
    sx, sy, sz = room.size
    areas = {"walls": 2 * (sx + sz) * sy, "floor": sx * sz, "ceiling": sx * sz}
    rho = (
        areas["walls"] * np.mean(room.wall_albedo)
        + areas["floor"] * np.mean(room.floor_albedo)
        + areas["ceiling"] * np.mean(room.ceiling_albedo)
    ) / sum(areas.values())
    e_indirect = rho * _total_flux(room) / (sum(areas.values()) * (1.0 - rho))
    radiance = albedo / np.pi * (e_direct + e_indirect)
    seen = _emitters_seen(room, d, t, surf)
    radiance = np.where(np.isnan(seen), radiance, seen)
    return _box_filter(radiance, supersample).astype(np.float32)
