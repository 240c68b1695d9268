"""Where the parts of a face lie in UV space: the face mask, 68 landmarks, and soft region masks.

A :class:`FaceLayout` is what the reflectance generator needs to know about a face model's UV
layout: the face region at some resolution and the 68 iBUG 300-W landmarks in UV (u right,
v up). The face model supplies its own; :meth:`FaceLayout.synthetic` builds a plausible frontal
one from a template, so that the generator can be used and tested without a face model.

Regions (:func:`face_regions`) are soft masks in [0, 1] with a Gaussian falloff: polygons from
the landmarks are blurred with an erfc edge (a step edge convolved with a Gaussian), blobs are
Gaussians. Every size is relative to the face width in UV (jaw point 0 to 16), so any layout
with the face anywhere in the square works.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from matplotlib.path import Path as PolyPath
from scipy.ndimage import binary_fill_holes, gaussian_filter, label
from scipy.special import erfc

__all__ = [
    "LANDMARK_MIRROR",
    "REGION_NAMES",
    "TEMPLATE_LANDMARKS_UV",
    "FaceLayout",
    "brow_polygon",
    "face_regions",
    "local_grid",
    "polyline_distance",
    "smooth_mask",
    "smoothstep",
    "soft_polygon",
    "uv_grid",
]

# Left half and midline of a frontal face template in a face box (x right, y down, both in
# [0, 1]): iBUG 300-W index -> (x, y). Our own approximate average-face proportions; the right
# half is the mirror image (x -> 1 - x) through LANDMARK_MIRROR.
_TEMPLATE_HALF = {
    0: (0.00, 0.20), 1: (0.01, 0.33), 2: (0.03, 0.45), 3: (0.06, 0.57), 4: (0.11, 0.68),
    5: (0.19, 0.78), 6: (0.28, 0.86), 7: (0.39, 0.92), 8: (0.50, 0.94),
    17: (0.07, 0.08), 18: (0.13, 0.03), 19: (0.21, 0.01), 20: (0.29, 0.02), 21: (0.37, 0.05),
    27: (0.50, 0.17), 28: (0.50, 0.25), 29: (0.50, 0.33), 30: (0.50, 0.41),
    31: (0.41, 0.47), 32: (0.45, 0.49), 33: (0.50, 0.50),
    36: (0.14, 0.18), 37: (0.19, 0.15), 38: (0.25, 0.15), 39: (0.31, 0.19), 40: (0.25, 0.20),
    41: (0.19, 0.20),
    48: (0.33, 0.67), 49: (0.39, 0.63), 50: (0.46, 0.61), 51: (0.50, 0.62), 57: (0.50, 0.76),
    58: (0.43, 0.75), 59: (0.38, 0.72),
    60: (0.35, 0.67), 61: (0.45, 0.665), 62: (0.50, 0.67), 66: (0.50, 0.68), 67: (0.45, 0.677),
}  # fmt: skip

_MIRROR_PAIRS = (
    [(k, 16 - k) for k in range(8)]
    + [(17 + k, 26 - k) for k in range(5)]
    + [(31, 35), (32, 34), (36, 45), (37, 44), (38, 43), (39, 42), (40, 47), (41, 46)]
    + [(48, 54), (49, 53), (50, 52), (59, 55), (58, 56), (60, 64), (61, 63), (67, 65)]
)


def _mirror_table() -> np.ndarray:
    table = np.arange(68)
    for a, b in _MIRROR_PAIRS:
        table[a], table[b] = b, a
    return table


LANDMARK_MIRROR = _mirror_table()
"""(68,) index of each landmark's left/right mirror partner (itself on the midline)."""


def _template_uv() -> np.ndarray:
    # Face box -> UV: eyes at v ~ 0.6, mouth at v ~ 0.35, face 0.55 wide about u = 0.5.
    sx, sy, v0 = 0.55, 0.495, 0.687
    out = np.full((68, 2), np.nan)
    for k, (x, y) in _TEMPLATE_HALF.items():
        out[k] = (0.5 + (x - 0.5) * sx, v0 - y * sy)
    for k in range(68):
        if np.isnan(out[k, 0]):
            out[k] = (1.0 - out[LANDMARK_MIRROR[k], 0], out[LANDMARK_MIRROR[k], 1])
    return out


