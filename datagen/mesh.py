"""Triangle meshes with UVs: the one mesh type every part of the toolkit passes around.

Conventions (see README, "Conventions"): metres, right-handed, +Y up, the face looks towards +Z.
UVs are per vertex, OpenGL style (v = 0 at the bottom of the texture); a UV seam is a pair of
vertices with the same position and different UVs, as in an OBJ file read without merging.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

__all__ = ["MeshData", "MeshError", "load_mesh", "uv_sphere", "vertex_normals"]


class MeshError(ValueError):
    """A mesh that the renderer cannot use; the message names the source and the field."""


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals, (V, 3); welded by position so that seams are smooth."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
    # Weld duplicated seam vertices: they share one normal.
    _, weld = np.unique(np.round(v, 9), axis=0, return_inverse=True)
    weld = weld.ravel()
    acc = np.zeros((weld.max() + 1, 3))
    for k in range(3):
        np.add.at(acc, weld[faces[:, k]], face_n)
    n = acc[weld]
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return (n / np.maximum(length, 1e-30)).astype(np.float32)


@dataclass
class MeshData:
    """vertices (V, 3) metres; faces (F, 3) vertex indices, counter-clockwise seen from outside;
    uv (V, 2) in [0, 1], v up; normals (V, 3) unit, computed when not given."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    normals: np.ndarray | None = None
    name: str = "mesh"
    face_mask: np.ndarray | None = field(default=None)
    """Optional (F,) bool: triangles that belong to the face region (default: all)."""

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        if self.uv is not None:
            self.uv = np.ascontiguousarray(self.uv, dtype=np.float32)
        self.validate(require_uv=False)
        if self.normals is None:
            self.normals = vertex_normals(self.vertices, self.faces)
        self.normals = np.ascontiguousarray(self.normals, dtype=np.float32)

    def validate(self, require_uv: bool = True) -> None:
        """Raise :class:`MeshError` naming the mesh and the bad field."""
        v, f = self.vertices, self.faces
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
            raise MeshError(f"{self.name}: vertices must be (V>=3, 3), got {v.shape}")
        if not np.isfinite(v).all():
            raise MeshError(f"{self.name}: vertices contain NaN or infinity")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise MeshError(f"{self.name}: faces must be (F>=1, 3) triangles, got {f.shape}")
        if f.min() < 0 or f.max() >= len(v):
            raise MeshError(
                f"{self.name}: face indices must lie in [0, {len(v) - 1}], "
                f"got [{f.min()}, {f.max()}]"
            )
        if self.uv is None:
            if require_uv:
                raise MeshError(
                    f"{self.name}: the mesh has no UV coordinates; UV-space rendering needs "
                    "a UV layout (export the OBJ with texture coordinates)"
                )
        elif self.uv.shape != (len(v), 2) or not np.isfinite(self.uv).all():
            raise MeshError(
                f"{self.name}: uv must be finite with shape ({len(v)}, 2), got {self.uv.shape}"
            )
        if self.normals is not None and np.shape(self.normals) != (len(v), 3):
            raise MeshError(
                f"{self.name}: normals must be ({len(v)}, 3), got {np.shape(self.normals)}"
            )
        if self.face_mask is not None and np.shape(self.face_mask) != (len(f),):
            raise MeshError(
                f"{self.name}: face_mask must be ({len(f)},), got {np.shape(self.face_mask)}"
            )

    @classmethod
    def from_trimesh(cls, mesh: trimesh.Trimesh, name: str = "mesh") -> MeshData:
        visual = getattr(mesh, "visual", None)
        uv = getattr(visual, "uv", None)
        return cls(
            vertices=np.asarray(mesh.vertices),
            faces=np.asarray(mesh.faces),
            uv=None if uv is None else np.asarray(uv),
            name=name,
        )

    def to_trimesh(self) -> trimesh.Trimesh:
        visual = trimesh.visual.TextureVisuals(uv=self.uv) if self.uv is not None else None
        return trimesh.Trimesh(
            self.vertices, self.faces, vertex_normals=self.normals, visual=visual, process=False
        )


def load_mesh(path: str | Path) -> MeshData:
    """Read an OBJ/PLY/GLB with its UVs, keeping seam vertices apart (no merging)."""
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: no such mesh file")
    try:
        loaded = trimesh.load(path, process=False, maintain_order=True, force="mesh")
    except Exception as err:  # trimesh raises many types for bad files
        raise MeshError(f"{path}: cannot read mesh ({err})") from err
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"{path}: no triangles found")
    return MeshData.from_trimesh(loaded, name=str(path))


def uv_sphere(radius: float = 0.1, rows: int = 32, cols: int = 64) -> MeshData:
    """A closed UV sphere facing +Z: u = 0.5 in front (+Z), the seam (u = 0 / 1) behind it at
    -Z, u increasing towards +X when seen from the front (not mirrored), v = 1 at the +Y pole.
    Direction of (u, v): theta = pi (1 - v) from +Y, phi = 2 pi u,
    d = (-sin(theta) sin(phi), cos(theta), -sin(theta) cos(phi))."""
    theta = np.linspace(0.0, np.pi, rows + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, cols + 1)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    unit = np.stack([-np.sin(th) * np.sin(ph), np.cos(th), -np.sin(th) * np.cos(ph)], -1)
    vertices = radius * unit.reshape(-1, 3)
    uv = np.stack([ph / (2 * np.pi), 1.0 - th / np.pi], -1).reshape(-1, 2)
    idx = np.arange((rows + 1) * (cols + 1)).reshape(rows + 1, cols + 1)
    a, b = idx[:-1, :-1], idx[1:, :-1]
    c, d = idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    faces = faces[np.linalg.norm(cross, axis=1) > 1e-12 * radius**2]  # drop pole slivers
    tri = vertices[faces]
    outward = np.sum(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]) * tri.mean(1), 1) > 0
    faces = np.where(outward[:, None], faces, faces[:, ::-1])  # counter-clockwise from outside
    return MeshData(vertices, faces, uv, normals=unit.reshape(-1, 3), name="uv_sphere")
