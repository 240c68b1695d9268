"""Texel correspondence between a user-supplied morphable model's UV layout and the shipped one.

The diffusion prior only knows the shipped model's UV layout, so a face fitted with another
model (BFM, FLAME, LSFM through :mod:`datagen.face_model_io`) is unwrapped in that model's own
layout, resampled into the shipped layout for completion, and its maps resampled back for
export on the user's own mesh. This module builds that resampling, once per model and texture
size (it is computed in memory and never cached on disk).

The correspondence is geometric, between the two models' mean meshes:

1. **Similarity** (Umeyama, "Least-squares estimation of transformation parameters between two
   point patterns", IEEE TPAMI 1991, closed form): the scale, rotation and translation that
   best map the user model's 68 landmark vertices onto the shipped model's, so that a model in
   millimetres, another origin or another facing direction lines up.
2. **Thin-plate spline** on the same 68 pairs: ``f(x) = A x + b + sum_i w_i ||x - c_i||``, the
   3-D biharmonic spline (the kernel ``r`` is the thin-plate kernel in three dimensions), which
   takes each aligned user landmark exactly onto its shipped partner (or nearly, with
   ``smoothing``) and bends the space in between as little as possible. It removes the
   differences in face shape between the two means (a wider jaw, a longer nose) that a
   similarity cannot.
3. **Closest point**: each texel of one layout has a 3-D point on its own mesh (rasterised in
   its UV layout); its partner is the closest point on the other (warped) mesh, found among the
   triangles of the nearest centroids and those around the nearest vertex, then its triangle
   and barycentric coordinates give a UV in the other layout. A texel is valid when that point
   lies within ``max_distance`` (1 cm) and the two surfaces' normals agree (cosine at least
   ``min_normal_cos``); elsewhere the other model has no surface there (BFM has no ears, the
   shipped model's face region has no back of the head).

Normal maps are tangent-space, so a value cannot be copied from one layout to the other: each
texel also gets the 3 x 3 change of frame from the source's tangent frame at its partner point
to its own (``F_target^T F_source`` with ``F = [tangent, bitangent, normal]``, built as
:mod:`datagen.uv_raster` builds them), which turns a mirrored or rotated UV island's normals
correctly.

Limits: the correspondence is only as good as the 68 landmark pairs; between them the spline
interpolates, so regions far from every landmark (forehead, ears, neck) can slide by several
millimetres, and a mismatched landmark map (wrong vertex order) warps the face badly (the
landmark residual after the similarity, in ``fit.json``, says so). Closest points are taken
on the mean shapes, not per photo. Resampling is bilinear both ways, so a round trip blurs
detail finer than a texel of the coarser of the two layouts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.mesh import MeshData
from relightify.reconstruct.unwrap import bilinear

__all__ = [
    "LayoutMap",
    "ModelAlignment",
    "Similarity",
    "ThinPlateSpline",
    "align_models",
    "closest_points",
    "layout_map",
    "umeyama",
]

MAX_DISTANCE = 0.01
"""A texel's partner point farther than this (metres) is no partner (the other mesh has no
surface there)."""
MIN_NORMAL_COS = 0.3
"""Nor is one whose surface normal is turned more than about 70 degrees from the texel's."""


# ----------------------------------------------------------------------------- alignment


@dataclass(frozen=True)
class Similarity:
    """``x -> scale * rotation @ x + translation`` (rotation proper, det +1)."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Transform points (N, 3)."""
        p = np.asarray(points, np.float64)
        return self.scale * p @ self.rotation.T + self.translation


def umeyama(source: np.ndarray, target: np.ndarray, with_scale: bool = True) -> Similarity:
    """The similarity that maps ``source`` (N, 3) onto ``target`` (N, 3) with the least sum
    of squared distances, in closed form (Umeyama 1991, eqs. 40-42): from the SVD of the
    cross-covariance, with the sign fix that keeps a reflection out."""
    x = np.asarray(source, np.float64)
    y = np.asarray(target, np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3 or len(x) < 3:
        raise ValueError(f"umeyama needs two (N >= 3, 3) point sets, got {x.shape}, {y.shape}")
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    var_x = float((xc**2).sum(1).mean())
    cov = yc.T @ xc / len(x)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / var_x) if with_scale and var_x > 0 else 1.0
    return Similarity(s, R, my - s * R @ mx)


