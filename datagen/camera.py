"""Perspective camera renders of the same face scene, with triangle, UV and depth buffers.

Cameras are OpenCV-style: intrinsics ``K`` (pixels, principal point ``(cx, cy)``), and a world
to camera pose ``x_cam = R @ x_world + t`` with x right, y down and z forward. Mitsuba's
``perspective`` sensor takes the horizontal field of view from ``fx`` (``fov_axis="x"``), the
principal point as offsets ``((W/2 - cx) / W, (H/2 - cy) / H)`` of the image size, and the pose
as ``look_at(C, C + R[2], -R[1])`` with the camera centre ``C = -R^T t``.

The buffers come from one ray per pixel centre traced with ``scene.ray_intersect`` (not from the
``aov`` integrator, which reports triangle 0 for misses and averages indices across samples):
``triangle`` is -1 and ``depth`` is +inf where the ray misses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.mesh import MeshData
from datagen.scene import SKIN_ROUGHNESS
from datagen.uv_bake import SkinMaps, build_face_scene, check_inputs
from datagen.uv_raster import rasterize_uv
from mitsuba_backend import load_mitsuba

__all__ = ["Camera", "CameraRender", "ray_buffers", "render_camera"]


@dataclass
class Camera:
    """K (3, 3) pixels; R (3, 3) and t (3,) world -> camera (OpenCV axes); image size in pixels."""

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    @property
    def centre(self) -> np.ndarray:
        """Camera centre in world coordinates, (3,)."""
        return -np.asarray(self.R).T @ np.asarray(self.t)

    @classmethod
    def look_at(
        cls,
        eye: tuple[float, float, float],
        target: tuple[float, float, float] = (0.0, 0.0, 0.0),
        up: tuple[float, float, float] = (0.0, 1.0, 0.0),
        fov_x_deg: float = 20.0,
        width: int = 256,
        height: int = 256,
    ) -> Camera:
        eye_, target_, up_ = (np.asarray(v, np.float64) for v in (eye, target, up))
        if not (np.isfinite(eye_).all() and np.isfinite(target_).all()):
            raise ValueError(f"camera eye {tuple(eye_)} and target must be finite")
        if np.linalg.norm(target_ - eye_) < 1e-9:
            raise ValueError(f"camera eye {tuple(eye_)} is at its target: no view direction")
        z = target_ - eye_
        z /= np.linalg.norm(z)
        x = np.cross(z, up_)  # OpenCV: x right = forward x up
        x /= np.linalg.norm(x)
        y = np.cross(z, x)  # y down
        R = np.stack([x, y, z])
        fx = 0.5 * width / np.tan(np.radians(fov_x_deg) / 2)
        K = np.array([[fx, 0, width / 2], [0, fx, height / 2], [0, 0, 1]])
        return cls(K, R, -R @ eye_, width, height)

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) -> pixel coordinates (N, 2) (pixel centres at integer + 0.5)."""
        cam = points @ np.asarray(self.R).T + np.asarray(self.t)
        uvw = cam @ np.asarray(self.K).T
        return uvw[:, :2] / uvw[:, 2:3]

    def project_with_depth(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> pixel coordinates (N, 2) as :meth:`project`, and their depths
        (N,): z in the camera frame, metres (the ``depth`` buffer of :func:`render_camera`)."""
        cam = np.asarray(points, np.float64) @ np.asarray(self.R).T + np.asarray(self.t)
        uvw = cam @ np.asarray(self.K).T
        return uvw[:, :2] / uvw[:, 2:3], cam[:, 2]

    def ray_directions(self, pixels: np.ndarray) -> np.ndarray:
        """Unit world-space directions (N, 3) of the rays from :attr:`centre` through
        continuous pixel positions (N, 2) (x right, y down; pixel (i, j) has its centre at
        (i + 0.5, j + 0.5)), the inverse of :meth:`project`."""
        p = np.asarray(pixels, np.float64)
        homogeneous = np.concatenate([p, np.ones((len(p), 1))], axis=1)
        cam = np.linalg.solve(np.asarray(self.K, np.float64), homogeneous.T).T
        world = cam @ np.asarray(self.R, np.float64)  # R^T applied to each row
        return world / np.linalg.norm(world, axis=1, keepdims=True)

    @property
    def fov_x_deg(self) -> float:
        """Horizontal field of view in degrees, from ``fx`` and the image width."""
        return float(np.degrees(2 * np.arctan(0.5 * self.width / np.asarray(self.K)[0, 0])))

    def to_world(self, mi):
        """Mitsuba's camera-to-world ``look_at`` transform of this pose (see the module)."""
        R, c = np.asarray(self.R, np.float64), self.centre
        return mi.ScalarTransform4f().look_at(
            origin=c.tolist(), target=(c + R[2]).tolist(), up=(-R[1]).tolist()
        )

    def sensor(self, spp: int) -> dict:
        """Mitsuba ``perspective`` sensor dict (box pixel filter, so a pixel is its mean)."""
        mi = load_mitsuba()
        K = np.asarray(self.K, np.float64)
        return {
            "type": "perspective",
            "fov_axis": "x",
            "fov": self.fov_x_deg,
            "principal_point_offset_x": float((self.width / 2 - K[0, 2]) / self.width),
            "principal_point_offset_y": float((self.height / 2 - K[1, 2]) / self.height),
            "near_clip": 1e-3,
            "far_clip": 1e3,
            "to_world": self.to_world(mi),
            "film": {
                "type": "hdrfilm",
                "width": int(self.width),
                "height": int(self.height),
                "rfilter": {"type": "box"},
                "pixel_format": "rgb",
            },
            "sampler": {"type": "independent", "sample_count": int(spp)},
        }


@dataclass
class CameraRender:
    """image (H, W, 3) linear radiance; triangle (H, W) int (-1: miss); uv (H, W, 2) OpenGL
    style texture coordinates; depth (H, W) z in the camera frame, metres (+inf: miss)."""

    image: np.ndarray
    triangle: np.ndarray
    uv: np.ndarray
    depth: np.ndarray

    @property
    def covered(self) -> np.ndarray:
        return self.triangle >= 0


def render_camera(
    mesh: MeshData,
    maps: SkinMaps,
    envmap: np.ndarray,
    camera: Camera,
    *,
    spp: int = 64,
    max_depth: int = 4,
    rotation_deg: float = 0.0,
    exposure: float = 1.0,
    roughness: float | None = None,
    seed: int = 0,
) -> CameraRender:
    """Render the face scene through ``camera`` with Mitsuba's path tracer, plus buffers."""
    check_inputs(mesh, maps, envmap, exposure)
    mi = load_mitsuba()
    raster = rasterize_uv(mesh, maps.shape)
    scene = build_face_scene(
        mi,
        mesh,
        maps,
        raster,
        envmap,
        rotation_deg,
        exposure,
        max_depth,
        SKIN_ROUGHNESS if roughness is None else roughness,
        camera.sensor(spp),
    )
    image = np.asarray(mi.render(scene, spp=spp, seed=seed), dtype=np.float32)[..., :3]
    triangle, uv, depth = ray_buffers(mi, scene, camera)
    return CameraRender(image, triangle, uv, depth)


def ray_buffers(mi, scene, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(triangle, uv, depth) of one ray per pixel centre of the scene's sensor (see module)."""
    import drjit as dr

    w, h = camera.width, camera.height
    sensor = scene.sensors()[0]
    cols, rows = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)
    pos = mi.Point2f(cols.ravel().astype(np.float32), rows.ravel().astype(np.float32))
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    si = scene.ray_intersect(ray)
    valid = np.asarray(si.is_valid())
    prim = np.asarray(si.prim_index).astype(np.int64)
    uv_mi = np.asarray(si.uv).T  # (N, 2), Mitsuba's (u, 1 - v)
    hit = np.asarray(si.p).T
    dr.eval()
    R, t = np.asarray(camera.R), np.asarray(camera.t)
    z = hit @ R[2] + t[2]
    triangle = np.where(valid, prim, -1).reshape(h, w)
    uv = np.where(valid[:, None], np.stack([uv_mi[:, 0], 1.0 - uv_mi[:, 1]], -1), 0.0)
    depth = np.where(valid, z, np.inf).reshape(h, w)
    return triangle, uv.reshape(h, w, 2).astype(np.float32), depth.astype(np.float32)
