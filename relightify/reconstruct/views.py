"""Views of a reconstruction: the fitted mesh's buffers in a photo, textured views, relit
renders, and cameras turned about the head.

A "textured view" shows the completed texture T as it is (T is the face's appearance under
the photo's light, so it needs no shading): one ray per pixel centre finds the mesh's UV there
(Mitsuba's ray intersection, :func:`datagen.camera.ray_buffers`) and the texture is sampled
bilinearly. A "relit render" is Mitsuba's path tracer on the reflectance maps (Ad, As, N) under
an environment map (:func:`datagen.camera.render_camera`), camera-encoded as T is.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datagen.camera import Camera, CameraRender, ray_buffers
from datagen.mesh import MeshData
from datagen.scene import mitsuba_mesh
from mitsuba_backend import load_mitsuba
from relightify.reconstruct.unwrap import bilinear
from uvmaps.conventions import camera_encode, decode_normals, srgb_to_linear

__all__ = [
    "HOLE_GREY",
    "geometry_buffers",
    "paint_holes",
    "relit_render",
    "square_camera",
    "textured_view",
    "turned_camera",
]

HOLE_GREY = 0.03
"""Grey level of the see-through holes (:func:`paint_holes`) in views without a photo behind
the face: the mesh has no eyeballs, mouth interior or nostril walls (the model's face region
leaves those triangles out), so a dark cavity stands in for them instead of the background
seen through the head."""


def paint_holes(image: np.ndarray, covered: np.ndarray, level: float = HOLE_GREY) -> np.ndarray:
    """A copy of ``image`` (H, W, C) whose pixels of the holes of the ``covered`` (H, W) mask
    (uncovered pixels that the covered ones enclose: eye sockets, mouth, nostrils seen through
    the face) are ``level``; pixels outside the silhouette are kept."""
    from scipy.ndimage import binary_fill_holes

    holes = binary_fill_holes(covered) & ~covered
    out = np.array(image, copy=True)
    out[holes] = level
    return out


def geometry_buffers(mesh: MeshData, camera: Camera, image: np.ndarray | None = None):
    """The mesh's per-pixel triangle, UV and depth through ``camera`` (one ray per pixel
    centre), as a :class:`datagen.camera.CameraRender` holding ``image`` (the photo)."""
    mi = load_mitsuba()
    scene = mi.load_dict({"type": "scene", "face": mitsuba_mesh(mi, mesh), "sensor":
                          camera.sensor(1)})  # fmt: skip
    triangle, uv, depth = ray_buffers(mi, scene, camera)
    if image is None:
        image = np.zeros((camera.height, camera.width, 3), np.float32)
    return CameraRender(image, triangle, uv, depth)


def textured_view(
    mesh: MeshData,
    texture: np.ndarray,
    camera: Camera,
    background: np.ndarray | float = 1.0,
    holes: float | None = None,
) -> np.ndarray:
    """The mesh with ``texture`` (R, R, C) in [0, 1] (row 0 at v = 1) seen through ``camera``,
    over ``background`` (an (H, W, C) image, or a grey level): (H, W, C) float32. The holes
    through the face show the background, or with ``holes`` that grey level
    (:func:`paint_holes`)."""
    buffers = geometry_buffers(mesh, camera)
    h, w = buffers.triangle.shape
    res_y, res_x = texture.shape[:2]
    covered = buffers.covered
    uv = buffers.uv[covered].astype(np.float64)
    colours = bilinear(texture.astype(np.float64), uv[:, 0] * res_x, (1.0 - uv[:, 1]) * res_y)
    if np.isscalar(background):
        out = np.full((h, w, texture.shape[2]), float(background), np.float32)
    else:
        out = np.array(background, np.float32, copy=True)
    out[covered] = colours
    return out if holes is None else paint_holes(out, covered, holes)


def turned_camera(camera: Camera, centre: np.ndarray, yaw_deg: float) -> Camera:
    """``camera`` after the head turns by ``yaw_deg`` about the model's vertical axis (+Y)
    through ``centre`` (world points X seen as Ry (X - c) + c); the camera keeps its image."""
    a = np.radians(yaw_deg)
    ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    R, t, c = (np.asarray(v, np.float64) for v in (camera.R, camera.t, centre))
    return Camera(np.asarray(camera.K), R @ ry, R @ (c - ry @ c) + t, camera.width,
                  camera.height)  # fmt: skip


def square_camera(camera, centre: np.ndarray, size: int, radius: float, margin: float = 1.1):
    """A size x size camera at the fitted camera's orientation and distance, aimed at the
    head's ``centre``, its field of view the cone that holds the sphere of ``radius`` (the
    mesh's farthest vertex from the centre) with ``margin``: the head fills the frame at any
    photo's distance (the photo's perspective is kept)."""
    R = np.asarray(camera.R, np.float64)
    eye = camera.centre
    distance = float(np.linalg.norm(centre - eye))
    new_eye = centre - R[2] * distance
    half = np.arcsin(min(margin * radius / max(distance, 1e-9), 0.99))
    fx = 0.5 * size / np.tan(half)
    K = np.array([[fx, 0, size / 2], [0, fx, size / 2], [0, 0, 1]])
    return Camera(K, R, -R @ new_eye, size, size)


def relit_render(
    mesh,
    maps: dict,
    camera,
    envmap_name: str,
    spp: int,
    background: np.ndarray | None = None,
    holes: float | None = None,
) -> np.ndarray:
    """Mitsuba's render of the reflectance maps under a shipped map (``envmap_name``: its name,
    or the path of any map file; normalised to mean radiance 1, as the dataset's maps are)
    from ``camera``, camera-encoded as the texture is: (H, W, 3) in [0, 1]; with
    ``background`` (an (H, W, 3) image in [0, 1]), the face is composited over it instead of
    over the environment. The holes through the face (eye
    sockets, mouth, nostrils) show what is behind, or with ``holes`` that grey level
    (:func:`paint_holes`)."""
    from datagen.camera import render_camera
    from datagen.uv_bake import SkinMaps
    from envmaps import DEFAULT_FOLDER, normalise_exposure, read_envmap

    skin = SkinMaps(
        srgb_to_linear(maps["diffuse_albedo"]).astype(np.float32),
        maps["specular_albedo"].astype(np.float32),
        decode_normals(maps["normals"]).astype(np.float32),
    )
    path = Path(envmap_name)
    if not (path.suffix and path.is_file()):  # a shipped map's name
        path = DEFAULT_FOLDER / f"{envmap_name}.exr"
    env = normalise_exposure(read_envmap(path))
    render = render_camera(mesh, skin, env, camera, spp=spp)
    image = camera_encode(render.image)
    if background is not None:
        image = np.where(render.covered[..., None], image, background)
    if holes is None:
        return image
    return paint_holes(image, render.covered, holes)
