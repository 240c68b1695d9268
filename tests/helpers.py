"""Small meshes and closed-form references shared by the tests."""

from __future__ import annotations

import numpy as np

from datagen.mesh import MeshData


def require_landmarks_and_renderer() -> None:
    """Skip the calling test unless dlib, Mitsuba and the 68-point predictor are available."""
    import pytest

    pytest.importorskip("dlib")
    pytest.importorskip("mitsuba")
    from datagen.face_detect import LandmarkError, shape_predictor_path

    try:
        shape_predictor_path()
    except LandmarkError as err:
        pytest.skip(str(err))


def synthetic_face(model, size: int, yaw_deg: float = 20.0, seed: int = 3):
    """A random face of ``model`` (``FaceParams.sample`` with ``seed``), cut to its face
    submesh, and a camera ``size`` pixels square at 0.6 m looking at its centre from
    ``yaw_deg`` degrees of yaw (28-degree field of view): (params, mesh, camera)."""
    from datagen.camera import Camera
    from datagen.face_model import FaceParams
    from relightify.reconstruct.texels import face_submesh

    params = FaceParams.sample(model, np.random.default_rng(seed))
    mesh = face_submesh(model.params_mesh(params))
    centre = mesh.vertices.mean(0)
    a = np.radians(yaw_deg)
    eye = centre + 0.6 * np.array([np.sin(a), 0.0, np.cos(a)])
    camera = Camera.look_at(tuple(eye), tuple(centre), fov_x_deg=28.0, width=size, height=size)
    return params, mesh, camera


def mirrored_planes(n: int = 8) -> MeshData:
    """Two unit squares in the plane z = 0 facing +Z, side by side (x in [-1, 0] and [0, 1]).

    The left square's UV island has u increasing with x; the right one is mirrored (u
    decreasing with x), as in layouts that reuse texture space for both halves of a face.
    Both have v increasing with y. Handedness: +1 on the left island, -1 on the right.
    """
    g = np.linspace(0.0, 1.0, n + 1)
    gx, gy = np.meshgrid(g, g)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    verts, uvs, faces = [], [], []
    for k, (x0, u_of_x) in enumerate(
        ((-1.0, lambda x: 0.05 + 0.4 * (x + 1.0)), (0.0, lambda x: 0.95 - 0.4 * x))
    ):
        x = (x0 + gx).ravel()
        y = gy.ravel()
        verts.append(np.stack([x, y, np.zeros_like(x)], -1))
        uvs.append(np.stack([u_of_x(x), 0.1 + 0.8 * y], -1))
        faces.append(tris + k * (n + 1) ** 2)
    normals = np.tile([0.0, 0.0, 1.0], (2 * (n + 1) ** 2, 1))
    return MeshData(
        np.concatenate(verts), np.concatenate(faces), np.concatenate(uvs), normals, "planes"
    )


def ggx_directional_albedo(alpha: float) -> float:
    """Normal-incidence albedo of a GGX lobe with F = 1 and separable Smith G (numeric 1D)."""
    theta = np.linspace(0.0, np.pi / 2, 20001)[1:-1]
    cos_o = np.cos(theta)
    cos_h = np.cos(theta / 2)  # half vector between the normal and wo
    a2 = alpha * alpha
    d = a2 / (np.pi * (cos_h**2 * (a2 - 1.0) + 1.0) ** 2)
    g1 = 2.0 / (1.0 + np.sqrt(1.0 + a2 * (1.0 - cos_o**2) / cos_o**2))
    f = d * g1 / (4.0 * cos_o)  # G1(wi) = 1 at normal incidence
    return float(np.trapezoid(f * cos_o * np.sin(theta), theta) * 2.0 * np.pi)


def bump_shadowing(cos_geo: np.ndarray, cos_d: float) -> np.ndarray:
    """Shadowing that Mitsuba 3.9's ``normalmap`` applies to the light direction: Conty
    Estevez, Lecocq and Stein, "A Microfacet-Based Shadowing Function to Solve the Bump
    Terminator Problem" (Ray Tracing Gems, 2019). cos_geo: light direction . geometric
    normal; cos_d: geometric normal . shading normal."""
    alpha2 = np.clip(0.125 * (1.0 - cos_d**2) / cos_d**2, 0.0, 1.0)
    c2 = np.clip(cos_geo, 1e-12, 1.0) ** 2
    return 2.0 / (1.0 + np.sqrt(1.0 + alpha2 * (1.0 - c2) / c2))
