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


def _obj_index(token: str, count: int, path: Path, lineno: int, what: str) -> int:
    """A 1-based (or negative, relative) OBJ index as a 0-based one, checked against count."""
    try:
        i = int(token)
    except ValueError:
        raise MeshError(f"{path}:{lineno}: bad {what} index {token!r}") from None
    j = i - 1 if i > 0 else count + i
    if i == 0 or not 0 <= j < count:
        raise MeshError(f"{path}:{lineno}: {what} index {i} out of range (have {count})")
    return j


def _read_obj(path: Path) -> MeshData:
    """An OBJ's v/vt/f (polygons fanned into triangles), one vertex per (v, vt) pair.

    Written here rather than through trimesh, whose OBJ loader drops the UVs of a file with
    vertices that no face uses. Unused vertices are dropped. When every position has one UV
    (the usual ``f a/a/a`` export), vertices keep the file's order; otherwise a vertex is made
    per distinct (position, UV) pair, in order of first use.
    """
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise MeshError(f"{path}: cannot read mesh ({err.strerror or err})") from err
    positions: list[list[float]] = []
    uvs: list[list[float]] = []
    corners: list[tuple[int, int]] = []  # (position, uv or -1) per triangle corner
    for lineno, line in enumerate(text.splitlines(), 1):
        parts = line.split("#", 1)[0].split()
        if not parts:
            continue
        key = parts[0]
        try:
            if key == "v":
                positions.append([float(x) for x in parts[1:4]])
                if len(positions[-1]) != 3:
                    raise ValueError
            elif key == "vt":
                uvs.append([float(x) for x in parts[1:3]])
                if len(uvs[-1]) != 2:
                    raise ValueError
        except ValueError:
            raise MeshError(f"{path}:{lineno}: bad {key} line {line.strip()!r}") from None
        if key != "f":
            continue
        if len(parts) < 4:
            raise MeshError(f"{path}:{lineno}: a face needs at least 3 vertices")
        poly = []
        for token in parts[1:]:
            fields = token.split("/")
            v = _obj_index(fields[0], len(positions), path, lineno, "vertex")
            t = -1
            if len(fields) > 1 and fields[1]:
                t = _obj_index(fields[1], len(uvs), path, lineno, "texture coordinate")
            poly.append((v, t))
        for k in range(1, len(poly) - 1):
            corners += [poly[0], poly[k], poly[k + 1]]
    if not corners:
        raise MeshError(f"{path}: no triangles found")
    pairs = np.asarray(corners, np.int64)
    has_uv = pairs[:, 1] >= 0
    if has_uv.any() and not has_uv.all():
        raise MeshError(
            f"{path}: {int((~has_uv).sum())} face corners have no texture coordinate; "
            "every face needs v/vt indices"
        )
    v_all = np.asarray(positions, np.float64)
    if has_uv.all():
        # One vertex per distinct (position, uv) pair.
        keys, first, inverse = np.unique(pairs, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.ravel()
        if len(np.unique(keys[:, 0])) == len(keys):  # each position has one uv: file order
            order = np.argsort(keys[:, 0], kind="stable")
        else:  # seams: order of first use
            order = np.argsort(first, kind="stable")
        rank = np.empty(len(keys), np.int64)
        rank[order] = np.arange(len(keys))
        keys = keys[order]
        faces = rank[inverse].reshape(-1, 3)
        vertices = v_all[keys[:, 0]]
        uv = np.asarray(uvs, np.float64)[keys[:, 1]]
    else:
        used, inverse = np.unique(pairs[:, 0], return_inverse=True)
        faces = inverse.ravel().reshape(-1, 3)
        vertices, uv = v_all[used], None
    return MeshData(vertices, faces, uv, name=str(path))


def load_mesh(path: str | Path) -> MeshData:
    """Read an OBJ/PLY/GLB with its UVs, keeping seam vertices apart (no merging).

    OBJ files are read by :func:`_read_obj` (unused vertices dropped, UVs kept); other formats
    through trimesh.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: no such mesh file")
    if path.suffix.lower() == ".obj":
        return _read_obj(path)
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
