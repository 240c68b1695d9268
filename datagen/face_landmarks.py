"""The 68-point iBUG landmark map of a face model, found by running dlib on a render of it.

The mean face is rendered with Mitsuba through a frontal pinhole camera (diffuse skin, a
constant sky and a directional key light for shading cues), dlib's HOG detector and 68-point
shape predictor find the landmarks in the render, and each landmark becomes the nearest vertex
of the triangle that the pixel's camera ray hits. Left/right pairs of the iBUG scheme are made
mirror images of each other through the model's vertex mirror map, and midline points are
snapped to midline vertices.

Needs Mitsuba (through :func:`mitsuba_backend.load_mitsuba`) and the ``faces`` extra
(``dlib-bin``, ``face-recognition-models``).
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datagen.mesh import MeshData

__all__ = [
    "IBUG68_MIRROR",
    "LandmarkError",
    "LandmarkFit",
    "PinholeCamera",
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


class LandmarkError(RuntimeError):
    """dlib found no face, or a tool it needs is missing."""


@dataclass(frozen=True)
class PinholeCamera:
    """A perspective camera as Mitsuba's ``perspective`` sensor with ``look_at``.

    Pixel coordinates are continuous: x to the right, y down, pixel (i, j) covers
    [i, i + 1] x [j, j + 1], so its centre is (i + 0.5, j + 0.5).
    """

    position: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov_x_deg: float = 25.0
    width: int = 512
    height: int = 512

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit vectors (right, up, forward) of the image in world space."""
        forward = np.subtract(self.target, self.position).astype(float)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, self.up)
        right /= np.linalg.norm(right)
        return right, np.cross(right, forward), forward

    @property
    def focal_px(self) -> float:
        return 0.5 * self.width / np.tan(0.5 * np.radians(self.fov_x_deg))

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) and depths along the view axis (N,) of points (N, 3)."""
        right, up, forward = self.frame()
        d = np.asarray(points, float) - np.asarray(self.position)
        depth = d @ forward
        x = 0.5 * self.width + self.focal_px * (d @ right) / depth
        y = 0.5 * self.height - self.focal_px * (d @ up) / depth
        return np.stack([x, y], axis=1), depth

    def ray_directions(self, pixels: np.ndarray) -> np.ndarray:
        """Unit world-space directions (N, 3) of the rays through pixel positions (N, 2)."""
        right, up, forward = self.frame()
        p = np.asarray(pixels, float)
        x = (p[:, 0] - 0.5 * self.width) / self.focal_px
        y = (0.5 * self.height - p[:, 1]) / self.focal_px
        d = forward + x[:, None] * right + y[:, None] * up
        return d / np.linalg.norm(d, axis=1, keepdims=True)


def frontal_camera(
    mesh_vertices: np.ndarray, size: int = 512, fov_x_deg: float = 25.0, fill: float = 0.75
) -> PinholeCamera:
    """A camera on the +Z axis looking at the face (vertices (V, 3), +Y up, facing +Z).

    It aims at the middle of the front of the head and stands back far enough that the
    head's height fills ``fill`` of the image.
    """
    v = np.asarray(mesh_vertices, float)
    front = v[v[:, 2] > np.percentile(v[:, 2], 50)]
    centre = np.array([0.0, 0.5 * (front[:, 1].min() + front[:, 1].max()), 0.0])
    half_height = 0.5 * (v[:, 1].max() - v[:, 1].min())
    distance = half_height / (fill * np.tan(0.5 * np.radians(fov_x_deg))) + v[:, 2].max()
    position = (0.0, float(centre[1]), float(distance))
    return PinholeCamera(
        position, tuple(float(c) for c in centre), fov_x_deg=fov_x_deg, width=size, height=size
    )


# ----------------------------------------------------------------------------- rendering


def mitsuba_mesh(mi, mesh: MeshData, bsdf: dict):
    """A ``mi.Mesh`` filled from numpy through ``mi.traverse`` (no UVs needed)."""
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    shape = mi.Mesh(
        mesh.name, len(mesh.vertices), len(mesh.faces), props=props, has_vertex_normals=True
    )
    params = mi.traverse(shape)
    params["vertex_positions"] = type(params["vertex_positions"])(mesh.vertices.ravel())
    params["faces"] = type(params["faces"])(mesh.faces.astype(np.uint32).ravel())
    params["vertex_normals"] = type(params["vertex_normals"])(mesh.normals.ravel())
    params.update()
    return shape


def landmark_scene_dict(mi, mesh: MeshData, camera: PinholeCamera, spp: int = 32) -> dict:
    """The Mitsuba scene of a landmark render: the mesh, a diffuse skin BSDF, a constant sky
    and a directional key light from the upper left front, seen by ``camera``."""
    bsdf = {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(SKIN_ALBEDO)}}
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 3},
        "sensor": {
            "type": "perspective",
            "fov": camera.fov_x_deg,
            "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(
                origin=camera.position, target=camera.target, up=camera.up
            ),
            "film": {"type": "hdrfilm", "width": camera.width, "height": camera.height},
            "sampler": {"type": "independent", "sample_count": spp, "seed": 0},
        },
        "head": mitsuba_mesh(mi, mesh, bsdf),
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.35, 0.35, 0.35]}},
        "key": {
            "type": "directional",
            "direction": [0.35, -0.45, -1.0],  # light travels down, to the right and back
            "irradiance": {"type": "rgb", "value": [2.2, 2.2, 2.2]},
        },
    }


def render_landmark_image(mesh: MeshData, camera: PinholeCamera, spp: int = 32):
    """Render ``mesh``: returns (sRGB uint8 image (H, W, 3), the loaded Mitsuba scene)."""
    from mitsuba_backend import load_mitsuba
    from uvmaps.conventions import linear_to_srgb

    mi = load_mitsuba()
    scene = mi.load_dict(landmark_scene_dict(mi, mesh, camera, spp))
    linear = np.asarray(mi.render(scene), np.float32)[..., :3]
    image = np.round(255 * linear_to_srgb(linear)).astype(np.uint8)
    return image, scene


# ----------------------------------------------------------------------------- dlib


def shape_predictor_path() -> Path:
    """dlib's 68-point model file inside the ``face_recognition_models`` package."""
    spec = importlib.util.find_spec("face_recognition_models")
    if spec is None or not spec.submodule_search_locations:
        raise LandmarkError(
            "install the 'faces' extra: pip install dlib-bin face-recognition-models"
        )
    path = Path(next(iter(spec.submodule_search_locations))) / "models"
    path = path / "shape_predictor_68_face_landmarks.dat"
    if not path.is_file():
        raise LandmarkError(f"{path}: dlib's 68-point shape predictor is missing")
    return path


