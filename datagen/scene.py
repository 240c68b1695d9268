"""Pure builders of Mitsuba scene dictionaries for a face (mesh + reflectance maps + lighting).

Every function here returns a plain dict (or a Mitsuba mesh object to put in one) and touches
no file; ``mi.load_dict`` turns the dict into a scene. The camera and UV renderers both use
these, so that a UV bake and a camera image see exactly the same scene; the landmark render of
:mod:`datagen.face_landmarks` (diffuse skin, grey sky, one directional light) is built here too.

The skin BSDF (why this one)
----------------------------
The paper's data (AvatarMe++ maps rendered with Marmoset) use an additive model: a Lambertian
lobe with diffuse albedo ``Ad`` plus a microfacet specular lobe scaled by the specular albedo
``As``::

    f(wi, wo) = Ad / pi + As * D(h) G(wi, wo) / (4 cos(theta_i) cos(theta_o))

with a GGX distribution ``D`` and Smith shadowing ``G``, and no Fresnel angular term (``As``
already is the specular reflectance). In Mitsuba: ``principled`` takes only a scalar
``specular``; ``roughplastic`` takes texture maps but couples the lobes through a dielectric
Fresnel (the diffuse lobe is dimmed by the coating, so ``Ad`` would not be the albedo a furnace
test recovers). Additive is a ``blendbsdf`` with weight 1/2 between ``diffuse`` with
reflectance ``2 Ad`` and ``roughconductor`` (``material="none"``: Fresnel = 1) with
``specular_reflectance = 2 As``: 0.5 * (2 f_d) + 0.5 * (2 f_s) = f_d + f_s. A ``normalmap``
adapter around it applies the tangent-space normals; note that Mitsuba 3.9's adapter also
multiplies by the bump-terminator shadowing of Conty Estevez et al., "A Microfacet-Based
Shadowing Function to Solve the Bump Terminator Problem" (Ray Tracing Gems, 2019), which dims
light arriving at grazing angles to the geometric surface when the shading normal is tilted
(it matches that formula; measured: docs/renderer.md; ``tests/test_uv_bake.py``
relies on it).

Roughness: GGX alpha = 0.35 by default. Weyrich et al., "Analysis of human faces using a
measurement-based skin reflectance model" (SIGGRAPH 2006) fit Torrance-Sparrow roughness
m of about 0.3-0.45 across face regions; GGX alpha and Beckmann m agree closely at this scale.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np

from datagen.mesh import MeshData
from envmaps.latlong import to_mitsuba_rows

__all__ = [
    "SKIN_ROUGHNESS",
    "diffuse_bsdf",
    "directional_light_scene",
    "envmap_emitter",
    "mitsuba_mesh",
    "path_integrator",
    "perspective_sensor",
    "scene_dict",
    "skin_bsdf",
]

SKIN_ROUGHNESS = 0.35
"""Default GGX alpha of the skin's specular lobe (Weyrich et al. 2006)."""


def mitsuba_mesh(
    mi: ModuleType, mesh: MeshData, bsdf: dict[str, Any] | None = None, *, texcoords: bool = True
):
    """A ``mi.Mesh`` with positions, normals and (unless ``texcoords`` is False) texcoords
    from ``mesh``.

    Mitsuba's bitmaps put v = 0 on the top image row, so texcoords are stored as (u, 1 - v):
    a lookup at a texel centre then reads exactly that texel of a map stored row 0 = top.
    Without texcoords Mitsuba builds each hit's tangent frame from the normal alone, so a
    texture-free render (the landmark render) does not depend on the UV layout.
    """
    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = mi.load_dict(bsdf)
    m = mi.Mesh(
        mesh.name,
        vertex_count=len(mesh.vertices),
        face_count=len(mesh.faces),
        props=props,
        has_vertex_normals=True,
        has_vertex_texcoords=texcoords,
    )
    params = mi.traverse(m)
    arrays = [("vertex_positions", mesh.vertices), ("vertex_normals", mesh.normals)]
    if texcoords:
        arrays.append(("vertex_texcoords", np.stack([mesh.uv[:, 0], 1.0 - mesh.uv[:, 1]], -1)))
    arrays.append(("faces", mesh.faces.astype(np.uint32)))
    for key, value in arrays:
        params[key] = type(params[key])(np.ascontiguousarray(value).ravel())
    params.update()
    return m


def _bitmap(mi: ModuleType, image: np.ndarray) -> dict[str, Any]:
    data = np.ascontiguousarray(image, dtype=np.float32)
    # An (H, W, 3) array becomes a "multi-channel" bitmap unless told it is RGB, and the
    # texture then averages the channels.
    fmt = mi.Bitmap.PixelFormat.RGB if data.shape[-1] == 3 else mi.Bitmap.PixelFormat.Y
    bitmap = mi.Bitmap(data, pixel_format=fmt)
    return {"type": "bitmap", "bitmap": bitmap, "raw": True, "filter_type": "bilinear"}


