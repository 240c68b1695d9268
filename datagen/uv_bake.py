"""Render a face directly in UV space: per texel, the radiance its surface point sends out.

This replaces the paper's Marmoset Baker step. For every texel of the face region, a short ray
is started just off the surface point (found by :mod:`datagen.uv_raster`) along the view
direction and pointed back at it; Mitsuba's own path tracer (BSDF sampling, emitter importance
sampling with MIS, self-shadowing, interreflection up to ``max_depth``) estimates the radiance
that comes back along it. The result equals what an unoccluded camera looking along the view
direction would record at that point.

Lanes are laid out sample-major (all texels for sample 1, then sample 2, ...), which keeps
neighbouring lanes coherent (texel-major is slower; measured: docs/renderer.md);
the per-texel sums are taken in a fixed order, so that the same seed gives the same bytes
(an atomic scatter-add would not).

View directions: ``"normal"`` (each texel seen head-on, along its interpolated normal; the
default) or ``"camera"`` (towards ``camera_position``; texels facing away get zero).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from datagen.mesh import MeshData
from datagen.scene import (
    SKIN_ROUGHNESS,
    envmap_emitter,
    mitsuba_mesh,
    path_integrator,
    scene_dict,
    skin_bsdf,
)
from datagen.uv_raster import UVRaster, rasterize_uv
from envmaps.io import validate_envmap
from envmaps.latlong import to_mitsuba_rows
from mitsuba_backend import load_mitsuba

__all__ = [
    "BakeSettings",
    "RenderInputError",
    "SkinMaps",
    "UVBaker",
    "build_face_scene",
    "check_inputs",
    "dilate_to_uncovered",
    "render_uv",
    "to_mitsuba_tangent_space",
]

View = Literal["normal", "camera"]


class RenderInputError(ValueError):
    """Maps, mesh or settings the renderer cannot use; the message names the argument."""


@dataclass
class BakeSettings:
    spp: int = 64
    """Samples per texel."""
    max_depth: int = 4
    """Path vertices (Mitsuba's convention): 2 = direct light only, 4 = two extra bounces."""
    view: View = "normal"
    camera_position: tuple[float, float, float] | None = None
    """World position the texels are seen from when ``view == "camera"``."""
    roughness: float = SKIN_ROUGHNESS
    seed: int = 0
    max_lanes: int = 1 << 22
    """Rays traced per kernel launch; bounds memory (about 100 bytes per lane)."""
    ray_offset: float = 1e-4
    """Start of each texel's ray, as a fraction of the mesh's bounding-box diagonal."""

    def validate(self) -> None:
        for name in ("spp", "max_depth", "max_lanes"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value < 1:
                raise RenderInputError(f"{name} must be a positive integer, got {value!r}")
        if self.view not in ("normal", "camera"):
            raise RenderInputError(f"view must be 'normal' or 'camera', got {self.view!r}")
        if self.view == "camera" and self.camera_position is None:
            raise RenderInputError("view='camera' needs camera_position")
        if not 0.0 < self.roughness <= 1.0:
            raise RenderInputError(f"roughness must lie in (0, 1], got {self.roughness}")


@dataclass
class SkinMaps:
    """The reflectance maps of one face, all (H, W, C) with row 0 at the top of the texture.

    diffuse_albedo: (H, W, 3) linear RGB in [0, 1]; specular_albedo: (H, W, 1) in [0, 1];
    normals: (H, W, 3) tangent-space unit vectors, OpenGL convention (+Y towards increasing v).
    """

    diffuse_albedo: np.ndarray
    specular_albedo: np.ndarray
    normals: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.diffuse_albedo.shape[:2]

    def validate(self) -> None:
        checks = (
            ("diffuse_albedo", self.diffuse_albedo, 3, (0.0, 1.0)),
            ("specular_albedo", self.specular_albedo, 1, (0.0, 1.0)),
            ("normals", self.normals, 3, (-1.0, 1.0)),
        )
        for name, array, channels, (lo, hi) in checks:
            shape = np.shape(array)
            if len(shape) != 3 or shape[2] != channels:
                raise RenderInputError(f"{name} must be (H, W, {channels}), got {shape}")
            if shape[:2] != self.shape:
                raise RenderInputError(
                    f"{name} is {shape[:2]}, but diffuse_albedo is {self.shape}: "
                    "all maps must have the same size"
                )
            if not np.isfinite(array).all():
                raise RenderInputError(f"{name} contains NaN or infinity")
            tol = 1e-3
            if array.min() < lo - tol or array.max() > hi + tol:
                raise RenderInputError(
                    f"{name} must lie in [{lo}, {hi}], got [{array.min():.4g}, {array.max():.4g}]"
                )
        length = np.linalg.norm(self.normals, axis=-1)
        if (length < 0.5).any():
            raise RenderInputError("normals contain vectors of length < 0.5 (zero normals?)")

    @classmethod
    def constant(cls, res: int, albedo: float | tuple = 0.5, specular: float = 0.0) -> SkinMaps:
        """Uniform maps (flat normals) of size res x res, for tests and demos."""
        ad = np.broadcast_to(np.asarray(albedo, np.float32), (res, res, 3)).copy()
        normals = np.zeros((res, res, 3), np.float32)
        normals[..., 2] = 1.0
        return cls(ad, np.full((res, res, 1), specular, np.float32), normals)


def to_mitsuba_tangent_space(normals: np.ndarray, raster: UVRaster) -> np.ndarray:
    """OpenGL tangent-space normals -> the frame Mitsuba's ``normalmap`` expects.

    Mitsuba reads a normal map in the shading frame (s, t, n): s = dp/du made orthogonal to
    the interpolated normal n, t = cross(n, s), with no handedness sign. The OpenGL bitangent
    is ``handedness * cross(n, s)``, so on mirrored UV islands (handedness -1, e.g. one half of
    a symmetric face layout) the green channel flips.
    """
    out = np.asarray(normals, np.float32).copy()
    out[..., 1] *= np.where(raster.handedness < 0, -1.0, 1.0)
    length = np.linalg.norm(out, axis=-1, keepdims=True)
    return out / np.maximum(length, 1e-12)


def dilate_to_uncovered(image: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """Fill texels outside ``covered`` with the nearest covered texel's value, so that
    bilinear lookups near UV island borders do not blend in undefined values."""
    from scipy.ndimage import distance_transform_edt

    if covered.all() or not covered.any():
        return image
    _, (rows, cols) = distance_transform_edt(~covered, return_indices=True)
    return image[rows, cols]


def _check_subject(mesh: MeshData, maps: SkinMaps) -> None:
    if not isinstance(mesh, MeshData):
        raise RenderInputError(f"mesh must be a MeshData, got {type(mesh).__name__}")
    try:
        mesh.validate(require_uv=True)
    except ValueError as err:
        raise RenderInputError(str(err)) from err
    maps.validate()


def _check_lighting(envmap: np.ndarray, exposure: float) -> None:
    try:
        validate_envmap(envmap, source="envmap")
    except ValueError as err:
        raise RenderInputError(str(err)) from err
    if not (np.isfinite(exposure) and exposure > 0):
        raise RenderInputError(f"exposure must be a positive finite factor, got {exposure}")


def check_inputs(mesh: MeshData, maps: SkinMaps, envmap: np.ndarray, exposure: float) -> None:
    _check_subject(mesh, maps)
    _check_lighting(envmap, exposure)


def _scene_textures(maps: SkinMaps, raster: UVRaster) -> dict[str, np.ndarray]:
    """The maps as the scene holds them: dilated past the UV islands, normals in Mitsuba's
    shading frame, both albedos doubled for the 1/2 blend (see :mod:`datagen.scene`)."""
    covered = raster.covered
    return {
        "diffuse": dilate_to_uncovered(maps.diffuse_albedo, covered),
        "specular": dilate_to_uncovered(maps.specular_albedo, covered),
        "normals": dilate_to_uncovered(to_mitsuba_tangent_space(maps.normals, raster), covered),
    }


def _uses_normalmap(maps: SkinMaps) -> bool:
    """False for flat maps (all (0, 0, 1)): the scene then skips the normal-map adapter."""
    n = maps.normals
    return not (np.allclose(n[..., :2], 0.0) and np.allclose(n[..., 2], 1.0))


def _texture_keys(normalmap: bool, textures: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    prefix = "face.bsdf.nested_bsdf." if normalmap else "face.bsdf."
    keys = {
        prefix + "bsdf_0.reflectance.data": 2.0 * textures["diffuse"],
        prefix + "bsdf_1.specular_reflectance.data": 2.0 * np.repeat(textures["specular"], 3, -1),
    }
    if normalmap:
        keys["face.bsdf.normalmap.data"] = (textures["normals"] + 1.0) * 0.5
    return keys


def _flat(params, key: str, value: np.ndarray):
    return type(params[key])(np.ascontiguousarray(value, np.float32).ravel())


def build_face_scene(
    mi,
    mesh: MeshData,
    maps: SkinMaps,
    raster: UVRaster,
    envmap: np.ndarray,
    rotation_deg: float,
    exposure: float,
    max_depth: int,
    roughness: float,
    sensor: dict | None = None,
):
    """Load the Mitsuba scene of a face; shared by the UV and the camera renderer."""
    textures = _scene_textures(maps, raster)
    normals = textures["normals"] if _uses_normalmap(maps) else None
    bsdf = skin_bsdf(mi, textures["diffuse"], textures["specular"], normals, roughness)
    shape = mitsuba_mesh(mi, mesh, bsdf)
    emitter = envmap_emitter(mi, envmap, rotation_deg, exposure)
    return mi.load_dict(scene_dict(shape, emitter, path_integrator(max_depth), sensor))


_INTERIOR = 1e-3  # barycentric pull towards the centroid: rays must not hit edges exactly


def _ray_targets(mesh: MeshData, raster: UVRaster, idx: np.ndarray) -> np.ndarray:
    """Surface points of the texels, pulled a hair into their triangle's interior.

    A texel centre can lie exactly on a triangle edge or vertex (e.g. when the UV grid and
    the mesh tessellation align), and a ray aimed exactly at an edge may slip through the
    crack between two triangles and hit the far side of the mesh.
    """
    bary = raster.barycentric.reshape(-1, 3)[idx] * (1.0 - _INTERIOR) + _INTERIOR / 3.0
    corners = mesh.faces[raster.triangle.reshape(-1)[idx]]
    return np.einsum("nk,nkc->nc", bary, mesh.vertices[corners].astype(np.float64))


def _view_directions(
    raster: UVRaster, idx: np.ndarray, target: np.ndarray, settings: BakeSettings
) -> np.ndarray:
    if settings.view == "normal":
        return raster.normal.reshape(-1, 3)[idx].astype(np.float64)
    d = np.asarray(settings.camera_position, np.float64)[None] - target
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-30)


class UVBaker:
    """A loaded face scene that bakes repeatedly, with lighting and subject swapped in place.

    Keeping one Mitsuba scene and updating its parameters (``mi.traverse``) lets drjit reuse
    its compiled kernels between bakes instead of compiling a path tracer per call; a dataset
    renders many subjects with one baker. Same-sized inputs are updated in place, others
    rebuild the scene.
    """

    def __init__(
        self,
        mesh: MeshData,
        maps: SkinMaps,
        envmap: np.ndarray,
        *,
        rotation_deg: float = 0.0,
        exposure: float = 1.0,
        raster: UVRaster | None = None,
        max_depth: int = 4,
        roughness: float = SKIN_ROUGHNESS,
    ) -> None:
        self.mi = load_mitsuba()
        self.max_depth, self.roughness = max_depth, roughness
        self.scene = None
        self.set_subject(mesh, maps, raster)
        self.set_lighting(envmap, rotation_deg, exposure)

    def set_subject(self, mesh: MeshData, maps: SkinMaps, raster: UVRaster | None = None) -> None:
        """Swap the face: mesh, maps and (optionally) its precomputed raster."""
        _check_subject(mesh, maps)
        h, w = maps.shape
        if raster is None:
            raster = rasterize_uv(mesh, (h, w))
        elif raster.shape != (h, w):
            raise RenderInputError(f"raster is {raster.shape} but the maps are {(h, w)}")
        same = (
            self.scene is not None
            and mesh.faces.shape == self.mesh.faces.shape
            and np.array_equal(mesh.faces, self.mesh.faces)
            and len(mesh.vertices) == len(self.mesh.vertices)
            and maps.shape == self.maps.shape
            and _uses_normalmap(maps) == self._normalmap
        )
        self.mesh, self.maps, self.raster = mesh, maps, raster
        if not same:
            self.scene = None  # rebuilt with the lighting
            return
        params = self.params
        textures = _scene_textures(maps, raster)
        params["face.vertex_positions"] = _flat(params, "face.vertex_positions", mesh.vertices)
        params["face.vertex_normals"] = _flat(params, "face.vertex_normals", mesh.normals)
        uv = np.stack([mesh.uv[:, 0], 1.0 - mesh.uv[:, 1]], -1)
        params["face.vertex_texcoords"] = _flat(params, "face.vertex_texcoords", uv)
        for key, value in _texture_keys(self._normalmap, textures).items():
            params[key] = self.mi.TensorXf(np.ascontiguousarray(value, np.float32))
        params.update()

    def set_lighting(self, envmap: np.ndarray, rotation_deg: float = 0.0, exposure: float = 1.0):
        """Swap the environment map, its rotation about +Y and its exposure factor."""
        _check_lighting(envmap, exposure)
        if self.scene is None or np.shape(envmap) != self._env_shape:
            self._build(envmap)
        # Always set through the parameters, even after a rebuild: a transform loaded with the
        # scene and one set here differ in the last bits, and bakes must not depend on history.
        import drjit as dr

        mi, params = self.mi, self.params
        rows = to_mitsuba_rows(envmap)
        # Mitsuba stores the map with one halo column on each side (last, ..., first).
        padded = np.concatenate([rows[:, -1:], rows, rows[:, :1]], axis=1)
        params["light.data"] = mi.TensorXf(np.ascontiguousarray(padded, np.float32))
        # Opaque values: literals would be compiled into the kernel, one kernel per sample.
        scale = mi.Float(float(exposure))
        to_world = mi.AffineTransform4f(
            mi.ScalarTransform4f().rotate([0.0, 1.0, 0.0], float(rotation_deg))
        )
        dr.make_opaque(scale, to_world)
        params["light.scale"] = scale
        params["light.to_world"] = to_world
        params.update()

    def _build(self, envmap: np.ndarray) -> None:
        self.scene = build_face_scene(
            self.mi, self.mesh, self.maps, self.raster, envmap, 0.0, 1.0, self.max_depth,
            self.roughness,
        )  # fmt: skip
        self.params = self.mi.traverse(self.scene)
        self._env_shape = np.shape(envmap)
        self._normalmap = _uses_normalmap(self.maps)

    def bake(self, settings: BakeSettings | None = None) -> np.ndarray:
        """Outgoing radiance of every face-region texel: (H, W, 3) linear float32, 0 elsewhere."""
        settings = settings or BakeSettings(max_depth=self.max_depth, roughness=self.roughness)
        settings.validate()
        if (settings.max_depth, settings.roughness) != (self.max_depth, self.roughness):
            raise RenderInputError(
                f"this baker's scene has max_depth={self.max_depth} and roughness="
                f"{self.roughness}; settings ask for {settings.max_depth} and {settings.roughness}"
            )
        h, w = self.maps.shape
        idx = np.flatnonzero(self.raster.face_mask)
        out = np.zeros((h * w, 3), np.float32)
        if len(idx):
            out[idx] = _trace_texels(self.mi, self.scene, self.mesh, self.raster, idx, settings)
        return out.reshape(h, w, 3)


def render_uv(
    mesh: MeshData,
    maps: SkinMaps,
    envmap: np.ndarray,
    *,
    rotation_deg: float = 0.0,
    exposure: float = 1.0,
    settings: BakeSettings | None = None,
    raster: UVRaster | None = None,
) -> np.ndarray:
    """Outgoing radiance of every face-region texel: (H, W, 3) linear float32, 0 elsewhere.

    mesh: with UVs; maps: the face's reflectance maps (size H x W); envmap: (h, 2h, 3) linear
    lat-long radiance (Mitsuba convention, see :mod:`envmaps.latlong`), rotated about +Y by
    ``rotation_deg`` and multiplied by ``exposure``. ``raster`` may be passed to reuse one.
    For many bakes of similar scenes, keep a :class:`UVBaker` instead.
    """
    settings = settings or BakeSettings()
    settings.validate()
    baker = UVBaker(
        mesh, maps, envmap, rotation_deg=rotation_deg, exposure=exposure, raster=raster,
        max_depth=settings.max_depth, roughness=settings.roughness,
    )  # fmt: skip
    return baker.bake(settings)


def _trace_texels(
    mi, scene, mesh: MeshData, raster: UVRaster, idx: np.ndarray, settings: BakeSettings
) -> np.ndarray:
    import drjit as dr

    n = len(idx)
    offset = settings.ray_offset * max(float(np.linalg.norm(np.ptp(mesh.vertices, 0))), 1e-6)
    target = _ray_targets(mesh, raster, idx)
    direction = _view_directions(raster, idx, target, settings)
    origin = target + offset * direction
    origin_dr = mi.Point3f(*(np.ascontiguousarray(origin[:, k], np.float32) for k in range(3)))
    dir_dr = mi.Vector3f(*(np.ascontiguousarray(-direction[:, k], np.float32) for k in range(3)))
    integrator = scene.integrator()
    total = np.zeros((n, 3), np.float64)
    per_pass = max(1, settings.max_lanes // n)
    done = 0
    pass_index = 0
    while done < settings.spp:
        k = min(per_pass, settings.spp - done)
        lanes = n * k
        texel = dr.arange(mi.UInt32, lanes) % n
        ray = mi.RayDifferential3f(
            dr.gather(mi.Point3f, origin_dr, texel), dr.gather(mi.Vector3f, dir_dr, texel)
        )
        sampler = mi.load_dict({"type": "independent"})
        pass_seed = np.random.SeedSequence([settings.seed, pass_index]).generate_state(1)[0]
        # An opaque seed: a literal would be baked into the kernel and force a recompile.
        sampler.seed(dr.opaque(mi.UInt32, int(pass_seed)), lanes)
        radiance, _, _ = integrator.sample(scene, sampler, ray)
        # Per-texel sums in a fixed order (deterministic, unlike an atomic scatter-add): make
        # the samples of each texel contiguous with one gather, then sum blocks of k.
        dr.eval(radiance)  # one path-tracing kernel, before the reordering gather
        j = dr.arange(mi.UInt32, lanes)
        by_texel = dr.gather(mi.Color3f, radiance, (j % k) * n + j // k)
        total += np.asarray(dr.block_sum(by_texel, k), dtype=np.float64).T
        done += k
        pass_index += 1
    return (total / settings.spp).astype(np.float32)