@dataclass(frozen=True)
class ThinPlateSpline:
    """``f(x) = affine[:3].T x + affine[3] + sum_i weights[i] * ||x - centres[i]||``, a map of
    R^3 onto itself (:meth:`fit` for how it is found)."""

    centres: np.ndarray
    weights: np.ndarray
    affine: np.ndarray

    @classmethod
    def fit(
        cls, centres: np.ndarray, targets: np.ndarray, smoothing: float = 0.0
    ) -> ThinPlateSpline:
        """The spline through ``targets`` (N, 3) at ``centres`` (N, 3): the linear system
        ``[[K + smoothing I, P], [P^T, 0]] [w; a] = [targets; 0]`` with ``K_ij = ||c_i - c_j||``
        and ``P = [c, 1]``. ``smoothing`` (metres, as K) trades exact interpolation for a
        smoother warp; 0 interpolates."""
        c = np.asarray(centres, np.float64)
        y = np.asarray(targets, np.float64)
        n = len(c)
        K = np.linalg.norm(c[:, None] - c[None], axis=-1) + smoothing * np.eye(n)
        P = np.hstack([c, np.ones((n, 1))])
        A = np.zeros((n + 4, n + 4))
        A[:n, :n], A[:n, n:], A[n:, :n] = K, P, P.T
        b = np.zeros((n + 4, 3))
        b[:n] = y
        solution = np.linalg.lstsq(A, b, rcond=None)[0]
        return cls(c, solution[:n], solution[n:])

    def __call__(self, points: np.ndarray, chunk: int = 65536) -> np.ndarray:
        """Warp points (N, 3)."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        out = np.empty_like(p)
        for s in range(0, len(p), chunk):
            q = p[s : s + chunk]
            r = np.linalg.norm(q[:, None] - self.centres[None], axis=-1)
            out[s : s + chunk] = r @ self.weights + q @ self.affine[:3] + self.affine[3]
        return out


@dataclass(frozen=True)
class ModelAlignment:
    """The user model's mean mesh brought onto the shipped model's: ``warp(similarity(x))``.

    ``vertices`` (V, 3): the user model's mean vertices so warped (shipped model frame, metres);
    ``landmark_rms_m``: the RMS landmark distance after the similarity alone (how far the two
    faces differ in shape; centimetres mean a landmark map in the wrong order)."""

    similarity: Similarity
    warp: ThinPlateSpline
    vertices: np.ndarray
    landmark_rms_m: float

    def to_json(self) -> dict:
        """The similarity and the landmark residual as plain JSON types."""
        sim = self.similarity
        return {
            "similarity_scale": float(sim.scale),
            "similarity_rotation": np.asarray(sim.rotation, np.float64).tolist(),
            "similarity_translation": np.asarray(sim.translation, np.float64).tolist(),
            "landmark_rms_after_similarity_mm": 1000.0 * self.landmark_rms_m,
        }


def align_models(
    user_vertices: np.ndarray,
    user_landmarks: np.ndarray,
    shipped_vertices: np.ndarray,
    shipped_landmarks: np.ndarray,
    smoothing: float = 0.0,
) -> ModelAlignment:
    """Align the user's mean mesh (V, 3) to the shipped one on their 68 landmark vertices
    (vertex indices, iBUG order): the similarity, then the spline (module notes).

    Landmark vertices deep behind the face's front (the shipped model's eye landmarks sit at
    the back of the socket) are snapped to the surface as the fit does
    (:func:`relightify.reconstruct.fit.surface_landmark_vertices`); the user's are snapped
    after a first similarity has brought them into the shipped frame, so that the snapping,
    which looks along +Z, does not depend on the user model's frame."""
    from relightify.reconstruct.fit import surface_landmark_vertices

    user_v = np.asarray(user_vertices, np.float64)
    ship_v = np.asarray(shipped_vertices, np.float64)
    first = umeyama(user_v[np.asarray(user_landmarks)], ship_v[np.asarray(shipped_landmarks)])
    dst = ship_v[surface_landmark_vertices(ship_v, shipped_landmarks)]
    user_idx = surface_landmark_vertices(first(user_v), user_landmarks)
    src = user_v[user_idx]
    sim = umeyama(src, dst)
    aligned = sim(src)
    rms = float(np.sqrt(((aligned - dst) ** 2).sum(1).mean()))
    warp = ThinPlateSpline.fit(aligned, dst, smoothing)
    return ModelAlignment(sim, warp, warp(sim(user_v)), rms)


