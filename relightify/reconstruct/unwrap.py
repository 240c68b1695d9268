"""Image-to-UV unwrap: every texel of the UV layout projected into a photo through a mesh
that stands in it (the true one in the evaluation, the fitted one in a reconstruction).

Visibility is decided per texel (the OSTeC-like test): on the layout's face region, the
interpolated normal facing the camera with a cosine of at least ``min_cos`` (0.4 by default),
the 2 x 2 photo pixels of its bilinear footprint all covered by the mesh, and its depth along
the camera axis within ``depth_tolerance`` metres of the mesh's depth buffer there (nothing in
front of it). Observed texels sample the photo bilinearly (pixel centres at +0.5).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from datagen.camera import Camera
    from datagen.uv_raster import UVRaster

__all__ = ["PhotoBuffers", "bilinear", "unwrap", "visible_points"]


class PhotoBuffers(Protocol):
    """A photo (H, W, 3) and, per pixel, the mesh's depth along the camera axis (+inf where it
    misses) and whether the mesh covers it: ``datagen.camera.CameraRender`` is one."""

    image: np.ndarray
    depth: np.ndarray

    @property
    def covered(self) -> np.ndarray: ...


def bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Sample (H, W, C) at continuous pixel coordinates (pixel centres at +0.5)."""
    h, w = image.shape[:2]
    fx, fy = x - 0.5, y - 0.5
    x0 = np.clip(np.floor(fx).astype(np.int64), 0, w - 2)
    y0 = np.clip(np.floor(fy).astype(np.int64), 0, h - 2)
    ax = np.clip(fx - x0, 0.0, 1.0)[..., None]
    ay = np.clip(fy - y0, 0.0, 1.0)[..., None]
    top = image[y0, x0] * (1 - ax) + image[y0, x0 + 1] * ax
    bottom = image[y0 + 1, x0] * (1 - ax) + image[y0 + 1, x0 + 1] * ax
    return top * (1 - ay) + bottom * ay


def visible_points(
    render: PhotoBuffers, camera: Camera, positions: np.ndarray, normals: np.ndarray,
    min_cos: float = 0.4, depth_tolerance: float = 0.004,
) -> np.ndarray:  # fmt: skip
    """Which surface points (N, 3) metres with unit normals (N, 3) the photo observes, by the
    tests of the module notes (facing, inside the image, 2 x 2 footprint covered, nothing in
    front): (N,) bool. ``render`` holds the mesh's buffers through ``camera``."""
    pos = np.asarray(positions, np.float64)
    view = camera.centre - pos
    view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-12)
    facing = (np.asarray(normals, np.float64) * view).sum(1) >= min_cos
    pix, z = camera.project_with_depth(pos)
    x, y = pix[:, 0], pix[:, 1]
    w, h = camera.width, camera.height
    inside = (x >= 1.0) & (x <= w - 1.0) & (y >= 1.0) & (y <= h - 1.0)
    xi = np.clip(np.floor(x - 0.5).astype(np.int64), 0, w - 2)
    yi = np.clip(np.floor(y - 0.5).astype(np.int64), 0, h - 2)
    covered = render.covered
    foot = covered[yi, xi] & covered[yi, xi + 1] & covered[yi + 1, xi] & covered[yi + 1, xi + 1]
    depth = render.depth
    near = np.minimum.reduce([depth[yi, xi], depth[yi, xi + 1], depth[yi + 1, xi],
                              depth[yi + 1, xi + 1]])  # fmt: skip
    return facing & inside & foot & (z <= near + depth_tolerance)


def unwrap(
    render: PhotoBuffers, camera: Camera, raster: UVRaster, min_cos: float = 0.4,
    depth_tolerance: float = 0.004,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """A photo with its buffers -> (radiance (H, W, 3) at the UV layout's texels, in the
    photo's own encoding, 0 where unobserved; observed (H, W) bool), by the tests of the
    module notes. ``raster``: ``datagen.uv_raster.rasterize_uv`` of the mesh that stands in
    the photo (positions in metres, unit normals)."""
    pos = raster.position.reshape(-1, 3).astype(np.float64)
    nrm = raster.normal.reshape(-1, 3).astype(np.float64)
    seen = visible_points(render, camera, pos, nrm, min_cos, depth_tolerance)
    observed = raster.face_mask.reshape(-1) & seen
    pix = camera.project(pos)
    radiance = bilinear(render.image, pix[:, 0], pix[:, 1])
    radiance = np.where(observed[:, None], radiance, 0.0)
    shape = raster.face_mask.shape
    return radiance.reshape(*shape, 3).astype(np.float32), observed.reshape(shape)