def skin_bsdf(
    mi: ModuleType,
    diffuse_albedo: np.ndarray,
    specular_albedo: np.ndarray,
    normals_local: np.ndarray | None,
    roughness: float = SKIN_ROUGHNESS,
) -> dict[str, Any]:
    """Additive diffuse + GGX skin BSDF (see the module docstring).

    diffuse_albedo: (H, W, 3) linear RGB in [0, 1]; specular_albedo: (H, W, 1) in [0, 1];
    normals_local: (H, W, 3) unit normals in *Mitsuba's* shading frame (see
    :func:`datagen.uv_bake.to_mitsuba_tangent_space`), or None for the geometric normals.
    """
    spec = np.repeat(np.asarray(specular_albedo, np.float32), 3, axis=-1)
    blend = {
        "type": "blendbsdf",
        "weight": 0.5,
        "diffuse": {"type": "diffuse", "reflectance": _bitmap(mi, 2.0 * diffuse_albedo)},
        "specular": {
            "type": "roughconductor",
            "material": "none",
            "distribution": "ggx",
            "alpha": float(roughness),
            "specular_reflectance": _bitmap(mi, 2.0 * spec),
        },
    }
    if normals_local is None:
        return blend
    encoded = (np.asarray(normals_local, np.float32) + 1.0) * 0.5
    return {"type": "normalmap", "normalmap": _bitmap(mi, encoded), "bsdf": blend}


def envmap_emitter(
    mi: ModuleType, envmap: np.ndarray, rotation_deg: float = 0.0, exposure: float = 1.0
) -> dict[str, Any]:
    """Lat-long environment (H, 2H, 3) linear radiance, rotated about +Y, scaled by ``exposure``."""
    return {
        "type": "envmap",
        # Mitsuba's envmap puts rows at theta = pi r / (H - 1), not at texel centres.
        "bitmap": mi.Bitmap(to_mitsuba_rows(envmap), pixel_format=mi.Bitmap.PixelFormat.RGB),
        "scale": float(exposure),
        "to_world": mi.ScalarTransform4f().rotate([0.0, 1.0, 0.0], float(rotation_deg)),
    }


def path_integrator(max_depth: int) -> dict[str, Any]:
    """Mitsuba's unidirectional path tracer with MIS; ``max_depth`` counts path vertices
    (1: emitters only, 2: direct lighting, 3+: interreflection)."""
    return {"type": "path", "max_depth": int(max_depth), "hide_emitters": False}


def scene_dict(
    shape, emitter: dict[str, Any], integrator: dict[str, Any], sensor: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Assemble the scene: one shape, one emitter, an integrator and optionally a sensor."""
    scene: dict[str, Any] = {
        "type": "scene",
        "integrator": integrator,
        "face": shape,
        "light": emitter,
    }
    if sensor is not None:
        scene["sensor"] = sensor
    return scene


def diffuse_bsdf(albedo: tuple[float, float, float]) -> dict[str, Any]:
    """A Lambertian BSDF of one linear RGB reflectance in [0, 1]."""
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [float(a) for a in albedo]}}


def perspective_sensor(
    to_world,
    fov_x_deg: float,
    width: int,
    height: int,
    spp: int,
    *,
    principal_point_offset: tuple[float, float] = (0.0, 0.0),
    seed: int = 0,
) -> dict[str, Any]:
    """A ``perspective`` sensor (horizontal field of view in degrees, principal point offsets
    as fractions of the image size, ``to_world`` a Mitsuba transform such as
    :meth:`datagen.camera.Camera.to_world`) with Mitsuba's default pixel filter (Gaussian),
    clip planes and RGBA film, and an ``independent`` sampler of fixed ``seed``.

    :meth:`datagen.camera.Camera.sensor` is the box-filtered variant for camera renders."""
    return {
        "type": "perspective",
        "fov": float(fov_x_deg),
        "fov_axis": "x",
        "principal_point_offset_x": float(principal_point_offset[0]),
        "principal_point_offset_y": float(principal_point_offset[1]),
        "to_world": to_world,
        "film": {"type": "hdrfilm", "width": int(width), "height": int(height)},
        "sampler": {"type": "independent", "sample_count": int(spp), "seed": int(seed)},
    }


def directional_light_scene(
    shape,
    sensor: dict[str, Any],
    *,
    sky_radiance: float,
    light_direction: tuple[float, float, float],
    light_irradiance: float,
    max_depth: int = 3,
) -> dict[str, Any]:
    """One shape under a constant grey sky (radiance) and a directional light (irradiance;
    ``light_direction`` is the way the light travels, world space), seen by ``sensor``."""
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": int(max_depth)},
        "sensor": sensor,
        "head": shape,
        "sky": {
            "type": "constant",
            "radiance": {"type": "rgb", "value": [float(sky_radiance)] * 3},
        },
        "key": {
            "type": "directional",
            "direction": [float(d) for d in light_direction],
            "irradiance": {"type": "rgb", "value": [float(light_irradiance)] * 3},
        },
    }
