"""Vectorised rasterisation of a mesh into its own UV layout.

For every texel centre (convention: row 0 is the top, ``u = (col + 0.5) / W``,
``v = 1 - (row + 0.5) / H``) find the triangle that covers it in UV space, its barycentric
coordinates, and from them the surface point, the interpolated normal and the tangent frame.
Seams need no special care: a seam is two UV islands whose triangles share 3D positions but not
UV vertices, so each texel falls into exactly one island's triangle.

No Python loop over texels or triangles: every triangle's UV bounding box is expanded into
candidate texels with ``np.repeat``, and inside tests run on the flat candidate list.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.mesh import MeshData

__all__ = ["UVRaster", "rasterize_uv", "texel_uv"]

_EDGE_EPS = 1e-7  # barycentric slack so that texel centres on shared edges are not lost


def texel_uv(res: int | tuple[int, int]) -> np.ndarray:
    """(H, W, 2) texel-centre UVs, OpenGL style (v up, row 0 at the top)."""
    h, w = (res, res) if isinstance(res, int) else res
    cols = (np.arange(w) + 0.5) / w
    rows = 1.0 - (np.arange(h) + 0.5) / h
    u, v = np.meshgrid(cols, rows)
    return np.stack([u, v], -1)


@dataclass
class UVRaster:
    """Per-texel surface data of a mesh in its UV layout; (H, W, ...) arrays.

    ``triangle`` is -1 where no triangle covers the texel; the other arrays are zero there.
    ``tangent``/``bitangent``/``normal`` form an orthonormal frame: ``tangent`` is dp/du made
    orthogonal to the normal, ``bitangent = handedness * cross(normal, tangent)`` points towards
    increasing v (OpenGL tangent space, +Y up the texture), ``handedness`` is -1 on mirrored UV
    islands and +1 elsewhere.
    """

    triangle: np.ndarray  # (H, W) int64
    barycentric: np.ndarray  # (H, W, 3) float32
    position: np.ndarray  # (H, W, 3) float32, metres
    normal: np.ndarray  # (H, W, 3) float32, unit, interpolated vertex normals
    tangent: np.ndarray  # (H, W, 3) float32, unit
    bitangent: np.ndarray  # (H, W, 3) float32, unit
    handedness: np.ndarray  # (H, W) float32, +1 or -1 (0 where uncovered)
    face_mask: np.ndarray  # (H, W) bool: covered by a triangle of the mesh's face region

    @property
    def covered(self) -> np.ndarray:
        """(H, W) bool: texels covered by any triangle."""
        return self.triangle >= 0

    @property
    def shape(self) -> tuple[int, int]:
        return self.triangle.shape  # type: ignore[return-value]


def _candidates(uv_tri: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (triangle, row, col) whose texel centre lies in the triangle's UV bounding box."""
    col = uv_tri[..., 0] * w - 0.5  # continuous column of each corner
    row = (1.0 - uv_tri[..., 1]) * h - 0.5
    c0 = np.clip(np.ceil(col.min(1)), 0, w).astype(np.int64)
    c1 = np.clip(np.floor(col.max(1)), -1, w - 1).astype(np.int64)
    r0 = np.clip(np.ceil(row.min(1)), 0, h).astype(np.int64)
    r1 = np.clip(np.floor(row.max(1)), -1, h - 1).astype(np.int64)
    nc = np.maximum(c1 - c0 + 1, 0)
    nr = np.maximum(r1 - r0 + 1, 0)
    counts = nc * nr
    tri = np.repeat(np.arange(len(uv_tri)), counts)
    start = np.repeat(np.cumsum(counts) - counts, counts)
    local = np.arange(counts.sum()) - start
    dr, dc = np.divmod(local, np.maximum(nc[tri], 1))
    return tri, r0[tri] + dr, c0[tri] + dc


def _barycentric(uv_tri: np.ndarray, tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (N, 3) of points p (N, 2) in UV triangles uv_tri[tri]."""
    a, b, c = (uv_tri[tri, k].astype(np.float64) for k in range(3))
    v0, v1, v2 = b - a, c - a, p - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    safe = np.where(np.abs(den) > 1e-20, den, 1.0)
    l1 = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / safe
    l2 = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / safe
    bary = np.stack([1.0 - l1 - l2, l1, l2], -1)
    bary[np.abs(den) <= 1e-20] = -1.0  # degenerate in UV: never inside
    return bary


def face_tangents(mesh: MeshData) -> tuple[np.ndarray, np.ndarray]:
    """Per-face dp/du and dp/dv (F, 3), from the positions and OpenGL-style UVs."""
    p = mesh.vertices[mesh.faces].astype(np.float64)
    t = mesh.uv[mesh.faces].astype(np.float64)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    inv = np.where(np.abs(det) > 1e-20, 1.0 / np.where(det == 0, 1.0, det), 0.0)[:, None]
    dp_du = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
    dp_dv = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv
    return dp_du, dp_dv


def _normalize(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.maximum(n, 1e-30)


def rasterize_uv(mesh: MeshData, res: int | tuple[int, int]) -> UVRaster:
    """Rasterise ``mesh`` into an (H, W) UV grid (``res`` = W = H, or (H, W))."""
    mesh.validate(require_uv=True)
    h, w = (res, res) if isinstance(res, int) else res
    if h <= 0 or w <= 0:
        raise ValueError(f"UV resolution must be positive, got {res}")
    uv_tri = mesh.uv[mesh.faces]
    tri, row, col = _candidates(uv_tri, h, w)
    centres = np.stack([(col + 0.5) / w, 1.0 - (row + 0.5) / h], -1)
    bary = _barycentric(uv_tri, tri, centres)
    inside = bary.min(1) >= -_EDGE_EPS
    tri, row, col, bary = tri[inside], row[inside], col[inside], bary[inside]
    # Several triangles may claim a texel (shared edges, folds): keep the most interior one.
    order = np.argsort(-bary.min(1), kind="stable")
    flat = (row * w + col)[order]
    _, first = np.unique(flat, return_index=True)
    keep = order[first]
    tri, flat, bary = tri[keep], (row * w + col)[keep], np.clip(bary[keep], 0.0, 1.0)
    bary /= bary.sum(1, keepdims=True)

    corners = mesh.faces[tri]  # (N, 3)
    position = np.einsum("nk,nkc->nc", bary, mesh.vertices[corners])
    normal = _normalize(np.einsum("nk,nkc->nc", bary, mesh.normals[corners]))
    dp_du, dp_dv = face_tangents(mesh)
    tangent = _normalize(dp_du[tri] - normal * np.sum(normal * dp_du[tri], -1, keepdims=True))
    cross = np.cross(normal, tangent)
    handedness = np.where(np.sum(cross * dp_dv[tri], -1) < 0.0, -1.0, 1.0)
    bitangent = handedness[:, None] * cross

    def grid(values: np.ndarray, fill: float = 0.0, dtype=np.float32) -> np.ndarray:
        out = np.full((h * w, *values.shape[1:]), fill, dtype=dtype)
        out[flat] = values
        return out.reshape(h, w, *values.shape[1:])

    face_region = np.ones(len(mesh.faces), bool) if mesh.face_mask is None else mesh.face_mask
    return UVRaster(
        triangle=grid(tri, -1, np.int64),
        barycentric=grid(bary),
        position=grid(position),
        normal=grid(normal),
        tangent=grid(tangent),
        bitangent=grid(bitangent),
        handedness=grid(handedness),
        face_mask=grid(face_region[tri], False, bool),
    )
