"""The 68-point iBUG landmark map of a face model, found by running dlib on a render of it.

The mean face is rendered with Mitsuba through a frontal :class:`datagen.camera.Camera`
(diffuse skin, a constant sky and a directional key light for shading cues; the scene comes
from :mod:`datagen.scene`'s builders), dlib's HOG detector and 68-point shape predictor
(:mod:`datagen.face_detect`) find the landmarks in the render, and each landmark becomes the
nearest vertex of the triangle that the pixel's camera ray hits. Left/right pairs of the iBUG
scheme are made mirror images of each other through the model's vertex mirror map, and midline
points are snapped to midline vertices. Pixel coordinates are continuous (pixel centres at
+0.5), as :meth:`datagen.camera.Camera.project` and ``ray_directions`` use them.

A build step of :mod:`datagen.build_face_model`, not imported by any runtime module. Needs
Mitsuba (through :func:`mitsuba_backend.load_mitsuba`) and the ``faces`` extra (``dlib-bin``,
``face-recognition-models``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datagen.camera import Camera
from datagen.face_detect import LandmarkError, detect_landmarks
from datagen.mesh import MeshData
from datagen.scene import diffuse_bsdf, directional_light_scene, mitsuba_mesh, perspective_sensor

__all__ = [
    "IBUG68_MIRROR",
    "LandmarkError",
    "LandmarkFit",
    "detect_landmarks",
    "fit_landmark_vertices",
    "frontal_camera",
    "landmark_scene_dict",
    "render_landmark_image",
]

# Mirror partner of each iBUG-68 point (0-based): jaw 0-16, brows 17-26, nose 27-35, eyes
# 36-47, mouth 48-67, as in the 300-W annotation scheme (Sagonas et al., 2013).
_JAW = [16, 15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0]
_BROWS = [26, 25, 24, 23, 22, 21, 20, 19, 18, 17]
_NOSE = [27, 28, 29, 30, 35, 34, 33, 32, 31]
_EYES = [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]
_MOUTH = [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55, 64, 63, 62, 61, 60, 67, 66, 65]
IBUG68_MIRROR = np.array([*_JAW, *_BROWS, *_NOSE, *_EYES, *_MOUTH])
SKIN_ALBEDO = (0.62, 0.45, 0.36)  # linear RGB, a light-medium skin tone


def frontal_camera(
    mesh_vertices: np.ndarray, size: int = 512, fov_x_deg: float = 25.0, fill: float = 0.75
) -> Camera:
    """A camera on the +Z axis looking at the face (vertices (V, 3), +Y up, facing +Z).

    It aims at the middle of the front of the head and stands back far enough that the
    head's height fills ``fill`` of the image (``size`` x ``size`` pixels).
    """
    v = np.asarray(mesh_vertices, float)
    front = v[v[:, 2] > np.percentile(v[:, 2], 50)]
    centre = np.array([0.0, 0.5 * (front[:, 1].min() + front[:, 1].max()), 0.0])
    half_height = 0.5 * (v[:, 1].max() - v[:, 1].min())
    distance = half_height / (fill * np.tan(0.5 * np.radians(fov_x_deg))) + v[:, 2].max()
    position = (0.0, float(centre[1]), float(distance))
    target = tuple(float(c) for c in centre)
    return Camera.look_at(position, target, fov_x_deg=fov_x_deg, width=size, height=size)


# ----------------------------------------------------------------------------- rendering


def landmark_scene_dict(mi, mesh: MeshData, camera: Camera, spp: int = 32) -> dict:
    """The Mitsuba scene of a landmark render: the mesh, a diffuse skin BSDF, a constant sky
    and a directional key light from the upper left front, seen by ``camera``."""
    K = np.asarray(camera.K, np.float64)
    sensor = perspective_sensor(
        camera.to_world(mi),
        camera.fov_x_deg,
        camera.width,
        camera.height,
        spp,
        principal_point_offset=(
            (camera.width / 2 - K[0, 2]) / camera.width,
            (camera.height / 2 - K[1, 2]) / camera.height,
        ),
        seed=0,
    )
    shape = mitsuba_mesh(mi, mesh, diffuse_bsdf(SKIN_ALBEDO), texcoords=False)
    return directional_light_scene(
        shape,
        sensor,
        sky_radiance=0.35,
        light_direction=(0.35, -0.45, -1.0),  # light travels down, to the right and back
        light_irradiance=2.2,
        max_depth=3,
    )


def render_landmark_image(mesh: MeshData, camera: Camera, spp: int = 32):
    """Render ``mesh``: returns (sRGB uint8 image (H, W, 3), the loaded Mitsuba scene)."""
    from mitsuba_backend import load_mitsuba
    from uvmaps.conventions import linear_to_srgb

    mi = load_mitsuba()
    scene = mi.load_dict(landmark_scene_dict(mi, mesh, camera, spp))
    linear = np.asarray(mi.render(scene), np.float32)[..., :3]
    image = np.round(255 * linear_to_srgb(linear)).astype(np.uint8)
    return image, scene


# ----------------------------------------------------------------------------- vertex map


@dataclass
class LandmarkFit:
    """vertices (68,) indices; detected (68, 2) dlib pixels; projected (68, 2) pixels of the
    chosen vertices; errors_px (68,) distances between the two; score of the detection."""

    vertices: np.ndarray
    detected: np.ndarray
    projected: np.ndarray
    errors_px: np.ndarray
    score: float
    camera: Camera
    image: np.ndarray = field(repr=False)


def _cast(mi, scene, origin: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, ...]:
    """Hit triangle index (N,; -1 for a miss), hit points (N, 3) and distances (N,)."""
    n = len(directions)
    o = np.broadcast_to(np.asarray(origin, np.float32), (n, 3))
    ray = mi.Ray3f(
        mi.Point3f(*(mi.Float(o[:, k]) for k in range(3))),
        mi.Vector3f(*(mi.Float(directions[:, k].astype(np.float32)) for k in range(3))),
    )
    si = scene.ray_intersect(ray)
    valid = np.asarray(si.is_valid(), bool)
    prim = np.where(valid, np.asarray(si.prim_index, np.int64), -1)
    return prim, np.asarray(si.p).T.reshape(n, 3), np.where(valid, np.asarray(si.t), np.inf)


def _visible_vertices(mi, scene, camera: Camera, vertices: np.ndarray) -> np.ndarray:
    """(V,) bool: vertices that the camera sees (the first hit along their ray is them)."""
    offset = vertices - camera.centre
    distance = np.linalg.norm(offset, axis=1)
    _, _, t = _cast(mi, scene, camera.centre, offset / distance[:, None])
    return t >= distance - 1e-4


def _vertex_at_pixels(mi, scene, camera, mesh: MeshData, pixels: np.ndarray) -> np.ndarray:
    """For each pixel (N, 2): the vertex of the hit triangle nearest to the hit point."""
    prim, hit, _ = _cast(mi, scene, camera.centre, camera.ray_directions(pixels))
    if (prim < 0).any():
        raise LandmarkError(f"{int((prim < 0).sum())} landmark rays miss the mesh")
    corners = mesh.faces[prim]
    distance = np.linalg.norm(mesh.vertices[corners] - hit[:, None], axis=2)
    return corners[np.arange(len(prim)), distance.argmin(axis=1)]


def symmetric_landmark_vertices(
    mi, scene, camera: Camera, mesh: MeshData, mirror: np.ndarray, detected: np.ndarray
) -> np.ndarray:
    """Landmark vertices (68,) consistent with the mirror map.

    For a left/right pair the pixel is the average of one point and its partner reflected
    about the image centre column (the midline's image on a frontal camera at x = 0); the
    partner gets the mirror vertex. Midline points keep their row, move to the centre column
    and take the nearest visible midline vertex.
    """
    reflect = detected[IBUG68_MIRROR].copy()
    reflect[:, 0] = camera.width - reflect[:, 0]
    pixels = 0.5 * (detected + reflect)
    out = _vertex_at_pixels(mi, scene, camera, mesh, pixels)
    pair = IBUG68_MIRROR != np.arange(68)
    first = pair & (np.arange(68) < IBUG68_MIRROR)
    out[IBUG68_MIRROR[first]] = mirror[out[first]]
    midline = np.flatnonzero(mirror == np.arange(len(mirror)))
    midline = midline[_visible_vertices(mi, scene, camera, mesh.vertices[midline])]
    for k in np.flatnonzero(~pair):
        hit = mesh.vertices[out[k]]
        out[k] = midline[np.linalg.norm(mesh.vertices[midline] - hit, axis=1).argmin()]
    return out


def fit_landmark_vertices(model, size: int = 512, spp: int = 32) -> LandmarkFit:
    """The iBUG-68 vertex map of a :class:`~datagen.face_model.FaceModel` (its mean face).

    Needs the model's ``mirror_vertex`` for the left/right consistency; without it each
    landmark keeps its own nearest vertex.
    """
    from mitsuba_backend import load_mitsuba

    mi = load_mitsuba()
    uv = model.uv if model.uv is not None else np.zeros((model.n_vertices, 2))  # unused here
    mesh = MeshData(model.mean_vertices, model.faces, uv, name="mean face")
    camera = frontal_camera(mesh.vertices, size=size)
    image, scene = render_landmark_image(mesh, camera, spp)
    detected, score = detect_landmarks(image)
    if model.mirror_vertex is None:
        vertices = _vertex_at_pixels(mi, scene, camera, mesh, detected)
    else:
        vertices = symmetric_landmark_vertices(
            mi, scene, camera, mesh, model.mirror_vertex, detected
        )
    projected = camera.project(mesh.vertices[vertices])
    errors = np.linalg.norm(projected - detected, axis=1)
    return LandmarkFit(vertices, detected, projected, errors, score, camera, image)