# ----------------------------------------------------------------------------- closest points


class _Triangles:
    """Per-triangle terms of the point-triangle distance, computed once per mesh."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        tri = vertices[faces]
        self.a, self.ab, self.ac = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        self.corners = tri
        normal = np.cross(self.ab, self.ac)
        length = np.linalg.norm(normal, axis=1)
        self.unit_normal = normal / np.where(length > 0, length, 1.0)[:, None]
        self.d00 = np.einsum("ij,ij->i", self.ab, self.ab)
        self.d01 = np.einsum("ij,ij->i", self.ab, self.ac)
        self.d11 = np.einsum("ij,ij->i", self.ac, self.ac)
        den = self.d00 * self.d11 - self.d01**2
        self.ok = (den > 1e-30) & (length > 0)
        self.inv_den = np.where(self.ok, 1.0 / np.where(self.ok, den, 1.0), 0.0)

    def plane(self, p: np.ndarray, cand: np.ndarray):
        """For points p (n, 3) and candidate triangles (n, C): the squared distance to each
        plane (a lower bound of the distance to the triangle), the barycentric coordinates of
        the projection and whether it falls inside the triangle."""
        ap = p[:, None] - self.a[cand]
        d20 = np.einsum("ncj,ncj->nc", ap, self.ab[cand])
        d21 = np.einsum("ncj,ncj->nc", ap, self.ac[cand])
        d00, d01, d11, inv = self.d00[cand], self.d01[cand], self.d11[cand], self.inv_den[cand]
        l1 = (d11 * d20 - d01 * d21) * inv
        l2 = (d00 * d21 - d01 * d20) * inv
        l0 = 1.0 - l1 - l2
        inside = self.ok[cand] & (l0 >= 0) & (l1 >= 0) & (l2 >= 0)
        height = np.einsum("ncj,ncj->nc", ap, self.unit_normal[cand])
        return height**2, np.stack([l0, l1, l2], -1), inside

    def edges(self, p: np.ndarray, cand: np.ndarray):
        """Squared distance (n, C) and barycentric coordinates (n, C, 3) of the closest point
        on the three edges of each candidate triangle."""
        t3 = self.corners[cand]  # (n, C, 3, 3)
        best = np.full(cand.shape, np.inf)
        bary = np.zeros((*cand.shape, 3))
        for i, j in ((0, 1), (1, 2), (2, 0)):
            e = t3[:, :, j] - t3[:, :, i]
            rel = p[:, None] - t3[:, :, i]
            ee = np.einsum("ncj,ncj->nc", e, e)
            t = np.clip(np.einsum("ncj,ncj->nc", rel, e) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
            diff = rel - t[..., None] * e
            d = np.einsum("ncj,ncj->nc", diff, diff)
            better = d < best
            best = np.where(better, d, best)
            edge_bary = np.zeros_like(bary)
            edge_bary[..., i], edge_bary[..., j] = 1.0 - t, t
            bary = np.where(better[..., None], edge_bary, bary)
        return best, bary


def _vertex_rings(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """The triangles around each vertex (n_vertices, largest valence), padded with -1."""
    order = np.argsort(faces.ravel(), kind="stable")
    counts = np.bincount(faces.ravel(), minlength=n_vertices)
    start = np.cumsum(counts) - counts
    ring = np.full((n_vertices, max(int(counts.max()), 1)), -1, np.int64)
    slot = np.arange(len(order)) - np.repeat(start, counts)
    ring[faces.ravel()[order], slot] = order // 3
    return ring


def _closest_of_candidates(tris: _Triangles, centroid_tree, vertex_tree, ring: np.ndarray,
                           p: np.ndarray, k: int):  # fmt: skip
    """:func:`closest_points` for one chunk of points p (n, 3): (triangle, barycentric,
    squared distance) of each."""
    rows = np.arange(len(p))
    _, near_tri = centroid_tree.query(p, k=k)
    near_tri = np.asarray(near_tri).reshape(len(p), -1)
    _, near_v = vertex_tree.query(p, k=1)
    cand = np.concatenate([near_tri, ring[near_v]], 1)
    cand = np.where(cand >= 0, cand, near_tri[:, :1])
    d2, bary, inside = tris.plane(p, cand)
    inside_d2 = np.where(inside, d2, np.inf)
    pick = np.argmin(inside_d2, 1)
    best = inside_d2[rows, pick]
    tri = cand[rows, pick]
    b = bary[rows, pick]
    # A point is settled when its inside projection is no farther than any outside
    # candidate's plane; the others also try the edges of their outside candidates.
    lower = np.where(inside, np.inf, d2).min(1)
    open_ = np.flatnonzero(best > lower)
    if len(open_):
        sub = cand[open_]
        e_d2, e_bary = tris.edges(p[open_], sub)
        e_d2 = np.where(inside[open_], np.inf, e_d2)
        e_pick = np.argmin(e_d2, 1)
        r = np.arange(len(open_))
        closer = e_d2[r, e_pick] < best[open_]
        moved = open_[closer]
        best[moved] = e_d2[r, e_pick][closer]
        tri[moved] = sub[r, e_pick][closer]
        b[moved] = e_bary[r, e_pick][closer]
    return tri, b, best


def closest_points(
    vertices: np.ndarray,
    faces: np.ndarray,
    points: np.ndarray,
    k: int = 8,
    chunk: int = 16384,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each point (N, 3), the closest point of the triangle mesh: (triangle (N,),
    barycentric (N, 3), distance (N,) metres).

    Candidates per point: the triangles of the ``k`` nearest triangle centroids and every
    triangle around the nearest vertex (a KD-tree each, no spatial index package needed).
    Among them the exact point-triangle distance decides: a projection inside its triangle
    that is no farther than every candidate's plane (a lower bound of its distance) is the
    answer; the other points also try every candidate's edges. Exact for meshes whose
    triangles are of similar size (a morphable model's); a point far from a mesh of very
    uneven triangles may get a near, not the nearest, point."""
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    tris = _Triangles(v, f)
    k = min(k, len(f))
    centroid_tree = cKDTree(tris.corners.mean(1))
    vertex_tree = cKDTree(v)
    ring = _vertex_rings(f, len(v))
    out_tri = np.empty(len(pts), np.int64)
    out_bary = np.empty((len(pts), 3))
    out_d2 = np.empty(len(pts))
    for s in range(0, len(pts), chunk):
        p = pts[s : s + chunk]
        tri, b, best = _closest_of_candidates(tris, centroid_tree, vertex_tree, ring, p, k)
        out_tri[s : s + len(p)] = tri
        out_bary[s : s + len(p)] = b
        out_d2[s : s + len(p)] = best
    return out_tri, out_bary, np.sqrt(out_d2)