TEMPLATE_LANDMARKS_UV = _template_uv()
"""(68, 2) frontal template landmarks (u, v), v up, mirror-symmetric about u = 0.5."""


def uv_grid(res: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of the texel centres, each (res, res): row 0 at the top, so v falls with row."""
    c = (np.arange(res) + 0.5) / res
    u = np.broadcast_to(c[None, :], (res, res))
    v = np.broadcast_to(1.0 - c[:, None], (res, res))
    return u, v


def smooth_mask(fine: np.ndarray, res: int, sigma_uv: float = 0.02) -> np.ndarray:
    """A (res, res) bool mask with a smooth outline, from a finer bool mask of the same square.

    fine: (S, S) bool, S a multiple of res (e.g. a face region rasterised at 4 res). The
    region is blurred by a Gaussian of sigma_uv (UV units) and cut at one half (which moves a
    straight edge by nothing and rounds zigzags away: a triangle-by-triangle region boundary
    has teeth of a few texels at 256, a staircase of isolated texels at 64), then each texel
    of res keeps its area's majority. Openings in the region (holes of at least two texels of
    res: eyes, mouth) are kept as they were, only pinholes are filled.
    """
    fine = np.asarray(fine, bool)
    size = fine.shape[0]
    if fine.ndim != 2 or fine.shape[1] != size or size % res:
        raise ValueError(
            f"fine mask must be square with a multiple of {res} texels, got {fine.shape}"
        )
    k = size // res
    soft = gaussian_filter(fine.astype(np.float64), sigma_uv * size, mode="constant") > 0.5
    holes, _ = label(binary_fill_holes(fine) & ~fine)
    area = np.bincount(holes.ravel())
    openings = (holes > 0) & (area[holes] >= 2 * k * k)
    soft &= ~openings

    def coarse(m: np.ndarray) -> np.ndarray:
        return m.reshape(res, k, res, k).mean(axis=(1, 3)) > 0.5

    return coarse(soft) & ~coarse(openings)


@dataclass(eq=False)
class FaceLayout:
    """The face region and landmarks of a UV layout.

    face_mask: (H, W) bool, H == W, True on the face (row 0 = top of the texture).
    landmarks_uv: (68, 2) iBUG 300-W landmarks (u, v) in [0, 1], v up; point 0 is the jaw end
    on the image left (the subject's right), as in a frontal photo.
    """

    face_mask: np.ndarray
    landmarks_uv: np.ndarray
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        self.face_mask = np.asarray(self.face_mask, bool)
        self.landmarks_uv = np.asarray(self.landmarks_uv, np.float64)
        m = self.face_mask
        if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] < 4:
            raise ValueError(f"face_mask must be square (H, H), H >= 4, got {m.shape}")
        if not m.any():
            raise ValueError("face_mask is empty")
        lm = self.landmarks_uv
        if lm.shape != (68, 2) or not np.isfinite(lm).all():
            raise ValueError(f"landmarks_uv must be finite (68, 2), got {lm.shape}")
        if lm.min() < 0.0 or lm.max() > 1.0:
            raise ValueError("landmarks_uv must lie in [0, 1]^2")

    @property
    def res(self) -> int:
        return self.face_mask.shape[0]

    @classmethod
    def synthetic(cls, res: int) -> FaceLayout:
        """A frontal layout: TEMPLATE_LANDMARKS_UV and the face inside jaw plus forehead."""
        lm = TEMPLATE_LANDMARKS_UV
        u, v = uv_grid(res)
        inside = PolyPath(_face_outline(lm)).contains_points(np.stack([u.ravel(), v.ravel()], 1))
        return cls(inside.reshape(res, res), lm.copy())

    @classmethod
    def from_model(cls, model, res: int) -> FaceLayout:
        """From any object with ``face_mask_texture(res)`` and ``landmarks_uv`` (68, 2), such as
        :class:`datagen.face_model.FaceModel` (duck-typed: no import of it here)."""
        landmarks = getattr(model, "landmarks_uv", None)
        if landmarks is None:
            raise ValueError(f"{getattr(model, 'name', model)}: the model has no UV landmarks")
        return cls(model.face_mask_texture(res), landmarks)

    def resized(self, res: int) -> FaceLayout:
        """The same layout with the face mask resampled (nearest texel) to res x res."""
        if res == self.res:
            return self
        key = ("resized", res)
        if key not in self._cache:  # so that its region masks are cached too
            idx = np.minimum(
                ((np.arange(res) + 0.5) * self.res / res).astype(np.int64), self.res - 1
            )
            self._cache[key] = FaceLayout(
                self.face_mask[np.ix_(idx, idx)], self.landmarks_uv.copy()
            )
        return self._cache[key]

    @property
    def face_width(self) -> float:
        """Distance in UV between the jaw ends (landmarks 0 and 16): the unit of all sizes."""
        return float(np.linalg.norm(self.landmarks_uv[16] - self.landmarks_uv[0]))


def _face_outline(lm: np.ndarray, n_arc: int = 24) -> np.ndarray:
    """Jaw (0..16) closed by an elliptic forehead arc over the brows (UV, v up)."""
    left, right = lm[0], lm[16]
    centre = 0.5 * (left + right)
    half_w = 0.5 * np.linalg.norm(right - left)
    brow_top = lm[17:27, 1].max()
    height = (brow_top - centre[1]) + 0.7 * half_w  # the hairline, a forehead above the brows
    t = np.linspace(0.0, np.pi, n_arc)[1:-1]
    arc = np.stack([centre[0] + half_w * np.cos(t), centre[1] + height * np.sin(t)], 1)
    return np.concatenate([lm[0:17], arc])


# ---------------------------------------------------------------------------------------------
# Soft masks


def polyline_distance(points: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple:
    """Distance (UV units) from each (u, v) to an open polyline (P, 2), and the position
    t in [0, 1] along it (arc-length fraction) of the nearest point. Loops over segments only."""
    p = np.asarray(points, np.float64)
    seg = p[1:] - p[:-1]
    lengths = np.linalg.norm(seg, axis=1)
    start = np.concatenate([[0.0], np.cumsum(lengths)])
    total = max(start[-1], 1e-12)
    best = np.full(np.shape(u), np.inf)
    where = np.zeros(np.shape(u))
    for k in range(len(seg)):
        du, dv = u - p[k, 0], v - p[k, 1]
        s = np.clip((du * seg[k, 0] + dv * seg[k, 1]) / max(lengths[k] ** 2, 1e-24), 0.0, 1.0)
        d = np.hypot(du - s * seg[k, 0], dv - s * seg[k, 1])
        closer = d < best
        best = np.where(closer, d, best)
        where = np.where(closer, (start[k] + s * lengths[k]) / total, where)
    return best, where


def local_grid(points: np.ndarray, pad: float, res: int):
    """Texel centres (u, v) of the box around points (UV) grown by pad, clipped to the image:
    (row slice, column slice, u, v), or None when the box misses the image."""
    c0 = max(int(np.floor((points[:, 0].min() - pad) * res)), 0)
    c1 = min(int(np.ceil((points[:, 0].max() + pad) * res)), res)
    r0 = max(int(np.floor((1.0 - points[:, 1].max() - pad) * res)), 0)
    r1 = min(int(np.ceil((1.0 - points[:, 1].min() + pad) * res)), res)
    if c1 <= c0 or r1 <= r0:
        return None
    u = ((np.arange(c0, c1) + 0.5) / res)[None, :] * np.ones((r1 - r0, 1))
    v = (1.0 - (np.arange(r0, r1) + 0.5) / res)[:, None] * np.ones((1, c1 - c0))
    return slice(r0, r1), slice(c0, c1), u, v


def soft_polygon(poly: np.ndarray, res: int, sigma: float) -> np.ndarray:
    """0.5 erfc(signed distance / (sqrt(2) sigma)): a polygon's step edge blurred by a
    Gaussian of sigma (UV units, at least half a texel). Computed in its bounding box only."""
    sigma = max(sigma, 0.5 / res)
    out = np.zeros((res, res), np.float32)
    box = local_grid(poly, 4.0 * sigma, res)
    if box is None:
        return out
    rows, cols, u, v = box
    closed = np.concatenate([poly, poly[:1]])
    dist, _ = polyline_distance(closed, u, v)
    inside = PolyPath(poly).contains_points(np.stack([u.ravel(), v.ravel()], 1)).reshape(u.shape)
    signed = np.where(inside, -dist, dist)
    out[rows, cols] = 0.5 * erfc(signed / (np.sqrt(2.0) * sigma))
    return out


def _blob(centre: np.ndarray, sigma_u: float, sigma_v: float, res: int) -> np.ndarray:
    u, v = uv_grid(res)
    su, sv = max(sigma_u, 0.5 / res), max(sigma_v, 0.5 / res)
    q = ((u - centre[0]) / su) ** 2 + ((v - centre[1]) / sv) ** 2
    return np.exp(-0.5 * q).astype(np.float32)


def smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """0 below lo, 1 above hi, the cubic 3t^2 - 2t^3 between."""
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


REGION_NAMES = (
    "face",
    "lips",
    "lips_outer",
    "mouth",
    "brows",
    "eyes",
    "eye_surround",
    "nose",
    "cheeks",
    "forehead",
    "chin",
    "beard",
    "skin",
)


def face_regions(layout: FaceLayout, res: int | None = None) -> dict[str, np.ndarray]:
    """Soft region masks, each (res, res) float32 in [0, 1], keyed by REGION_NAMES.

    face: the blurred face mask; lips: outer lip contour minus the mouth opening (inner
    contour); brows; eyes (the openings); eye_surround; nose; cheeks; forehead (above the brows);
    chin; beard (jaw, chin and upper lip, not the lips); skin: face without lips, brows, eyes.
    Cached per resolution on the layout (treat a layout's arrays as read-only).
    """
    res = layout.res if res is None else res
    if res in layout._cache:
        return layout._cache[res]
    lay = layout.resized(res)
    lm = lay.landmarks_uv
    fw = lay.face_width
    eye_w = 0.5 * (np.linalg.norm(lm[39] - lm[36]) + np.linalg.norm(lm[45] - lm[42]))
    u, v = uv_grid(res)
    r: dict[str, np.ndarray] = {}
    px = max(0.008 * fw * res, 0.5)
    r["face"] = np.clip(gaussian_filter(lay.face_mask.astype(np.float32), px), 0.0, 1.0)
    r["lips_outer"] = soft_polygon(lm[48:60], res, 0.004 * fw)
    r["mouth"] = soft_polygon(lm[60:68], res, 0.002 * fw)
    r["lips"] = np.clip(r["lips_outer"] - r["mouth"], 0.0, 1.0)
    r["brows"] = np.maximum(
        soft_polygon(brow_polygon(lm[17:22], eye_w, lm[27, 0]), res, 0.006 * fw),
        soft_polygon(brow_polygon(lm[22:27], eye_w, lm[27, 0]), res, 0.006 * fw),
    )
    r["eyes"] = np.maximum(
        soft_polygon(lm[36:42], res, 0.003 * fw), soft_polygon(lm[42:48], res, 0.003 * fw)
    )
    r["eye_surround"] = np.zeros((res, res), np.float32)
    r["cheeks"] = np.zeros((res, res), np.float32)
    nose_bottom = lm[33, 1]
    for eye in (lm[36:42], lm[42:48]):
        c = eye.mean(axis=0)
        r["eye_surround"] = np.maximum(
            r["eye_surround"], _blob(c - (0.0, 0.15 * eye_w), 0.5 * eye_w, 0.38 * eye_w, res)
        )
        cheek = np.array([c[0], 0.5 * (eye[:, 1].min() + nose_bottom) - 0.02 * fw])
        r["cheeks"] = np.maximum(r["cheeks"], _blob(cheek, 0.55 * eye_w, 0.5 * eye_w, res))
    r["nose"] = soft_polygon(_nose_polygon(lm), res, 0.01 * fw)
    brow_top = lm[17:27, 1].max()
    # Above the brows, up to about 0.45 face widths (the hairline) and within the temples, so
    # that a face mask that covers the scalp does not make the whole head "forehead".
    top = brow_top + 0.45 * fw
    half = 0.42 * fw
    lateral = 1.0 - smoothstep(np.abs(u - lm[27, 0]), half - 0.08 * fw, half)
    r["forehead"] = (
        r["face"]
        * smoothstep(v, brow_top - 0.01 * fw, brow_top + 0.06 * fw)
        * (1.0 - smoothstep(v, top - 0.08 * fw, top))
        * lateral
    )
    chin = np.array([lm[8, 0], 0.5 * (lm[57, 1] + lm[8, 1])])
    mouth_w = np.linalg.norm(lm[54] - lm[48])
    r["chin"] = _blob(chin, 0.45 * mouth_w, 0.22 * mouth_w, res)
    lips_wide = soft_polygon(lm[48:60], res, 0.012 * fw)
    r["beard"] = soft_polygon(_beard_polygon(lm), res, 0.02 * fw) * (1.0 - lips_wide)
    feature = np.maximum.reduce([r["lips_outer"], r["brows"], r["eyes"]])
    r["skin"] = r["face"] * (1.0 - feature)
    for name in ("eye_surround", "cheeks", "nose", "chin", "beard"):
        r[name] = (r[name] * r["face"]).astype(np.float32)
    r = {k: np.clip(r[k], 0.0, 1.0).astype(np.float32) for k in REGION_NAMES}
    layout._cache[res] = r
    return r


def brow_polygon(brow: np.ndarray, eye_w: float, mid_u: float) -> np.ndarray:
    """A brow band around its 5 landmarks, thin at the tail, widest near the head."""
    up = np.array([0.12, 0.18, 0.2, 0.2, 0.18]) * eye_w
    down = np.array([0.06, 0.1, 0.12, 0.13, 0.14]) * eye_w
    if abs(brow[0, 0] - mid_u) < abs(brow[-1, 0] - mid_u):  # listed from the head (inner end)
        up, down = up[::-1], down[::-1]
    top = brow + np.stack([np.zeros(5), up], 1)
    bottom = brow - np.stack([np.zeros(5), down], 1)
    return np.concatenate([top, bottom[::-1]])


def _nose_polygon(lm: np.ndarray) -> np.ndarray:
    nose_w = np.linalg.norm(lm[35] - lm[31])
    bridge = lm[27]
    mid = lm[30]
    return np.array(
        [
            bridge + np.array((-0.18 * nose_w, 0.0)),
            mid + np.array((-0.32 * nose_w, 0.0)),
            lm[31] + np.array((-0.08 * nose_w, 0.0)),
            lm[32],
            lm[33],
            lm[34],
            lm[35] + np.array((0.08 * nose_w, 0.0)),
            mid + np.array((0.32 * nose_w, 0.0)),
            bridge + np.array((0.18 * nose_w, 0.0)),
        ]
    )


def _beard_polygon(lm: np.ndarray) -> np.ndarray:
    """Lower jaw (2..14) closed over the upper lip, under the nose, via the cheeks."""
    nose_w = np.linalg.norm(lm[35] - lm[31])
    under_nose = lm[33, 1] - 0.1 * nose_w
    cheek_l = np.array([0.5 * (lm[2, 0] + lm[48, 0]), 0.5 * (lm[2, 1] + under_nose)])
    cheek_r = np.array([0.5 * (lm[14, 0] + lm[54, 0]), 0.5 * (lm[14, 1] + under_nose)])
    top = np.array(
        [
            cheek_r,
            (lm[35, 0] + 0.1 * nose_w, under_nose),
            (lm[31, 0] - 0.1 * nose_w, under_nose),
            cheek_l,
        ]
    )
    return np.concatenate([lm[2:15], top])