def detect_landmarks(image: np.ndarray) -> tuple[np.ndarray, float]:
    """dlib's 68 landmarks (68, 2) in continuous pixel coordinates (pixel centres at +0.5) of
    the best-scoring face in an sRGB uint8 image (H, W, 3), and that face's detector score."""
    try:
        import dlib
    except ImportError as err:
        raise LandmarkError("install the 'faces' extra: pip install dlib-bin") from err
    detector = dlib.get_frontal_face_detector()
    boxes, scores, _ = detector.run(np.ascontiguousarray(image), 1, -0.5)
    if len(boxes) == 0:
        raise LandmarkError("dlib's HOG detector found no face in the render")
    best = int(np.argmax(scores))
    shape = dlib.shape_predictor(str(shape_predictor_path()))(image, boxes[best])
    points = np.array([[p.x, p.y] for p in shape.parts()], float)
    return points + 0.5, float(scores[best])  # dlib indexes pixels by their centres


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
    camera: PinholeCamera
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


def _visible_vertices(mi, scene, camera: PinholeCamera, vertices: np.ndarray) -> np.ndarray:
    """(V,) bool: vertices that the camera sees (the first hit along their ray is them)."""
    offset = vertices - np.asarray(camera.position)
    distance = np.linalg.norm(offset, axis=1)
    _, _, t = _cast(mi, scene, camera.position, offset / distance[:, None])
    return t >= distance - 1e-4


def _vertex_at_pixels(mi, scene, camera, mesh: MeshData, pixels: np.ndarray) -> np.ndarray:
    """For each pixel (N, 2): the vertex of the hit triangle nearest to the hit point."""
    prim, hit, _ = _cast(mi, scene, camera.position, camera.ray_directions(pixels))
    if (prim < 0).any():
        raise LandmarkError(f"{int((prim < 0).sum())} landmark rays miss the mesh")
    corners = mesh.faces[prim]
    distance = np.linalg.norm(mesh.vertices[corners] - hit[:, None], axis=2)
    return corners[np.arange(len(prim)), distance.argmin(axis=1)]


def symmetric_landmark_vertices(
    mi, scene, camera: PinholeCamera, mesh: MeshData, mirror: np.ndarray, detected: np.ndarray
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
    projected, _ = camera.project(mesh.vertices[vertices])
    errors = np.linalg.norm(projected - detected, axis=1)
    return LandmarkFit(vertices, detected, projected, errors, score, camera, image)