# ----------------------------------------------------------------------------- texel maps


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-30)


@dataclass
class LayoutMap:
    """Where each texel of a target layout (H, W) takes its value in a source layout.

    ``source_uv`` (H, W, 2): the partner point's UV in the source layout (OpenGL, v up);
    ``valid`` (H, W) bool: the texel has a partner (module notes); ``normal_frame``
    (H, W, 3, 3): tangent-space normal in the source -> tangent-space normal in the target;
    ``distance`` (H, W) metres: how far the partner point is (0 where not valid)."""

    source_uv: np.ndarray
    valid: np.ndarray
    normal_frame: np.ndarray
    distance: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.valid.shape  # type: ignore[return-value]

    def _pixels(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h, w = image.shape[:2]
        uv = self.source_uv[self.valid]
        return uv[:, 0] * w, (1.0 - uv[:, 1]) * h

    def resample(self, image: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """A source-layout image (h, w, C) in this map's target layout (H, W, C), bilinear,
        ``fill`` where no texel corresponds."""
        src = np.asarray(image, np.float64)
        out = np.full((*self.shape, src.shape[2]), fill, np.float32)
        x, y = self._pixels(src)
        out[self.valid] = bilinear(src, x, y)
        return out

    def resample_known(self, image: np.ndarray, known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A partial source image (h, w, C) with its known mask (h, w) in the target layout:
        the bilinear mean of the known taps, known where all four taps are (0 elsewhere)."""
        weight = self.resample(np.asarray(known, np.float64)[..., None])[..., 0]
        total = self.resample(np.asarray(image, np.float64) * np.asarray(known)[..., None])
        out_known = self.valid & (weight >= 1.0 - 1e-4)
        values = np.where(out_known[..., None], total / np.maximum(weight, 1e-6)[..., None], 0)
        return values.astype(np.float32), out_known

    def resample_normals(self, encoded: np.ndarray) -> np.ndarray:
        """A source tangent-space normal map, encoded (n + 1) / 2 (h, w, 3), in the target
        layout: sampled, turned into the target's tangent frames, renormalised, encoded; +Z
        (0.5, 0.5, 1) where no texel corresponds."""
        from uvmaps.conventions import decode_normals, encode_normals

        n = decode_normals(self.resample(encoded, 0.5).astype(np.float64))
        n = np.einsum("hwij,hwj->hwi", self.normal_frame, n)
        n = _unit(n)
        n[~self.valid] = (0.0, 0.0, 1.0)
        return encode_normals(n).astype(np.float32)


def _frames(mesh: MeshData, triangle: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Tangent frames (N, 3, 3), columns tangent, bitangent, normal, at surface points given
    by triangle and barycentric coordinates, as :func:`datagen.uv_raster.rasterize_uv` builds
    them (tangent = dp/du orthogonalised; bitangent towards +v)."""
    from datagen.uv_raster import face_tangents

    corners = mesh.faces[triangle]
    normal = _unit(np.einsum("nk,nkc->nc", bary, mesh.normals[corners].astype(np.float64)))
    dp_du, dp_dv = face_tangents(mesh)
    du, dv = dp_du[triangle], dp_dv[triangle]
    tangent = _unit(du - normal * (normal * du).sum(-1, keepdims=True))
    cross = np.cross(normal, tangent)
    handed = np.where((cross * dv).sum(-1) < 0.0, -1.0, 1.0)
    return np.stack([tangent, handed[:, None] * cross, normal], -1)


def layout_map(
    target: MeshData,
    source: MeshData,
    res: int,
    region: np.ndarray | None = None,
    max_distance: float = MAX_DISTANCE,
    min_normal_cos: float = MIN_NORMAL_COS,
) -> LayoutMap:
    """The map from ``target``'s UV layout at ``res`` x ``res`` into ``source``'s (both meshes
    in the same frame, e.g. the warped user mesh and the shipped one): each texel that a
    ``target`` triangle covers (and ``region`` (res, res) keeps, if given) gets the UV of the
    closest point of ``source`` (module notes)."""
    from datagen.uv_raster import rasterize_uv

    raster = rasterize_uv(target, res)
    keep = raster.covered if region is None else raster.covered & np.asarray(region, bool)
    pos = raster.position[keep].astype(np.float64)
    tri, bary, dist = closest_points(source.vertices, source.faces, pos)
    frames = _frames(source, tri, bary)
    own_normal = raster.normal[keep].astype(np.float64)
    agree = (frames[:, :, 2] * own_normal).sum(-1) >= min_normal_cos
    ok = (dist <= max_distance) & agree
    uv = np.einsum("nk,nkc->nc", bary, source.uv[source.faces[tri]].astype(np.float64))
    target_frame = np.stack([raster.tangent[keep], raster.bitangent[keep], raster.normal[keep]],
                            -1).astype(np.float64)  # fmt: skip
    change = np.einsum("nji,njk->nik", target_frame, frames)  # F_target^T F_source

    source_uv = np.zeros((res, res, 2))
    valid = np.zeros((res, res), bool)
    frame = np.tile(np.eye(3, dtype=np.float32), (res, res, 1, 1))
    distance = np.zeros((res, res), np.float32)
    rows, cols = np.nonzero(keep)
    rows, cols = rows[ok], cols[ok]
    source_uv[rows, cols] = uv[ok]
    valid[rows, cols] = True
    frame[rows, cols] = change[ok]
    distance[rows, cols] = dist[ok]
    return LayoutMap(source_uv, valid, frame, distance)
